"""Convergence of the CA on the exact bidisperse solution, its failure modes, and advise.

How the tolerances are set (as in test_statistics.py): an error is averaged over
fixed seeds, its standard error `se` is the seed spread / sqrt(seeds), and a
difference is called real only when it exceeds 4 combined standard errors. The
bands on orders are stated where they are asserted, with why. Nothing here
asserts on wall time.

The reference problem is docs/accuracy.md's (a): sizes 0.5 / 1, phi0 = 0.5,
k_s = 1, simple shear, c = k_s dt/dz = 0.1; the CA's row mean is compared with
the exact sbar averaged over each row. N_z is even so that every column holds
exactly phi0 N_z smalls, as the exact solution does.
"""

import contextlib
import functools
import io
import os

import numpy as np
import pytest

import grainca
from grainca import continuum as C

PHI0, S_SMALL, S_LARGE = 0.5, 0.5, 1.0


def exact_rows(t, nz):
    """Exact sbar averaged over each row: the solution is piecewise constant, so place the shocks."""
    sh = C.bidisperse_shocks(t, PHI0, S_SMALL, S_LARGE, 1.0)
    edges = np.arange(nz + 1) / nz
    if t >= sh.t_meet:
        phi = np.clip(sh.z_final - edges[:-1], 0, 1 / nz) * nz
    else:
        below = np.clip(sh.z_lower - edges[:-1], 0, 1 / nz) * nz
        above = np.clip(edges[1:] - sh.z_upper, 0, 1 / nz) * nz
        phi = below + PHI0 * (1 - below - above)
    return phi * S_SMALL + (1 - phi) * S_LARGE


def whole_end(t, dt):
    """The first whole step at or after t: a scene's time.end must be one (these runs stop
    at their own times with run(until=...), so the end changes nothing they compute)."""
    return np.ceil(t / dt - 1e-9) * dt


def seg_scene(nz, nx, seed, c=0.1, conversion="calibrated", **extra):
    sc = {"lattice": {"nz": nz, "nx": nx, "seed": seed}, "time": {"dt": c / nz, "end": whole_end(2.0, c / nz)},
          "initial": {"kind": "bidisperse", "small": S_SMALL, "large": S_LARGE, "fraction_small": PHI0},
          # the default draw layout and bits, as the shipped study's (tools/accuracy.py), so
          # that its numbers come back bit for bit below
          "segregation": {"k_s": 1.0, "mean": "row"},
          "rates": {"conversion": conversion}}
    sc.update(extra)
    return sc


@functools.lru_cache(maxsize=None)
def ca_error(nz, nx, seeds, times=(0.5, 1.0)):
    """Per seed, the L1 error of the row means (mean over `times`) against the exact row averages."""
    out = []
    for seed in seeds:
        sim = grainca.Simulation(seg_scene(nz, nx, seed), threads=1)
        e = []
        for t in times:
            sim.run(until=t)
            e.append(np.mean(np.abs(sim.row_mean() - exact_rows(sim.time, nz))))
        out.append(np.mean(e))
    out = np.array(out)
    return out.mean(), out.std(ddof=1) / np.sqrt(out.size)


def differ(a, b):
    """a exceeds b by more than 4 combined standard errors."""
    return a[0] - b[0] > 4 * np.hypot(a[1], b[1])


# -- convergence ---------------------------------------------------------------

def test_ca_error_falls_with_nx_at_fixed_nz():
    # N_z = 100: the row-mean noise of N_x cells dominates at small N_x and falls as N_x grows
    seeds = (1, 2, 3, 4)
    e10, e100, e1000 = (ca_error(100, nx, seeds) for nx in (10, 100, 1000))
    assert differ(e10, e100), (e10, e100)
    assert differ(e100, e1000), (e100, e1000)
    # The same scenes and seeds as the study's (tools/accuracy.py, c = 0.1, t = 0.5 and 1), so
    # the shipped measurements that advise and docs/accuracy.md use must come back bit for bit:
    # if this fails the engine has changed and tools/accuracy.py must be rerun.
    from grainca.advise import load_accuracy_data
    study = {r["nx"]: np.mean(r["error_t"][:2]) for r in load_accuracy_data()["results"]["segregation"]["ca_grid"]
             if r["nz"] == 100 and "error" in r}
    for nx, e in ((10, e10), (100, e100), (1000, e1000)):
        assert abs(e[0] - study[nx]) <= 1e-12, (nx, e[0], study[nx])


def test_ca_error_floor_at_large_nx_falls_with_nz():
    # Once N_x is large the error stops falling with N_x: each column's shocks wander,
    # and the row mean averages the wander into a smeared front whose width in H falls
    # only with N_z.
    seeds = (1, 2)
    f1000, f4000 = ca_error(50, 1000, seeds), ca_error(50, 4000, seeds)
    # at N_z = 50 quadrupling N_x changes the error by under 5 %: this is the floor
    assert abs(f1000[0] - f4000[0]) < 0.05 * f4000[0], (f1000, f4000)
    f200 = ca_error(200, 2000, seeds)
    assert differ(f4000, f200)
    order = np.log(f4000[0] / f200[0]) / np.log(4.0)
    se = np.hypot(f4000[1] / f4000[0], f200[1] / f200[0]) / np.log(4.0)
    # Measured here 0.35 (seeds 1-2; docs/accuracy.md has the study's floor orders). Band:
    # that value +- 0.1, i.e. 4 se of the seed spread (se = 0.007 here) plus 0.05 for the
    # row-mean noise left at N_x = 2000 and N_z = 200 (about 7 % of the error there), rounded
    # out to [0.25, 0.45]. A purely diffusive wander of sqrt(rows crossed) would give 1/2:
    # the measured floor falls more slowly than that (docs/accuracy.md).
    assert se < 0.03
    assert 0.25 <= order <= 0.45, (order, se, f4000, f200)


# -- failure modes -------------------------------------------------------------

def test_literal_mixing_probability_above_one_is_refused_naming_dt():
    sc = seg_scene(50, 10, 1, conversion="literal", mixing={"D": 0.01})
    sc["time"]["dt"] = 0.5    # lam = D dt/dz^2 = 12.5
    with pytest.raises(ValueError, match=r"time\.dt"):
        grainca.Simulation(sc)


def test_literal_segregation_probability_above_one_is_refused_naming_dt():
    with pytest.raises(ValueError, match=r"literal.*> 1.*time\.dt"):
        grainca.Simulation(seg_scene(50, 100, 1, c=3.0, conversion="literal",
                                     segregation={"k_s": 1.0, "substeps": "off"})).run(until=0.5)


def test_calibrated_segregation_c_above_two_is_refused_naming_dt_in_the_strict_mode():
    with pytest.raises(ValueError, match=r"> 2.*time\.dt"):
        grainca.Simulation(seg_scene(50, 100, 1, c=3.0, segregation={"k_s": 1.0, "substeps": "off"}))


def _seg_error(c, seeds, **seg):
    out, substeps = [], []
    for seed in seeds:
        sc = seg_scene(100, 1000, seed, c=c)
        sc["segregation"].update(seg)
        sim = grainca.Simulation(sc, threads=1)
        e = []
        for t in (0.5, 1.0):
            sim.run(until=t)
            e.append(np.mean(np.abs(sim.row_mean() - exact_rows(sim.time, 100))))
        out.append(np.mean(e))
        substeps.append(sim.segregation_substeps / sim.steps)
    out = np.array(out)
    return (out.mean(), out.std(ddof=1) / np.sqrt(out.size)), float(np.mean(substeps))


def test_segregation_beyond_its_limit_is_sub_stepped_to_the_small_dt_error():
    # Requested c = k_s dt/dz = 3 (pair c up to about 2 at the start, more as the rows
    # sort): refused in the strict mode, sub-stepped by default to pair c <= c_max = 0.2.
    # Measured (4 seeds, N_z = 100, N_x = 1000): 0.0205 against 0.0180 at c = 0.1 (not
    # split) and 0.0534 for the strict mode at c = 2; standard errors 0.0002-0.0003.
    seeds = (1, 2, 3, 4)
    small = ca_error(100, 1000, seeds)
    split, per_step = _seg_error(3.0, seeds)
    strict, strict_per_step = _seg_error(2.0, seeds, substeps="off")
    assert per_step > 10 and strict_per_step == 1.0
    assert differ(strict, split) and split[0] < 0.5 * strict[0]
    # within 20 % of the c = 0.1 error: 14 combined standard errors from the measured 13 %
    assert split[0] < 1.2 * small[0]


def test_literal_mixing_at_probability_one_is_refused_naming_dt():
    # lam = 1 exactly (p = 1) would swap every pair every half-step: a deterministic walk,
    # 7.5-59 % wrong (docs/accuracy.md). The check is p < 1.
    nz, D = 64, 0.015625
    sc = {"lattice": {"nz": nz, "nx": 200, "seed": 1}, "time": {"dt": 1.0 / nz ** 2 / D, "end": 1.0},
          "initial": {"kind": "layered", "small": S_SMALL, "large": S_LARGE, "fraction_small": PHI0},
          "mixing": {"D": D}, "rates": {"conversion": "literal"}}
    assert D * sc["time"]["dt"] * nz ** 2 == 1.0
    with pytest.raises(ValueError, match=r"p = D\*dt/dz\^2 = 1 must be < 1.*time\.dt must be <"):
        grainca.Simulation(sc)
    sc["rates"]["conversion"] = "calibrated"
    grainca.Simulation(sc).run(steps=1)  # p = 1/2


def test_calibrated_mixing_at_large_lambda_is_biased():
    # Past lam = D dt/dz^2 ~ 1 each half-step swaps with p = lam/(1 + lam) near 1: the walk
    # is persistent over many rows and a few steps cover the whole run, so the
    # profile misses Fick's law although the long-time D is exact. Measured here and in the
    # stability map; the engine admits it (no probability exceeds 1), docs/accuracy.md says so.
    nz, D = 50, 0.01
    q = (np.arange(nz * 64) + 0.5) / (nz * 64)
    errs = {}
    for lam in (0.1, 10.0):
        dt = lam / nz ** 2 / D
        sc = {"lattice": {"nz": nz, "nx": 1000, "seed": 1}, "time": {"dt": dt, "end": whole_end(1.0, dt)},
              "initial": {"kind": "layered", "small": S_SMALL, "large": S_LARGE, "fraction_small": PHI0},
              "mixing": {"D": D}}
        sim = grainca.Simulation(sc, threads=1)
        sim.run(until=1.0)
        phi = C.mixing_exact(q, sim.time, PHI0, D).reshape(nz, 64).mean(axis=1)
        errs[lam] = np.mean(np.abs(sim.row_mean() - (phi * S_SMALL + (1 - phi) * S_LARGE)))
    assert errs[10.0] > 5 * errs[0.1], errs


def test_lax_wendroff_oscillates_at_the_shocks():
    # measured overshoot about 0.2 on both sides at N = 200, t = 1 (docs/continuum.md);
    # the monotone schemes stay in [0, 1]
    _, lw = C.finite_volume("lax-wendroff", 200, 1.0, PHI0)
    overshoot = max(lw.max() - 1.0, -lw.min())
    assert 0.1 < overshoot < 0.4, overshoot
    for scheme in ("godunov", "muscl"):
        _, phi = C.finite_volume(scheme, 200, 1.0, PHI0)
        assert -1e-12 <= phi.min() and phi.max() <= 1 + 1e-12


def test_lax_wendroff_past_its_cfl_limit_is_refused_and_blows_up_when_forced():
    with pytest.raises(ValueError, match="cfl"):
        C.finite_volume("lax-wendroff", 100, 1.0, PHI0, cfl=1.2)
    with np.errstate(all="ignore"):
        _, phi = C.finite_volume("lax-wendroff", 100, 1.0, PHI0, cfl=1.2, allow_unstable=True)
    assert not np.all(np.isfinite(phi)) or np.max(np.abs(phi)) > 10


def test_muscl_past_its_cfl_limit_overshoots():
    # MUSCL's TVD limit is 1/2; at cfl = 1.2 it is refused, and forced it overshoots by ~1 %
    with pytest.raises(ValueError, match="cfl"):
        C.finite_volume("muscl", 100, 1.0, PHI0, cfl=1.2)
    _, phi = C.finite_volume("muscl", 100, 1.0, PHI0, cfl=1.2, allow_unstable=True)
    assert max(phi.max() - 1.0, -phi.min()) > 1e-3


def test_small_nx_row_mean_noise_is_the_binomial_noise_of_nx_cells():
    # The initial row means of N_x random cells scatter by sd(s)/sqrt(N_x) (sd(s) = 0.25 at
    # phi0 = 0.5, sizes 0.5 / 1); that noise is what a small N_x carries into the error. Over
    # 400 rows the sample sd has a relative se of 1/sqrt(2*399) = 3.5 %: band 4 se = 14 %.
    nz = 400
    for nx in (10, 100):
        sim = grainca.Simulation(seg_scene(nz, nx, 3), threads=1)
        sd = sim.row_mean().std(ddof=1)
        # columns hold exactly nz/2 smalls: a finite-population factor of sqrt(nz/(nz-1)) ~ 1
        assert abs(sd / (0.25 / np.sqrt(nx)) - 1.0) < 0.14, (nx, sd)
    # and it shows in the error: N_x = 10 scatters over seeds far more than N_x = 1000
    seeds = (1, 2, 3, 4)
    e10, e1000 = ca_error(100, 10, seeds), ca_error(100, 1000, seeds)
    assert e10[1] > 3 * e1000[1], (e10, e1000)


# -- advise --------------------------------------------------------------------

def test_advise_picks_the_continuum_for_a_bidisperse_segregation_mixing_scene():
    sc = seg_scene(100, 1000, 1, mixing={"D": 0.01})
    a = grainca.advise(sc, tolerance=0.01)
    assert a.model == "continuum", a
    assert a.resolution["scheme"] in C.STABILITY_LIMITS
    assert a.estimated_error <= 0.01 and a.estimated_wall_time > 0
    assert a.measured


def test_advise_takes_which_rules_are_on_from_the_engine():
    # One row: the engine builds neither segregation nor mixing (their on() needs nz > 1), so no
    # measured problem matches; a front end that judged by the rates alone would send it to one.
    a = grainca.advise(seg_scene(1, 1000, 1, mixing={"D": 0.01}), tolerance=0.01)
    assert a.model == "ca" and a.reason.startswith("no rule is on"), a
    assert grainca.advise(seg_scene(2, 1000, 1, mixing={"D": 0.01}), tolerance=0.01).reason != a.reason


def test_advise_picks_the_ca_with_the_smallest_adequate_nx_when_comminution_is_on():
    sc = seg_scene(100, 1000, 1, comminution={"k_b": 1.0, "beta": 0.2})
    sc["initial"] = {"kind": "powerlaw", "alpha": -2.0}
    a = grainca.advise(sc, tolerance=0.05)
    assert a.model == "ca", a
    assert a.resolution["nx"] >= 10 and a.estimated_wall_time > 0
    # a tighter tolerance never asks for fewer columns
    b = grainca.advise(sc, tolerance=0.03)
    assert b.model == "ca" and (b.resolution["nx"] >= a.resolution["nx"] or not b.measured)


def test_advise_command_line(tmp_path):
    from grainca.advise import main
    path = os.path.join(os.path.dirname(__file__), "..", "..", "scenes", "default.toml")
    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        assert main([path, "--tolerance", "0.05"]) == 0
    assert "model: ca" in buf.getvalue()   # the default scene has comminution


def test_advise_rejects_a_bad_tolerance():
    with pytest.raises(ValueError, match="tolerance"):
        grainca.advise(seg_scene(20, 10, 1), tolerance=-1)


def test_the_shipped_study_has_the_orders_docs_accuracy_states():
    # grainca/data/accuracy.json is what advise reads; its orders must be those
    # docs/accuracy.md discusses (a stale or quick file would fail here).
    from grainca.advise import load_accuracy_data
    data = load_accuracy_data()
    assert not data["quick"]
    o = data["orders"]
    assert 0.9 < o["segregation"]["godunov"] < 1.1 and 0.9 < o["segregation"]["muscl"] < 1.1
    assert 1.8 < o["segregation-mixing"]["muscl"] < 2.2 and 1.8 < o["mixing"]["godunov"] < 2.2
    assert 0.25 <= o["segregation"]["ca_floor_nz_fine"] <= 0.45      # the floor's order in N_z
    floor = [f[2] for f in o["segregation"]["ca_floor"]]
    assert all(a > b for a, b in zip(floor, floor[1:]))               # it falls with every N_z step


# -- advise on polydisperse and comminution scenes (tools/accuracy.py --extra) ------

def powerlaw_scene(nz=100, **extra):
    sc = {"lattice": {"nz": nz, "nx": 1000, "seed": 1}, "time": {"dt": 0.001, "end": 2.0},
          "initial": {"kind": "powerlaw", "alpha": -2.0}}
    sc.update(extra)
    return sc


def test_advise_sends_a_polydisperse_segregation_scene_to_the_continuum_at_tight_tolerances():
    a = grainca.advise(powerlaw_scene(segregation={"k_s": 1.0}), tolerance=0.005)
    assert a.model == "continuum" and a.resolution["solver"] == "continuum.solve", a
    assert a.estimated_error <= 0.005 and a.measured
    # the same scene with a neighbour mean cannot be expressed: only the CA is considered
    b = grainca.advise(powerlaw_scene(segregation={"k_s": 1.0, "mean": "x-neighbours"}), tolerance=0.03)
    assert b.model == "ca" and "no continuum" in b.reason and "segregation.mean" in b.reason


def test_advise_weighs_the_continuum_on_comminution_scenes_by_its_measured_error():
    sc = powerlaw_scene(nz=40, segregation={"k_s": 1.0}, mixing={"D": 0.005}, comminution={"k_b": 1.0, "beta": 0.2})
    from grainca.advise import load_accuracy_data
    res = load_accuracy_data()["results_extra"]["comminution-coupled"]
    best_continuum = min(r["error"] for r in res["continuum"]) / res["norm"]
    # the study measured the continuum here: its error is the mean field's, not its resolution's
    assert best_continuum > 0.015
    a = grainca.advise(sc, tolerance=0.03)
    assert a.model == "ca" and a.estimated_error <= 0.03
    # it is a candidate: made the cheapest (a copy of the study with its times cut), it wins
    import copy
    data = copy.deepcopy(load_accuracy_data())
    for r in data["results_extra"]["comminution-coupled"]["continuum"]:
        r["wall"] = 1e-6
    loose = grainca.advise(sc, tolerance=0.1, data=data)
    assert loose.model == "continuum" and loose.resolution["solver"] == "continuum.solve", loose
    # and not for a scene it cannot express, however cheap
    sc["segregation"]["mean"] = "x-neighbours"
    assert grainca.advise(sc, tolerance=0.1, data=data).model == "ca"


def test_the_shipped_study_measures_the_cas_own_convergence_on_comminution():
    from grainca.advise import load_accuracy_data
    data = load_accuracy_data()
    assert not data.get("quick_extra", True)
    ex = data["results_extra"]
    closed = {r["nx"]: r["error"] for r in ex["comminution"]["ca_grid"] if "error" in r}
    assert closed[100] > closed[1000] > closed[10000]            # N_x at N_z = 1
    grid = {(r["nz"], r["nx"]): r["error"] for r in ex["comminution-coupled"]["ca_grid"] if "error" in r}
    assert grid[(20, 1000)] > grid[(40, 1000)] > grid[(80, 1000)]  # N_z
    assert grid[(80, 100)] > grid[(80, 300)] > grid[(80, 1000)]    # N_x
    dts = [r for r in ex["comminution-coupled"]["ca_dt"] if "error" in r]
    assert len(dts) >= 2                                           # dt was varied (flat: docs/accuracy.md)
