"""The continuum with advection ([flow]; docs/continuum.md section 14, docs/flow.md).

(a) the continuum's advection is the exact residence-time recurrence of the CA's schedule
    (and, at an integer rate, the negative binomial), to round-off;
(b) the CA's tracer outflow matches that exact distribution within its sampling error;
(c) the CA at large N_x matches the continuum with advection on a coupled scene;
(d) at constant inflow the continuum's stations reach a steady state and the CA's
    fluctuate about it.
A scene without [flow] solves to the same bits as before the station axis existed.
"""

from __future__ import annotations

import importlib.util
import math
import subprocess
import sys
from pathlib import Path

import h5py
import numpy as np
import pytest
import scipy.stats

import grainca.continuum as C
import grainca

from _grainca_cli import run

SMALL, LARGE = 0.2, 1.0     # the inflow's tracer and the resident grains
#: the last commit whose solve had no station axis
BEFORE = "8bc17a5"


def tracer_scene(nx: int, velocity, stations: int, dt: float, dx: float, end: float, seed: int = 1,
                 every: float | None = None) -> dict:
    """Every rule but advection off: the stations start all large, the inflow is all small."""
    nz = len(velocity) if isinstance(velocity, (list, tuple)) else 4
    sc = {"lattice": {"nz": nz, "nx": nx, "seed": seed}, "time": {"dt": dt, "end": end},
          "initial": {"kind": "bidisperse", "small": SMALL, "large": LARGE, "fraction_small": 0.0},
          "flow": {"stations": stations, "dx": dx, "velocity": velocity,
                   "inflow": {"kind": "bidisperse", "small": SMALL, "large": LARGE, "fraction_small": 1.0}}}
    if every is not None:
        sc["output"] = {"every": every}
    return sc


# --------------------------------------------------------------------------- #
# The exact residence-time distribution, computed here from docs/flow.md alone
# --------------------------------------------------------------------------- #

def moved(r: float, n: int) -> int:
    """m(n) = C(n + 1) - C(n), C(n) = n floor(r) + floor(n frac(r)) (docs/flow.md), in Python floats."""
    w = math.floor(r)
    f = r - w
    c = lambda k: int(k * w) + math.floor(k * f)   # noqa: E731
    return c(n + 1) - c(n)


def exact_tracer(r: float, nx: int, stations: int, steps: int):
    """f_c(n) for n = 0..steps (the expected tracer fraction of station c, a step change of the
    inflow at step 0) and the expected tracer cells of the outflow by the end of each step,
    sum_{j < n} m(j) f_{N_c - 1}(j): the recurrence f_c(n + 1) = (1 - q) f_c(n) + q f_{c-1}(n)."""
    f = np.zeros((steps + 1, stations))
    out = np.zeros(steps + 1)
    for n in range(steps):
        m = moved(r, n)
        q = m / nx
        out[n + 1] = out[n] + m * f[n, -1]
        prev = np.concatenate([[1.0], f[n, :-1]])
        f[n + 1] = (1 - q) * f[n] + q * prev
    return f, out


def rates(sc) -> list:
    """r_i = N_x u_i dt / dx of every row (velocity given as numbers)."""
    nx, dt, dx = sc["lattice"]["nx"], sc["time"]["dt"], sc["flow"]["dx"]
    v = sc["flow"]["velocity"]
    return [nx * u * dt / dx for u in v]


@pytest.mark.parametrize("velocity, dt", [([0.25, 0.5, 1.0], 0.125),       # r = 2, 4, 8: q constant
                                          ([0.13, 0.371, 0.9], 0.1)])       # r fractional: q(n) varies
def test_advection_alone_is_the_exact_residence_time_recurrence(velocity, dt, tmp_path):
    nx, nc, steps = 64, 5, 300
    sc = tracer_scene(nx, velocity, nc, dt, 1.0, steps * dt)
    res = C.solve(sc, np.arange(steps + 1) * dt)
    assert res.phi.shape == (steps + 1, nc, len(velocity), 2) and res.mean_size.shape == (steps + 1, nc, len(velocity))
    assert list(res.sizes) == [SMALL, LARGE]
    assert np.allclose(res.station, (np.arange(nc) + 0.5) * 1.0)
    for i, r in enumerate(rates(sc)):
        f, out = exact_tracer(r, nx, nc, steps)
        assert np.allclose(res.phi[:, :, i, 0], f, rtol=0, atol=1e-13)
        assert np.allclose(res.outflow[:, i, 0], out, rtol=1e-12, atol=1e-12)
        # every cell that left is counted, tracer or resident: exactly C_i(n) cells
        total = np.array([sum(moved(r, j) for j in range(n)) for n in range(steps + 1)])
        assert np.allclose(res.outflow[:, i, :].sum(axis=1), total, rtol=1e-13, atol=1e-12)
        assert np.allclose(res.inflow[:, i, 0], total, rtol=0, atol=0)
    ds = res.to_xarray()
    assert ds["mean_size"].dims == ("time", "station", "z") and ds["outflow_grading"].dims == ("time", "z", "size")
    assert np.allclose(ds["outflow_grading"].sum("size"), res.outflow.sum(axis=-1), rtol=1e-12)
    # Written in a channel's layout (docs/flow.md), it reads back as the engine's files do.
    out = grainca.open(res.write(tmp_path / "tracer.h5"))
    assert out.model == "continuum" and out.stations == nc
    assert out.station.tobytes() == ((np.arange(nc) + 0.5) * 1.0).tobytes()
    assert out.mean_size.tobytes() == res.mean_size.tobytes()
    assert np.array_equal(out.outflow_grading, res.outflow_grading()) and np.array_equal(
        out.inflow_grading, res.inflow_grading())
    assert np.array_equal(out.lattice_outflow_grading, out.outflow_grading[-1])
    assert out.lattice.shape == (nc, len(velocity), nx) and np.isnan(out.lattice).all()
    assert np.allclose(out.outflow_grading.sum(axis=-1), res.outflow.sum(axis=-1), rtol=1e-12)
    # stations keep their volume; the mean size is the grading's
    assert np.allclose(res.phi.sum(axis=-1), 1.0, atol=1e-14)
    assert np.allclose(res.mean_size, res.phi @ res.sizes, atol=0)


def test_at_an_integer_rate_the_outflow_is_the_negative_binomial_residence_time():
    """r = N_x u dt / dx whole: q = r / N_x every step, so a grain's steps to leave N_c stations
    (at most one a step, each step with chance q) are N_c plus a negative binomial's failures:
    the outflow of step n is tracer with probability P(T <= n) = nbinom.cdf(n - N_c; N_c, q)."""
    nx, nc, steps = 64, 4, 400
    sc = tracer_scene(nx, [0.25, 0.5, 1.0], nc, 0.125, 1.0, steps * 0.125)
    res = C.solve(sc, np.arange(steps + 1) * 0.125)
    n = np.arange(steps)
    for i, r in enumerate(rates(sc)):
        assert r == int(r)
        q = r / nx
        fraction = np.diff(res.outflow[:, i, 0]) / r          # the tracer fraction of step n's outflow
        assert np.allclose(fraction, scipy.stats.nbinom.cdf(n - nc, nc, q), rtol=0, atol=1e-13)


# --------------------------------------------------------------------------- #
# The CA (the grainca executable) against the exact distribution
# --------------------------------------------------------------------------- #

def run_ca(sc: dict, tmp_path, name: str) -> dict:
    """Run the scene with the executable (one thread) and read what the tests compare."""
    scene = tmp_path / f"{name}.toml"
    scene.write_text(grainca._core.scene_text(grainca.validate_scene(sc)))
    out = tmp_path / f"{name}.h5"
    r = run("run", scene, "-o", out, "--threads", "1")
    assert r.returncode == 0, r.stderr
    with h5py.File(out, "r") as f:
        return {k: f[k][...] for k in ("time", "step", "mean_size", "grading", "outflow_grading", "size") if k in f}


def residents_out(r: float, nx: int, stations: int, steps: int):
    """The mean and the exact variance of R(n), the cells of one row that were in the channel at
    step 0 (N_x in each station) and have left the last station by the end of step n, n = 0..steps.

    One grain moves at most one station a step, in step n with chance q(n) = m(n) / N_x: its
    station is a Markov chain (absorbed at N_c, the outflow), P_c(n) its chance to be out by n
    from station c. Two grains interact only when they share a station at a step: the m leaving
    cells are a uniform m-subset of the N_x (without replacement), so both leave with chance
    m (m - 1) / (N_x (N_x - 1)), one alone m (N_x - m) / (N_x (N_x - 1)); in different stations
    they move independently (each station draws its own). The pair's two positions are then a
    Markov chain too, and Var R = sum_g P_g (1 - P_g) + sum_{g != h} (P(g, h both out) - P_g P_h)
    over the N_c N_x grains, exactly."""
    S = stations + 1
    where = np.arange(stations)
    one = np.zeros((stations, S))                  # [start, position]
    one[where, where] = 1.0
    pair = np.zeros((stations, stations, S, S))    # [start a, start b, position a, position b]
    pair[where[:, None], where[None, :], where[:, None], where[None, :]] = 1.0
    pairs = np.full((stations, stations), float(nx) * nx)   # ordered pairs of grains per pair of starts
    pairs[where, where] = nx * (nx - 1.0)
    mean, var = np.zeros(steps + 1), np.zeros(steps + 1)
    for n in range(steps):
        m, N = moved(r, n), nx
        move = np.eye(S)
        move[where, where], move[where, where + 1] = 1 - m / N, m / N
        one = one @ move
        together = pair[:, :, where, where].copy()            # both in station a < N_c
        pair[:, :, where, where] = 0.0
        pair = np.einsum("xyab,ac,bd->xycd", pair, move, move)
        both, alone, neither = m * (m - 1) / (N * (N - 1)), m * (N - m) / (N * (N - 1)), \
            (N - m) * (N - m - 1) / (N * (N - 1))
        pair[:, :, where, where] += neither * together
        pair[:, :, where + 1, where] += alone * together
        pair[:, :, where, where + 1] += alone * together
        pair[:, :, where + 1, where + 1] += both * together
        p = one[:, stations]
        mean[n + 1] = nx * p.sum()
        var[n + 1] = nx * (p * (1 - p)).sum() + (pairs * (pair[:, :, stations, stations] - np.outer(p, p))).sum()
    return mean, var


def test_the_cas_tracer_outflow_has_the_exact_residence_time_distribution(tmp_path):
    nx, nc, dt, steps = 3000, 4, 0.1, 300
    velocity = [0.13, 0.371, 0.9]                 # q(n) alternates between two values in each row
    seeds = (11, 12)
    exact_rows = [exact_tracer(r, nx, nc, steps)[1] for r in rates(tracer_scene(nx, velocity, nc, dt, 1.0, 1.0))]
    counted = 0.0
    for seed in seeds:
        sc = tracer_scene(nx, velocity, nc, dt, 1.0, steps * dt, seed=seed, every=10 * dt)
        ca = run_ca(sc, tmp_path, f"tracer{seed}")
        tracer_bins = ca["size"] < 0.5 * (SMALL + LARGE)
        counted = counted + ca["outflow_grading"][:, :, tracer_bins].sum(axis=2)   # (records, rows)
        n = ca["step"]
        for i, r in enumerate(rates(sc)):
            # volume is exact: every record's outflow is C_i(n) cells, tracer or not
            assert np.array_equal(ca["outflow_grading"][:, i, :].sum(axis=1),
                                  [sum(moved(r, j) for j in range(k)) for k in n])
    # The tracer cells out by step n are S(n) = C(n) - R(n): C(n) the cells out (exact, no
    # randomness), R(n) the residents among them, whose mean and variance residents_out computes
    # exactly. The cells of one step are not independent draws of the tank: a station's row
    # sends exactly m of its N_x cells, without replacement, so two grains of one station are
    # negatively correlated, and Var R is far below the sum_g P_g (1 - P_g) of independent
    # grains (2 to 10 times smaller in sigma here; 24 seeds of this scene measured the exact
    # sigma to their sampling error). Seeds are independent: the variances add. Bound: 5 sigmas
    # at every record and row where Var R >= 1 cell^2 (below, R is a handful of cells, no normal
    # bound applies); about 60 comparisons, a false alarm ~ 60 x 6e-7.
    for i, r in enumerate(rates(sc)):
        mean, var = (a[n] for a in residents_out(r, nx, nc, steps))
        expected = exact_rows[i][n]
        total = np.array([sum(moved(r, j) for j in range(k)) for k in n])
        assert np.allclose(expected, total - mean, rtol=1e-12, atol=1e-8)   # E S = C - E R: the recurrence
        sigma = np.sqrt(len(seeds) * var)
        err = counted[:, i] - len(seeds) * expected
        normal = var >= 1
        assert normal.sum() >= 10
        print(f"row {i}: r = {r:.4g}, largest |error| / sigma {np.max(np.abs(err[normal]) / sigma[normal]):.2f}")
        assert np.all(np.abs(err[normal]) <= 5 * sigma[normal]), (i, err, sigma)
        # the test can tell: the expectation of a flow 2 % faster is beyond the bound
        faster = exact_tracer(1.02 * r, nx, nc, steps)[1][n]
        assert np.max(np.abs(len(seeds) * (faster - expected))[normal] / sigma[normal]) > 5


# --------------------------------------------------------------------------- #
# The CA against the continuum with advection: a coupled scene at large N_x
# --------------------------------------------------------------------------- #

COUPLED_V = [0.5 + 0.1 * i for i in range(8)]     # every row flows: the slowest crosses the channel in 2
COUPLED_T = np.arange(17) * 0.5                    # to t = 8, four residence times of the slowest row
SEEDS = (1, 2, 3)


def coupled_scene(seed: int, flow: bool) -> dict:
    """Segregation and mixing on 8 x 10^4 cells a station, 4 stations of dx = 0.25 (a channel
    of length 1); the inflow is [initial]'s grading, so the closed column (flow = False) is the
    same material on the same rows, and its difference from the continuum is the CA's own."""
    sc = {"lattice": {"nz": 8, "nx": 10_000, "seed": seed}, "time": {"dt": 0.01, "end": float(COUPLED_T[-1])},
          "initial": {"kind": "powerlaw", "alpha": -2.0}, "segregation": {"k_s": 1.0}, "mixing": {"D": 0.005},
          "output": {"every": 0.5}}
    if flow:
        sc["flow"] = {"stations": 4, "dx": 0.25, "velocity": COUPLED_V}
    return sc


@pytest.fixture(scope="module")
def coupled(tmp_path_factory):
    """The CA (3 seeds) and the continuum of the coupled scene, with and without [flow]."""
    tmp = tmp_path_factory.mktemp("coupled")
    ca = {flow: [run_ca(coupled_scene(s, flow), tmp, f"{'flow' if flow else 'closed'}{s}") for s in SEEDS]
          for flow in (True, False)}
    for runs in ca.values():
        assert all(np.allclose(r["time"], COUPLED_T) for r in runs)
    cont = {flow: C.solve(coupled_scene(1, flow), COUPLED_T, dt=0.01) for flow in (True, False)}
    return {flow: (np.array([r["mean_size"] for r in ca[flow]]), cont[flow]) for flow in (True, False)}


def pooled_se(runs: np.ndarray) -> float:
    """The standard error of a mean over seeds, the seeds' variance pooled over every entry of
    the last axes (times, stations, rows: (seeds - 1) x entries degrees of freedom, so that
    4 standard errors are a 4-sigma bound and not the heavy tail of a 2-seed estimate)."""
    return float(np.sqrt(runs.var(axis=0, ddof=1).mean() / runs.shape[0]))


def floor(coupled, times) -> float:
    """The CA's own departure from its mean field on this material, rows and N_x: the closed
    column's largest |CA - continuum| over rows at ``times`` (docs/continuum.md section 12: at
    large N_x a residual stays, the wander of each column's fronts, which the row mean averages
    into a smeared front; it does not shrink with N_x). In a channel advection replaces cells
    at random columns, which breaks up the columns' fronts, so a station is no further from the
    mean field than the closed column."""
    ca, cont = coupled[False]
    k = np.isin(COUPLED_T, times)
    return float(np.abs(ca.mean(axis=0)[k] - cont.mean_size[k]).max())


def test_the_ca_follows_the_continuum_with_advection_on_a_coupled_scene(coupled):
    ca, cont = coupled[True]
    assert cont.mean_size.shape == ca.shape[1:] == (COUPLED_T.size, 4, 8)
    early = (COUPLED_T > 0) & (COUPLED_T <= 2)      # the transient: advection and sorting both at work
    diff = np.abs(ca.mean(axis=0) - cont.mean_size)[early]
    se = np.hypot(pooled_se(ca[:, early]), pooled_se(coupled[False][0][:, early]))
    tol = floor(coupled, COUPLED_T[early]) + 4 * se
    print(f"|CA - continuum| with advection: mean {diff.mean():.4f}, max {diff.max():.4f}; closed floor "
          f"{floor(coupled, COUPLED_T[early]):.4f}, se {se:.5f}")
    assert diff.max() <= tol
    # and the mean over stations, rows and times, against the closed column's mean difference
    closed_ca, closed = coupled[False]
    closed_diff = np.abs(closed_ca.mean(axis=0) - closed.mean_size)[early]
    assert diff.mean() <= closed_diff.mean() + 4 * se
    # the test can tell: the same stations without advection are far outside the bound
    still = np.abs(ca.mean(axis=0) - closed.mean_size[:, None, :])[early]
    assert still.max() > 2 * tol


def test_at_constant_inflow_the_stations_reach_the_same_steady_state(coupled):
    ca, cont = coupled[True]
    # The continuum stops changing: over the last residence time of the slowest row
    # (N_c dx / min u = 2) its stations move by less than a tenth of the CA's standard error
    # at this N_x (far below anything the CA can see), having moved by more than 0.01 in the first.
    steps_per_residence = int(round(4 * 0.25 / min(COUPLED_V) / 0.5))
    first = np.abs(cont.mean_size[steps_per_residence] - cont.mean_size[0]).max()
    last = np.abs(cont.mean_size[-1] - cont.mean_size[-1 - steps_per_residence]).max()
    se_one_record = float(np.sqrt(ca.var(axis=0, ddof=1)[COUPLED_T >= 6].mean()))
    print(f"continuum: change over the first residence time {first:.3g}, over the last {last:.3g}; "
          f"CA standard deviation of a record {se_one_record:.3g}")
    assert first > 0.01 and last < 0.1 * se_one_record
    # The CA's stations, averaged over the steady window (t >= 6) and the seeds, sit at the
    # continuum's steady state within the CA's own departure from its mean field (the closed
    # column's at the same times) plus 4 standard errors of the seed mean.
    window = COUPLED_T >= 6
    steady = ca[:, window].mean(axis=1)                       # (seeds, stations, rows)
    se = np.hypot(pooled_se(steady), pooled_se(coupled[False][0][:, window].mean(axis=1)))
    off = np.abs(steady.mean(axis=0) - cont.mean_size[-1])
    print(f"CA window mean - continuum steady state: mean {off.mean():.4f}, max {off.max():.4f}, "
          f"floor {floor(coupled, COUPLED_T[window]):.4f}, se {se:.5f}")
    assert off.max() <= floor(coupled, COUPLED_T[window]) + 4 * se
    # and the CA has stopped drifting: its window halves agree within their sampling error
    # (no floor: the same model on both sides)
    a, b = ca[:, (COUPLED_T >= 6) & (COUPLED_T < 7)].mean(axis=1), ca[:, COUPLED_T >= 7].mean(axis=1)
    drift = np.abs((b - a).mean(axis=0))
    assert drift.max() <= 4 * pooled_se(b - a) + np.abs(cont.mean_size[-1] - cont.mean_size[-3]).max()


# --------------------------------------------------------------------------- #
# A scene without [flow] keeps its bits; bad arguments of a flow solve
# --------------------------------------------------------------------------- #

@pytest.fixture(scope="module")
def solve_before(tmp_path_factory):
    """grainca.continuum.solve as it was before the station axis (commit BEFORE), imported from
    the repository's history as a sibling package of grainca.continuum."""
    repo = Path(__file__).resolve().parents[2]
    where = tmp_path_factory.mktemp("before")
    try:
        names = subprocess.run(["git", "-C", str(repo), "ls-tree", "--name-only", BEFORE, "python/grainca/continuum/"],
                               capture_output=True, text=True, check=True).stdout.split()
        for name in names:
            text = subprocess.run(["git", "-C", str(repo), "show", f"{BEFORE}:{name}"], capture_output=True,
                                  text=True, check=True).stdout
            (where / Path(name).name).write_text(text)
    except (OSError, subprocess.CalledProcessError):
        pytest.skip(f"the solver of before is read from the git history ({BEFORE}), which this checkout lacks")
    spec = importlib.util.spec_from_file_location("grainca._continuum_before", where / "__init__.py",
                                                  submodule_search_locations=[str(where)])
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module
    try:
        spec.loader.exec_module(module)
        yield module.solve
    finally:
        for name in [n for n in sys.modules if n.startswith(spec.name)]:
            del sys.modules[name]


REPO_SCENES = Path(__file__).resolve().parents[2] / "scenes"


@pytest.mark.parametrize("scene, times, kw", [
    (REPO_SCENES / "quick.toml", [0, 0.5, 1.0], {}),
    ({"lattice": {"nz": 20, "nx": 1000, "seed": 1}, "time": {"dt": 0.001, "end": 2.0},
      "initial": {"kind": "powerlaw", "alpha": -2.0}, "segregation": {"k_s": 1.0}, "mixing": {"D": 0.01}},
     [0, 0.3, 1.0], {}),
    ({"lattice": {"nz": 10, "nx": 100, "seed": 1}, "time": {"dt": 0.01, "end": 2.0},
      "initial": {"kind": "layered", "small": 0.5, "large": 1.0, "fraction_small": 0.45},
      "segregation": {"k_s": 0.5}, "mixing": {"D": 0.002}, "shear": {"profile": "inclined"}}, [0, 0.7, 2.0],
     {"form": "paper"})], ids=["quick", "powerlaw", "layered-paper"])
def test_a_scene_without_flow_solves_to_the_bits_of_before(solve_before, scene, times, kw):
    new, old = C.solve(scene, times, **kw), solve_before(scene, times, **kw)
    for name in ("t", "z", "mean_size", "phi", "sizes"):
        assert np.array_equal(getattr(new, name), getattr(old, name)), name
    assert (new.edges is None) == (old.edges is None) and (new.edges is None or np.array_equal(new.edges, old.edges))
    assert np.array_equal(new.grading(), old.grading())
    assert np.array_equal(new.cdf([0.1, 0.3, 0.9]), old.cdf([0.1, 0.3, 0.9]))
    assert new.info == old.info and new.station is None and new.outflow is None


def test_stations_that_do_not_flow_are_each_the_closed_column_bit_for_bit():
    """velocity 0: every station takes the closed column's steps (a binary dt, so the closed
    solve's accumulated time lands on each step exactly and both take the same spans)."""
    closed = {"lattice": {"nz": 6, "nx": 1000, "seed": 1}, "time": {"dt": 0.125, "end": 2.0},
              "initial": {"kind": "powerlaw", "alpha": -2.0}, "segregation": {"k_s": 0.5}, "mixing": {"D": 0.01},
              "comminution": {"k_b": 0.2, "beta": 0.3}}
    t = [0.0, 0.5, 2.0]
    ref = C.solve(closed, t, dt=0.125)
    res = C.solve({**closed, "flow": {"stations": 3, "dx": 0.5, "velocity": 0.0}}, t)
    for c in range(3):
        assert np.array_equal(res.phi[:, c], ref.phi)
    assert not res.outflow.any()


def test_a_flow_solve_refuses_times_and_steps_off_the_engines_steps():
    sc = tracer_scene(64, [0.25, 0.5, 1.0], 3, 0.125, 1.0, 1.0)
    with pytest.raises(ValueError, match=r"t = 0.3 is not a whole number of steps of time.dt = 0.125"):
        C.solve(sc, [0.0, 0.3])
    with pytest.raises(ValueError, match=r"dt = 0.2 must be a whole number of the scene's time.dt = 0.125"):
        C.solve(sc, [0.0, 0.5], dt=0.2)
    with pytest.raises(ValueError, match="flow.velocity given as 3 numbers is defined on the scene's 3 rows"):
        C.solve(sc, [0.0, 0.5], nz=6)
    with pytest.raises(ValueError, match="no \\[flow\\] table"):
        C.solve({k: v for k, v in sc.items() if k != "flow"}, [0.0]).outflow_grading()
    # a whole multiple of the step is taken: the mechanisms over 2 steps, then 2 advection steps
    two = C.solve(sc, [0.0, 0.5, 1.0], dt=0.25)
    assert two.info["split_steps"] == 4 and two.info["engine_steps"] == 8
    assert np.allclose(two.phi, C.solve(sc, [0.0, 0.5, 1.0]).phi, atol=0)   # advection alone: the same


@pytest.mark.parametrize("inflow, row_mean", [
    ({"kind": "bidisperse", "small": 0.3, "large": 0.9, "fraction_small": 0.37}, lambda i: 0.37 * 0.3 + 0.63 * 0.9),
    ({"kind": "layered", "small": 0.3, "large": 0.9, "fraction_small": 0.5}, lambda i: 0.3 if i < 3 else 0.9),
    ({"kind": "powerlaw", "alpha": -2.0}, lambda i: 5.0 / 6.0)])    # E U^(1/5) = 5/6
def test_the_inflow_enters_with_the_grading_the_engine_draws_from(inflow, row_mean):
    """Advection alone, 6 rows (layered: round(0.5 x 6) = 3 small rows): what entered station 0
    has, row by row, the inflow's volume and mean size exactly, and the stations tend to it."""
    sc = {"lattice": {"nz": 6, "nx": 50, "seed": 1}, "time": {"dt": 0.5, "end": 40.0},
          "initial": {"kind": "bidisperse", "small": 0.5, "large": 1.0, "fraction_small": 0.5},
          "flow": {"stations": 2, "dx": 1.0, "velocity": 1.0, "inflow": inflow}}
    res = C.solve(sc, [0.0, 40.0])
    entered = res.inflow[-1]
    assert np.allclose(entered.sum(axis=1), 80 * 25)          # r = 25 cells a step, 80 steps
    expected = np.array([row_mean(i) for i in range(6)])
    assert np.allclose(entered @ res.sizes / entered.sum(axis=1), expected, rtol=1e-12)
    assert np.allclose(res.mean_size[-1], expected[None, :], rtol=1e-9)   # flushed: (1/2)^80 of the start left


def test_the_grading_bins_reach_an_inflow_coarser_than_the_column(tmp_path):
    # Fines (0.02 | 0.05) fed with 0.2 | 1.0: the engine's bins (and the continuum's, which mirror
    # them) reach the inflow's largest size, so the deposit's grading puts the inflow's two sizes in
    # their own bins; sized from the initial column alone they stopped at 0.1, where every inflow
    # grain was counted.
    sc = tracer_scene(nx=200, velocity=[0.5, 1.0], stations=2, dt=0.01, dx=0.5, end=0.5)
    sc["initial"].update(small=0.02, large=0.05, fraction_small=0.5)
    ca = run_ca(sc, tmp_path, "coarse")
    res = C.solve(grainca.validate_scene(sc), [0.0, 0.5])
    np.testing.assert_array_equal(res.size_edges(), ca["size"])
    assert ca["size"][-1] >= LARGE
    out = ca["outflow_grading"][-1].sum(axis=0)          # cells per bin, over the rows
    bins = {s: int(np.searchsorted(ca["size"], s)) for s in (0.02, 0.05, SMALL, LARGE)}
    assert out[bins[LARGE]] == 0 and out[bins[SMALL]] > 0   # the inflow is all small; nothing else left
    assert out.sum() == sum(out[b] for b in set(bins.values()))
