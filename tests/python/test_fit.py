"""grainca.fit: recovery of known coefficients, the continuum path, bad input, the CLI, the figure."""

from __future__ import annotations

import copy
import json
import re
import subprocess
import sys
from types import SimpleNamespace

import numpy as np
import pytest

import grainca
from grainca import fitting
from _grainca_cli import HANG

# Segregation + mixing of a bidisperse mixture, small enough for a fit in a few seconds.
# The segregation + mixing case of docs/fitting.md (tools/fit_recovery.py).
SEG = {
    "lattice": {"nz": 20, "nx": 200, "seed": 1},
    "time": {"dt": 0.005, "end": 1.0},
    "initial": {"kind": "bidisperse", "small": 0.5, "large": 1.0, "fraction_small": 0.5},
    # The dense draw layout: these fixed-seed statistical tests (3-se and se-size bands)
    # were set with it. With the event layout (segregation.draws = "auto") seed 101 lands
    # at k_s = 0.940 +- 0.019 (3.1 se) and D's se at 0.011; the two layouts agree on this
    # scene's swaps and sorting to 0.15 % and 0.3 % (120 seeds at N_x = 200, 40 at 800),
    # so that is the draws of a new layout, not a bias (docs/model.md, "Segregation by events").
    "segregation": {"k_s": 1.0, "draws": "dense"},
    "mixing": {"D": 0.05},
    # and a word per decision (grainca <= 0.2.0's bits; 16 bits have the same law, other bits)
    "rates": {"draw_bits": 32},
}
TIMES = np.linspace(0.0, 1.0, 11)

# Closed comminution of one row.
CRUSH = {
    "lattice": {"nz": 1, "nx": 1000, "seed": 1},
    "time": {"dt": 0.05, "end": 2.0},
    "initial": {"kind": "powerlaw", "alpha": -2.0},
    "comminution": {"k_b": 1.0, "beta": 0.2},
}
SIZES = np.logspace(-6, 0, 19)


def synthetic(base, seed, nx, times=TIMES, sizes=None, **coefficients):
    """Observations made by the CA at another seed and N_x: row means (and gradings) at `times`."""
    sc = copy.deepcopy(base)
    sc["lattice"].update(seed=seed, nx=nx)
    for key, v in coefficients.items():
        table, name = key.split("__")
        sc[table][name] = v
    return grainca.observe(sc, times, sizes=sizes)


def test_observe_records_the_run_at_each_time_in_the_layout_fit_reads():
    times = [0.0, 0.1, 0.12, 0.25]   # 0.12 is off the dt = 0.05 grid: 0.4 of the way from step 2 to step 3
    obs = grainca.observe(CRUSH, times, sizes=SIZES)
    sim = grainca.Simulation(CRUSH, threads=1)
    states = {}
    for k in range(6):
        states[k] = (sim.row_mean().copy(), grainca.analysis.grading(sim.lattice, SIZES))
        sim.run(steps=1)
    # the same run, so the same bits: exact equality at a step, and between steps the fit's own reading
    # (linear between the two steps around the time, as the CA model of a fit reads it)
    for k, step in ((0, 0), (1, 2), (3, 5)):
        np.testing.assert_array_equal(obs["mean_size"][k], states[step][0])
        np.testing.assert_array_equal(obs["cdf"][k], states[step][1])
    f = 0.12 / 0.05 - 2
    np.testing.assert_allclose(obs["mean_size"][2], (1 - f) * states[2][0] + f * states[3][0], rtol=1e-14)
    np.testing.assert_allclose(obs["cdf"][2], (1 - f) * states[2][1] + f * states[3][1], rtol=1e-14)
    assert obs["mean_size"].shape == (4, 1) and obs["cdf"].shape == (4, 1, SIZES.size)
    np.testing.assert_array_equal(obs["z"], [0.5])
    o = fitting.as_observation(obs)
    assert o.has_mean and o.has_grading
    # one rule: the fit's CA model at the scene's own seed reads the same values, bit for bit
    m, g = fitting.CAModel(o, True, True, 1).predict(grainca.validate_scene(CRUSH), [CRUSH["lattice"]["seed"]])
    np.testing.assert_array_equal(m, obs["mean_size"])
    np.testing.assert_array_equal(g, o.cdf)


@pytest.mark.parametrize("times, sizes, message", [
    ([0.2, 0.1], None, "strictly increasing"),
    ([0.1, 0.1], None, "strictly increasing"),
    ([-0.1], None, ">= 0"),
    ([0.0, float("nan")], None, "finite"),
    ([], None, "empty"),
    ([[0.1]], None, "1-D"),
    ([0.1], [0.5, -1.0], "sizes must be"),
])
def test_observe_refuses_bad_times_and_sizes_by_name(times, sizes, message):
    with pytest.raises(ValueError, match=message):
        grainca.observe(CRUSH, times, sizes=sizes)


# --------------------------------------------------------------------------- #
# Recovery
# --------------------------------------------------------------------------- #

def test_recovers_k_s_and_D_within_the_reported_spread():
    # Data at N_x = 800 (4 x the model's), seed 101; truth k_s = 1, D = 0.05. If the reported
    # standard error is calibrated, |error| <= 3 se fails with probability 0.3 % per coefficient
    # (docs/fitting.md measures the calibration over data seeds: 5/5 within 2 se for this case);
    # the se must also be small enough to mean something (there 3 % and 11 % of the values; here
    # below 20 %), or the test would pass for any answer.
    obs = synthetic(SEG, seed=101, nx=800)
    params = {"segregation.k_s": (0.2, 5.0), "mixing.D": (1e-3, 0.2)}
    # "auto" weighs the continuum first: its difference from the CA moves k_s by several of its noise standard
    # errors here (docs/fitting.md), so it must fit the CA, and say why
    res = grainca.fit(SEG, obs, params, start={"segregation.k_s": 2.5, "mixing.D": 0.005}, bootstrap=2)
    assert res.model == "ca" and "above the tolerance implied by the data's noise" in res.model_reason
    assert res.model_check is not None
    for key, truth in (("segregation.k_s", 1.0), ("mixing.D", 0.05)):
        v, se = res.values[key], res.uncertainty[key]
        assert 0 < se < 0.2 * truth, (key, v, se)
        assert abs(v - truth) <= 3 * se, (key, v, se)
        lo, hi = res.interval[key]
        assert lo < v < hi
    assert set(res.uncertainty_parts) == {"curvature", "seeds", "data"}
    for key in res.values:   # the total is seeds in quadrature with the larger of curvature and data
        parts = {n: d[key] for n, d in res.uncertainty_parts.items()}
        assert res.uncertainty[key] == pytest.approx(np.hypot(parts["seeds"], max(parts["curvature"], parts["data"])))
    assert len(res.bootstrap_fits) == 2
    # the fitted scene is a valid scene, runnable as it is, holding the fitted values
    assert res.scene["segregation"]["k_s"] == pytest.approx(res.values["segregation.k_s"])
    assert grainca.validate_scene(res.scene) == res.scene
    grainca.Simulation(res.scene).run(steps=3)
    # the history holds every model run, and the cost at the estimate is below that at the start
    assert res.n_evaluations == len(res.history)
    start_cost = res.history[0]["cost"]
    assert res.cost < start_cost
    # the continuum's own fit of these data: its reported uncertainty holds its difference from the CA (without
    # it, k_s = 1.145 +- 0.017 on the docs' example: 8 se off), so the same 3-se criterion applies
    cont = grainca.fit(SEG, obs, params, model="continuum")
    assert {"curvature", "model", "data"} == set(cont.uncertainty_parts)
    for key, truth in (("segregation.k_s", 1.0), ("mixing.D", 0.05)):
        v, se = cont.values[key], cont.uncertainty[key]
        assert abs(v - truth) <= 3 * se, (key, v, se)
        assert se < 0.2 * truth
    assert cont.uncertainty_parts["model"]["segregation.k_s"] > cont.uncertainty_parts["curvature"]["segregation.k_s"]


def test_recovers_k_b_and_beta_from_gradings():
    # Comminution alone: gradings (and the row mean) of one row, data at N_x = 4000. Same
    # 3-standard-error criterion as above.
    obs = synthetic(CRUSH, seed=7, nx=4000, times=np.linspace(0, 2, 5), sizes=SIZES)
    res = grainca.fit(CRUSH, obs, {"comminution.k_b": (0.1, 10.0), "comminution.beta": (0.05, 0.5)}, bootstrap=2)
    assert res.prediction["cdf"] is not None, "with comminution on, the gradings are fitted"
    for key, truth in (("comminution.k_b", 1.0), ("comminution.beta", 0.2)):
        v, se = res.values[key], res.uncertainty[key]
        assert 0 < se < 0.15 * truth, (key, v, se)
        assert abs(v - truth) <= 3 * se, (key, v, se)


def test_common_random_numbers_make_the_fit_deterministic():
    obs = synthetic(SEG, seed=11, nx=200, times=TIMES[::2])
    kw = dict(params={"segregation.k_s": (0.2, 5.0)}, bootstrap=0, scan=4)
    a = grainca.fit(SEG, obs, **kw)
    b = grainca.fit(SEG, obs, **kw)
    assert a.values == b.values and a.cost == b.cost
    assert "seeds" not in a.uncertainty_parts


def test_observations_off_the_model_grid_are_interpolated():
    # The model's own output, sampled at times between steps and heights between row centres,
    # is matched to interpolation accuracy at the true coefficient (cost ~ 0) and not elsewhere.
    sc = copy.deepcopy(SEG)
    sim = grainca.Simulation(sc, threads=1)
    times = np.array([0.1025, 0.3, 0.4513])
    z = np.array([0.04, 0.3, 0.5, 0.77, 0.99])
    zc = (np.arange(20) + 0.5) / 20
    rows = []
    for t in times:
        k = int(np.floor(t / 0.005 + 1e-9))
        sim.run(steps=k - sim.steps)
        lo = sim.row_mean().copy()
        sim.run(steps=1)
        hi = sim.row_mean().copy()
        f = t / 0.005 - k
        rows.append(np.interp(z, zc, (1 - f) * lo + f * hi))
    obs = {"time": times, "z": z, "mean_size": np.array(rows)}
    model = fitting.CAModel(fitting.as_observation(obs), True, False, 1)
    m, _ = model.predict(grainca.validate_scene(sc), [1])
    np.testing.assert_allclose(m, obs["mean_size"], rtol=1e-12)


# --------------------------------------------------------------------------- #
# The continuum path (grainca.continuum.solve, when it exists)
# --------------------------------------------------------------------------- #

def _fake_solve(scene, times, form="ca"):
    """A deterministic stand-in with solve()'s contract: an error-function profile whose width is
    sqrt(D / k_s) and whose contrast grows as 1 - exp(-k_s t)."""
    if scene.get("initial", {}).get("kind") not in ("bidisperse", "layered"):
        raise ValueError("continuum: only a two-size mixture")
    nz = scene["lattice"]["nz"]
    z = (np.arange(nz) + 0.5) / nz
    k, d = scene["segregation"]["k_s"], scene["mixing"]["D"]
    t = np.asarray(times, float)
    from scipy.special import erf

    phi = 0.5 - 0.5 * erf((z[None, :] - 0.5) / np.sqrt(d / k)) * (1 - np.exp(-k * t[:, None]))
    return SimpleNamespace(t=t, z=z, mean_size=0.5 * phi + 1.0 * (1 - phi))


def _fake_ca(monkeypatch, k_s_factor=1.0, noise=0.0):
    """Stand in for the CA: the stand-in continuum at k_s_factor * k_s, plus independent noise per seed."""
    def predict(self, scene, seeds):
        sc = copy.deepcopy(scene)
        sc["segregation"]["k_s"] *= k_s_factor
        m, _ = fitting.ContinuumModel(self.obs, True, False, _fake_solve).predict(sc)
        return np.mean([m + np.random.default_rng(s).normal(0.0, noise, m.shape) for s in seeds], axis=0), None

    monkeypatch.setattr(fitting.CAModel, "predict", predict)


def _fake_data(k_s, D, noise, seed=5):
    truth = copy.deepcopy(SEG)
    truth["segregation"]["k_s"], truth["mixing"]["D"] = k_s, D
    obs = {"time": TIMES[1:], "z": np.linspace(0.02, 0.98, 25)}
    m = _fake_solve(grainca.validate_scene(truth), obs["time"]).mean_size
    zc = (np.arange(20) + 0.5) / 20
    obs["mean_size"] = np.array([np.interp(obs["z"], zc, row) for row in m])
    obs["mean_size"] += np.random.default_rng(seed).normal(0.0, noise, obs["mean_size"].shape)
    return obs


PARAMS = {"segregation.k_s": (0.2, 5.0), "mixing.D": (1e-3, 0.2)}


def test_auto_keeps_the_continuum_where_it_matches_the_ca_within_the_data_noise(monkeypatch):
    import grainca.continuum as continuum

    monkeypatch.setattr(continuum, "solve", _fake_solve, raising=False)
    # the "CA" is the continuum plus noise 5 times smaller than the data's: no model difference
    _fake_ca(monkeypatch, 1.0, noise=0.002)
    res = grainca.fit(SEG, _fake_data(1.3, 0.02, noise=0.01), PARAMS)
    assert res.model == "continuum" and "within the tolerance implied by the data's noise" in res.model_reason
    assert {"curvature", "model", "data"} <= set(res.uncertainty_parts)
    # the data's noise is independent here: the truth within 3 reported se (0.3 % chance of failing if calibrated)
    for key, truth in (("segregation.k_s", 1.3), ("mixing.D", 0.02)):
        assert abs(res.values[key] - truth) <= 3 * res.uncertainty[key], (key, res.values[key], res.uncertainty[key])
        assert res.uncertainty[key] < 0.1 * truth
    assert len(res.model_check["seeds"]) == 8
    # exact data of the deterministic model: recovered to the optimiser's tolerance
    res = grainca.fit(SEG, _fake_data(1.3, 0.02, noise=0.0), PARAMS, model="continuum", check_seeds=0)
    assert res.values["segregation.k_s"] == pytest.approx(1.3, rel=1e-3)
    assert res.values["mixing.D"] == pytest.approx(0.02, rel=1e-3)
    assert set(res.uncertainty_parts) == {"curvature"} and any("omits" in n for n in res.notes)


def test_auto_fits_the_ca_where_the_continuum_differs_from_it_by_more_than_the_noise(monkeypatch):
    import grainca.continuum as continuum

    monkeypatch.setattr(continuum, "solve", _fake_solve, raising=False)
    # The "CA" behaves as the continuum at 1.1 k_s, and the data are that CA at k_s = 1.3: the continuum's fit
    # lands near 1.43 (8+ standard errors from the truth), the CA's at 1.3.
    _fake_ca(monkeypatch, 1.1, noise=0.001)
    obs = _fake_data(1.3 * 1.1, 0.02, noise=0.002)
    cont = grainca.fit(SEG, obs, PARAMS, model="continuum")
    k = cont.values["segregation.k_s"]
    assert abs(k - 1.43) < 0.03
    # the CA check measures the shift: one Gauss-Newton step of the CA from the continuum's answer lands on the
    # CA's estimate to linearisation accuracy (a 10 % change of k_s: 2 %), and the model term holds it
    assert cont.model_check["ca_equivalent"]["segregation.k_s"] == pytest.approx(1.3, rel=0.02)
    shift = cont.model_check["shift"]["segregation.k_s"]
    assert cont.uncertainty_parts["model"]["segregation.k_s"] >= abs(shift) > 0.1
    assert abs(k - 1.3) <= 2 * cont.uncertainty["segregation.k_s"]
    assert cont.uncertainty_parts["curvature"]["segregation.k_s"] < 0.1 * abs(k - 1.3)
    res = grainca.fit(SEG, obs, PARAMS, bootstrap=2)
    assert res.model == "ca" and "above the tolerance implied by the data's noise" in res.model_reason
    assert res.model_check is not None and any("continuum's fit (not used)" in n for n in res.notes)
    assert abs(res.values["segregation.k_s"] - 1.3) <= 3 * res.uncertainty["segregation.k_s"]
    # a requested tolerance above the measured difference keeps the continuum
    loose = grainca.fit(SEG, obs, PARAMS, tolerance=0.5)
    assert loose.model == "continuum" and "within the requested tolerance, 50.00%" in loose.model_reason
    assert loose.values == cont.values


def test_auto_falls_back_to_the_ca_where_solve_refuses_the_scene(monkeypatch):
    import grainca.continuum as continuum

    monkeypatch.setattr(continuum, "solve", _fake_solve, raising=False)
    zc = (np.arange(20) + 0.5) / 20
    pl = copy.deepcopy(SEG)
    pl["initial"] = {"kind": "powerlaw", "alpha": -2.0}
    pl["time"]["dt"] = 0.001
    obs_pl = {"time": np.array([0.0, 0.05]), "z": zc, "mean_size": np.full((2, 20), 0.75)}
    r2 = grainca.fit(pl, obs_pl, {"mixing.D": (1e-3, 0.2)}, bootstrap=0, scan=2, max_evaluations=12)
    assert r2.model == "ca" and "only a two-size mixture" in r2.model_reason
    with pytest.raises(ValueError, match="model='continuum' is not available.*two-size"):
        grainca.fit(pl, obs_pl, {"mixing.D": (1e-3, 0.2)}, model="continuum")


def test_a_direction_the_observations_do_not_fix_gets_an_interval_to_its_bounds():
    # Over t <= 0.3, D between 1e-6 and 1e-5 moves no grain measurably (diffusion length 0.002 H, a 25th of a
    # row): the cost is flat in D within the CA's noise, and the fit must say so, not report a small se.
    obs = synthetic(SEG, seed=101, nx=400, times=TIMES[:4])
    res = grainca.fit(SEG, obs, {"segregation.k_s": (0.2, 5.0), "mixing.D": (1e-6, 1e-5)}, model="ca",
                      bootstrap=0, scan=4, max_evaluations=24)
    lo, hi = res.interval["mixing.D"]
    assert lo == pytest.approx(1e-6) and hi == pytest.approx(1e-5)
    assert any("not resolved above the CA's noise" in n and "mixing.D" in n for n in res.notes), res.notes
    # k_s is still determined
    assert res.uncertainty["segregation.k_s"] < 0.2, str(res)


def test_a_direction_flat_out_to_a_large_scale_keeps_that_stretch_in_its_interval():
    # tools/fit_recovery.py's all-three case at N_z = 10 (data seed 101 at 4 N_x): the cost along D is flat
    # within the CA's noise out to 0.4 of the range and rises only at 0.8, and the fit ends at D's lower
    # bound. The slope of the profile's regression out to 0.8 put the curvature term at 0.1 of the range and
    # the interval at D 0.001..0.0052, excluding the truth 0.02 (grainca 0.3.0); the term must be at least
    # half the scale at which the cost first rises, so the interval covers the flat stretch.
    scene = {"lattice": {"nz": 10, "nx": 200, "seed": 1}, "time": {"dt": 0.002, "end": 1.0},
             "initial": {"kind": "powerlaw", "alpha": -2.0}, "comminution": {"k_b": 1.0, "beta": 0.2},
             "segregation": {"k_s": 0.5}, "mixing": {"D": 0.02}}
    params = {"comminution.k_b": (0.1, 10.0), "segregation.k_s": (0.05, 2.0), "mixing.D": (1e-3, 0.2)}
    obs = synthetic(scene, 101, 800, times=np.linspace(0, 1, 6), sizes=np.logspace(-5, 0, 21))
    base = copy.deepcopy(scene)
    base["comminution"]["k_b"], base["segregation"]["k_s"], base["mixing"]["D"] = 3.0, 0.2, 0.005
    res = grainca.fit(base, obs, params, seeds=[1000])
    found = [re.search(r"rises above the noise within ([0-9.e-]+) of the range.*\(([0-9.e-]+) of the range along it\)", n)
             for n in res.notes]
    found = [(float(m.group(1)), float(m.group(2))) for m in found if m]
    assert found, res.notes                    # the direction is resolved only far out (else no test here)
    assert all(reach >= scale / 2 for scale, reach in found), found
    lo, hi = res.interval["mixing.D"]
    assert lo <= 0.02 <= hi, (lo, hi)


# --------------------------------------------------------------------------- #
# Trials the engine refuses
# --------------------------------------------------------------------------- #

def test_an_upper_bound_the_time_step_cannot_reach_is_named_before_the_fit():
    # Strict fixed steps: by default the engine would split the steps of a large k_s into
    # sub-steps (docs/model.md) instead of refusing it.
    strict = copy.deepcopy(SEG)
    strict["segregation"]["substeps"] = "off"
    obs = synthetic(strict, seed=2, nx=100, times=TIMES[:3])
    with pytest.raises(ValueError, match=r"segregation.k_s: upper bound 50 .*largest admissible time.dt"):
        grainca.fit(strict, obs, {"segregation.k_s": (0.2, 50.0)})


def test_trials_refused_mid_run_score_a_penalty_and_are_reported(monkeypatch):
    # A refusal mid-run (in the strict mode, segregation.substeps = "off": c > 2 once comminution has
    # made s/sbar large) must not end the fit. Stand in for it: the engine refuses every trial with k_s > 2.
    real = fitting.CAModel.predict

    def predict(self, scene, seeds):
        if scene["segregation"]["k_s"] > 2.0:
            raise ValueError("segregation: c = rate*dt reaches 2.5 > 2 at step 40; the largest admissible "
                             "time.dt is 0.004")
        return real(self, scene, seeds)

    monkeypatch.setattr(fitting.CAModel, "predict", predict)
    obs = synthetic(SEG, seed=101, nx=400, times=TIMES[::2])
    res = grainca.fit(SEG, obs, {"segregation.k_s": (0.2, 5.0)}, bootstrap=0, model="ca")
    refused = [h for h in res.history if h["refused"]]
    assert refused and all(h["values"]["segregation.k_s"] > 2.0 for h in refused)
    assert any("refused by the engine" in n and "scored as a large cost" in n for n in res.notes)
    assert 0.7 < res.values["segregation.k_s"] < 1.4


# --------------------------------------------------------------------------- #
# Bad input: ValueError naming the problem, before any model run
# --------------------------------------------------------------------------- #

GOOD = {"time": TIMES[:3], "z": (np.arange(20) + 0.5) / 20, "mean_size": np.full((3, 20), 0.75)}


def _bad(**changes):
    d = {k: np.array(v, copy=True) for k, v in GOOD.items()}
    d.update(changes)
    return d


@pytest.mark.parametrize("params, observed, message", [
    ({"segregation.kk": (0.1, 1)}, GOOD, r"unknown key segregation.kk"),
    ({"mixing.D": (-1.0, 1.0)}, GOOD, r"mixing.D: lower bound -1 is refused by the scene: mixing.D must be >= 0"),
    ({"initial.fraction_small": (0.2, 1.5)}, GOOD, r"initial.fraction_small: upper bound 1.5 is refused"),
    ({"mixing.D": (0.1, 0.01)}, GOOD, r"lower bound 0.1 must be below upper bound 0.01"),
    ({"mixing.D": (0.0, float("nan"))}, GOOD, r"must be finite"),
    ({"lattice.nx": (10, 100)}, GOOD, r"lattice.nx: \[lattice\] holds no coefficient"),
    ({"segregation.mean": (0, 1)}, GOOD, r"segregation.mean is not a number"),
    ({"k_s": (0, 1)}, GOOD, r"dotted scene key"),
    ({}, GOOD, r"non-empty dict"),
    ({"mixing.D": "0:1"}, GOOD, r"pair of numbers"),
    ({"mixing.D": (0.001, 0.1)}, _bad(mean_size=np.where(np.eye(3, 20) > 0, np.nan, 0.75)),
     r"mean_size holds a NaN or infinite value \(at index \(0, 0\)\)"),
    ({"mixing.D": (0.001, 0.1)}, _bad(mean_size=np.full((3, 20), -0.5)), r"mean_size must be > 0.*-0.5"),
    ({"mixing.D": (0.001, 0.1)}, _bad(time=[0.0, 0.5, 2.0]), r"time = 2 is past the scene's end, time.end = 1"),
    ({"mixing.D": (0.001, 0.1)}, _bad(time=[0.0, 0.5, 0.4]), r"time must be strictly increasing"),
    ({"mixing.D": (0.001, 0.1)}, _bad(z=np.linspace(0.1, 1.2, 20)), r"z = 1.2 is above 1"),
    ({"mixing.D": (0.001, 0.1)}, _bad(mean_size=np.full((3, 19), 0.75)), r"mean_size has shape \(3, 19\)"),
    ({"mixing.D": (0.001, 0.1)}, _bad(sbar=1), r"unknown entry 'sbar'"),
    ({"mixing.D": (0.001, 0.1)}, {"time": [0.0]}, r"holds neither mean_size nor a grading"),
    ({"mixing.D": (0.001, 0.1)}, _bad(cdf=np.full((3, 20, 2), 0.5)), r"cdf needs size"),
    ({"mixing.D": (0.001, 0.1)}, _bad(cdf=np.full((3, 20, 2), 1.5), size=[0.5, 1.0]), r"cdf .* must lie in \[0, 1\]"),
    ({"mixing.D": (0.001, 0.1)}, _bad(cdf=np.tile([0.8, 0.2], (3, 20, 1)), size=[0.5, 1.0]),
     r"cdf must not decrease with size"),
    ({"mixing.D": (0.001, 0.1)}, _bad(cdf=np.full((3, 20, 2), 0.5), size=[-1.0, 1.0]), r"size must be > 0"),
])
def test_bad_input_is_refused_by_name_before_any_model_run(monkeypatch, params, observed, message):
    def no_run(*a, **k):
        raise AssertionError("a model ran before the input was checked")

    monkeypatch.setattr(fitting.CAModel, "predict", no_run)
    with pytest.raises(ValueError, match=message):
        grainca.fit(SEG, observed, params)


@pytest.mark.parametrize("kw, message", [
    (dict(weights={"mean_size": -1.0}), r"weights\['mean_size'\] must be finite and >= 0"),
    (dict(weights={"mean_size": np.ones((2, 2))}), r"weights\['mean_size'\] has shape \(2, 2\)"),
    (dict(weights={"sbar": 1.0}), r"weights: unknown entry 'sbar'"),
    (dict(seeds=[1, 1]), r"seeds must be distinct integers >= 0"),
    (dict(model="fv"), r"model must be 'auto', 'ca' or 'continuum'"),
    (dict(use=["grading"]), r"use includes grading, but the observations have none"),
    (dict(start={"mixing.D": 5.0}), r"start\['mixing.D'\] = 5.0 is outside the bounds"),
    (dict(start={"segregation.k_s": 1.0}), r"start: 'segregation.k_s' is not one of the fitted parameters"),
    (dict(tolerance=-0.01), r"tolerance must be a finite number > 0"),
    (dict(tolerance=0.01, model="ca"), r"tolerance chooses the model of model='auto'"),
    (dict(check_seeds=1), r"model='auto' chooses by a CA check .* check_seeds >= 2"),
    (dict(check_seeds=-1, model="continuum"), r"check_seeds must be an integer >= 0"),
    (dict(log_scale={"mixing.D": True}, params={"mixing.D": (0.0, 1.0)}),
     r"mixing.D: a logarithmic scale needs a lower bound > 0"),
])
def test_bad_options_are_refused_by_name(monkeypatch, kw, message):
    monkeypatch.setattr(fitting.CAModel, "predict", lambda *a, **k: pytest.fail("a model ran"))
    params = kw.pop("params", {"mixing.D": (0.001, 0.1)})
    with pytest.raises(ValueError, match=message):
        grainca.fit(SEG, GOOD, params, **kw)


def test_a_scene_with_cycles_is_refused():
    sc = copy.deepcopy(CRUSH)
    del sc["time"]["end"]
    sc["cycles"] = {"count": 2}
    with pytest.raises(ValueError, match=r"\[cycles\] has no time axis"):
        grainca.fit(sc, GOOD, {"comminution.k_b": (0.1, 10.0)})


# --------------------------------------------------------------------------- #
# Files, the CLI and the figure
# --------------------------------------------------------------------------- #

@pytest.fixture(scope="module")
def observed_file(tmp_path_factory):
    """An output file of the executable: SEG at N_x = 800, seed 101."""
    from _grainca_cli import run

    pytest.importorskip("h5py")
    d = tmp_path_factory.mktemp("fit")
    sc = copy.deepcopy(SEG)
    sc["lattice"].update(nx=800, seed=101)
    sc["output"] = {"every": 0.1}
    path = d / "truth.toml"
    path.write_text(grainca._core.scene_text(grainca.validate_scene(sc)))
    out = d / "truth.h5"
    r = run("run", path, "-o", out)
    assert r.returncode == 0, r.stderr
    base = d / "base.toml"
    base.write_text(grainca._core.scene_text(grainca.validate_scene(SEG)))
    return base, out


def test_an_output_file_is_read_as_observations(observed_file):
    base, out = observed_file
    obs = fitting.as_observation(out)
    f = grainca.open(out)
    np.testing.assert_array_equal(obs.mean_size, f.mean_size)
    np.testing.assert_array_equal(obs.z, f.z)
    assert obs.cdf is not None and obs.cdf.shape[0] <= 11
    # the cdf at the bins' upper edges is exact: at the last record, between 0.5 and 1 it is phi
    k = int(np.searchsorted(obs.size, 0.5))
    phi = (1.0 - f.mean_size[-1]) / 0.5
    np.testing.assert_allclose(obs.cdf[-1, :, k], phi, atol=1e-12)


def test_cli_writes_the_fitted_scene_the_figure_and_the_result(observed_file, tmp_path):
    from grainca import fit_cli

    base, out = observed_file
    code = fit_cli.main([str(base), str(out), "--param", "segregation.k_s=0.2:5", "--bootstrap", "2",
                         "--model", "ca", "-o", str(tmp_path / "fit")])
    assert code == 0
    toml = tmp_path / "fit" / "base_fit.toml"
    png = tmp_path / "fit" / "base_fit.png"
    js = json.loads((tmp_path / "fit" / "base_fit.json").read_text())
    sc = grainca.load_scene(toml)
    assert sc["segregation"]["k_s"] == pytest.approx(js["values"]["segregation.k_s"])
    # recovered within 3 reported standard errors (see test_recovers_k_s_and_D_within_the_reported_spread)
    assert abs(js["values"]["segregation.k_s"] - 1.0) <= 3 * js["uncertainty"]["segregation.k_s"]
    assert js["model"] == "ca" and js["uncertainty_method"].startswith("seeds")
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    grainca.Simulation(sc).run(steps=2)
    # the continuum from the command line: its check against the CA is in the result
    code = fit_cli.main([str(base), str(out), "--param", "segregation.k_s=0.2:5", "--model", "continuum",
                         "--check-seeds", "4", "-o", str(tmp_path / "fitc")])
    assert code == 0
    js = json.loads((tmp_path / "fitc" / "base_fit.json").read_text())
    assert js["model"] == "continuum" and len(js["model_check"]["seeds"]) == 4
    assert js["uncertainty_parts"]["model"]["segregation.k_s"] > 0


def test_cli_bad_input_is_one_error_line_and_exit_2(observed_file, tmp_path):
    base, out = observed_file
    cmd = [sys.executable, "-m", "grainca", "fit", str(base), str(out), "-o", str(tmp_path / "x")]
    r = subprocess.run(cmd + ["--param", "segregation.k_z=0.2:5"], capture_output=True, text=True, timeout=HANG)
    assert r.returncode == 2
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("grainca: error: ") and "segregation.k_z" in lines[0], r.stderr
    assert not (tmp_path / "x").exists(), "nothing is written for bad input"
    r = subprocess.run(cmd + ["--param", "segregation.k_s=5"], capture_output=True, text=True, timeout=HANG)
    assert r.returncode == 2 and "KEY=LO:HI" in r.stderr
    # argparse's own errors (a malformed or a missing option) are one line too, not its usage block
    for bad in (["--param", "bad"], [], ["--param", "mixing.D=0.001:0.1", "--bootstrap", "x"]):
        r = subprocess.run(cmd + bad, capture_output=True, text=True, timeout=HANG)
        lines = r.stderr.strip().splitlines()
        assert r.returncode == 2 and len(lines) == 1 and lines[0].startswith("grainca: error: "), (bad, r.stderr)
        assert "python -m grainca fit --help" in lines[0], r.stderr
    r = subprocess.run(cmd + ["--param", "mixing.D=0.001:0.1", "--param", "mixing.D=0.01:0.1"],
                       capture_output=True, text=True, timeout=HANG)
    assert r.returncode == 2 and "given twice" in r.stderr


def test_the_figure_shows_data_model_and_history(tmp_path):
    obs = synthetic(CRUSH, seed=7, nx=2000, times=np.linspace(0, 2, 3), sizes=SIZES)
    res = grainca.fit(CRUSH, obs, {"comminution.k_b": (0.1, 10.0)}, bootstrap=0, scan=3)
    fig = res.figure()
    titles = [ax.get_title() for ax in fig.axes]
    assert titles[0].startswith("row means") and titles[1].startswith("gradings") and titles[2] == (
        "objective history\n(CA evaluations are noisy: they scatter about the fit's cost)")   # a CA fit (issue 25)
    assert res.model == "ca"
    # the row-mean panel holds the data (points) and the model (lines) at each time shown
    lines = fig.axes[0].get_lines()
    assert len(lines) == 2 * 3
    np.testing.assert_allclose(lines[1].get_xdata(), res.prediction["mean_size"][0])
    import matplotlib.pyplot as plt

    plt.close(fig)
    p = res.figure(tmp_path / "f.png")
    with open(p, "rb") as f:
        assert f.read(8) == b"\x89PNG\r\n\x1a\n"
    text = str(res)
    assert "comminution.k_b = " in text and "uncertainty: curvature only" in text
