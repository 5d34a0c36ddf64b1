"""Run one member of a figure (one scene, one seed) and reduce it to what the
figure and the report need. Runs in a worker process; returns numpy data in the
result type of its kind (results.py).

Every runner takes ``(scene, record, report)``, where ``report(done)`` is told the
cell-updates done so far (for the progress bar). A ``Task`` is one such run, of the
CA or of the continuum's mirror of a kind.
"""

from __future__ import annotations

import math
import time as _time
from dataclasses import dataclass

import numpy as np

from .. import analysis
from ..simulation import Simulation
from .results import BoxcountResult, ColumnResult, ComminutionResult, CyclesResult

#: sizes at which gradings are stored for the figures: 1e-12 .. 1, 10 per decade
PLOT_SIZES = analysis.log_sizes(1e-12, 1.0, 121)
#: the paper's power-law fit window
FIT = dict(smin=1e-4, smax=1e-1, n=31)
#: steps per cycle of crushing, only to weight the progress bar (measured cycles
#: take of order 10^2 steps; the bar corrects itself as cycles finish)
STEPS_PER_CYCLE_GUESS = 250


def alpha_or_nan(cells, **kw):
    """alpha over the paper's window, or nan when too few sizes fall in it."""
    try:
        return analysis.fractal_dimension(cells, **{**FIT, **kw}).alpha
    except ValueError:
        return float("nan")


def number_alpha_or_nan(cells):
    """alpha from the number curve N(>s) ~ s^-alpha over the fit window."""
    sizes = analysis.log_sizes(FIT["smin"], FIT["smax"], FIT["n"])
    n = analysis.number_curve(np.ravel(cells), sizes)
    keep = n > 0
    if np.count_nonzero(keep) < 3:
        return float("nan")
    slope = np.polyfit(np.log(sizes[keep]), np.log(n[keep]), 1)[0]
    return float(-slope)


def cells_of(scene):
    return scene["lattice"]["nz"] * scene["lattice"]["nx"]


def cost(scene, kind):
    """Cell-updates a member costs at most (the progress bar's weight)."""
    if kind == "cycles":
        return cells_of(scene) * scene["cycles"]["count"] * STEPS_PER_CYCLE_GUESS
    return cells_of(scene) * max(1, round(scene["time"]["end"] / scene["time"]["dt"]))


def _times(end, every, extra=()):
    n = int(math.floor(end / every + 1e-9))
    grid = [k * every for k in range(1, n + 1)]
    ts = sorted(set(round(t, 12) for t in grid + [float(x) for x in extra] + [end] if 0 < t <= end + 1e-12))
    return ts


def _progress(sim, report):
    cells = sim.lattice.size
    return (lambda steps, t: report(steps * cells)) if report else None


def run_comminution(scene, record, report=None, threads=1):
    sim = Simulation(scene, threads=threads)
    end = scene["time"]["end"]
    snaps = [float(t) for t in record.get("snapshots", [0.0, end])]
    ts = _times(end, float(record.get("alpha_every", end / 20)), snaps)
    cb = _progress(sim, report)
    out_t, out_alpha, gradings, snap_t = [0.0], [alpha_or_nan(sim.lattice[0])], [], []
    out_mean = [float(np.mean(sim.lattice[0]))]
    absorbed_at = float("nan")
    if 0.0 in snaps:
        gradings.append(analysis.grading(sim.lattice[0], PLOT_SIZES))
        snap_t.append(0.0)
    start = _time.perf_counter()
    for t in ts:
        if not sim.absorbing():
            sim.run(until=t, progress=cb)
            if sim.absorbing() and math.isnan(absorbed_at):
                absorbed_at = sim.time
        out_t.append(t)
        out_alpha.append(alpha_or_nan(sim.lattice[0]))
        out_mean.append(float(np.mean(sim.lattice[0])))
        if any(abs(t - s) < 1e-9 for s in snaps):
            gradings.append(analysis.grading(sim.lattice[0], PLOT_SIZES))
            snap_t.append(t)
    return ComminutionResult(t=np.array(out_t), alpha=np.array(out_alpha), mean_size=np.array(out_mean),
                             snap_t=np.array(snap_t), gradings=np.array(gradings), sizes=PLOT_SIZES,
                             absorbed_at=absorbed_at, steps=sim.steps, cells=sim.lattice.size,
                             wall=_time.perf_counter() - start)


def run_boxcount(scene, record, report=None, threads=1):
    sim = Simulation(scene, threads=threads)
    start = _time.perf_counter()
    sim.run(progress=_progress(sim, report))
    wall = _time.perf_counter() - start
    row = np.array(sim.lattice[0])
    nx = row.size
    lmin = min(nx, int(record.get("smallest_window", 1000)))
    n = int(record.get("windows", 10))
    Ls = np.unique(np.round(np.logspace(np.log10(lmin), np.log10(nx), n)).astype(int))
    centres = [int(round(c * nx)) % nx for c in record.get("centres", [0.0, 0.25, 0.5, 0.75])]
    alpha = np.array([[alpha_or_nan(row, window=(a, int(L))) for L in Ls] for a in centres])
    return BoxcountResult(L=Ls, centres=np.array(centres), alpha=alpha, alpha_all=alpha_or_nan(row),
                          steps=sim.steps, cells=nx, wall=wall)


def run_cycles(scene, record, report=None, threads=1):
    sim = Simulation(scene, threads=threads)
    count = scene["cycles"]["count"]
    marks = sorted(set([c for c in record.get("cycles", [0, count]) if c <= count] + [0, count]))
    total = cost(scene, "cycles")
    per_cycle = total / max(1, count)
    out = dict(cycles=[], gradings=[], numbers=[], alpha=[], alpha_number=[], steps_per_cycle=[])
    start = _time.perf_counter()

    def keep(c):
        row = sim.lattice[0]
        out["cycles"].append(c)
        out["gradings"].append(analysis.grading(row, PLOT_SIZES))
        out["numbers"].append(analysis.number_curve(row, PLOT_SIZES))
        out["alpha"].append(alpha_or_nan(row))
        out["alpha_number"].append(number_alpha_or_nan(row))

    if 0 in marks:
        keep(0)
    for c in range(1, count + 1):
        before = sim.steps
        sim.run(cycles=1)
        out["steps_per_cycle"].append(sim.steps - before)
        if report:
            report(c * per_cycle)
        if c in marks:
            keep(c)
    return CyclesResult(**{k: np.array(v) for k, v in out.items()}, sizes=PLOT_SIZES, steps=sim.steps,
                        cells=sim.lattice.size, wall=_time.perf_counter() - start)


def run_column(scene, record, report=None, threads=1):
    """N_z > 1: segregation, mixing, comminution in any combination."""
    sim = Simulation(scene, threads=threads)
    nz, nx = sim.lattice.shape
    end = scene["time"]["end"]
    depths = [float(z) for z in record.get("depths", [0.9, 0.5, 0.1])]
    rows = [min(nz - 1, int(z * nz)) for z in depths]
    alpha_times = [float(t) for t in record.get("alpha_times", [])]
    grading_times = [float(t) for t in record.get("grading_times", [])]
    ts = _times(end, float(record.get("every", end / 100)), alpha_times + grading_times)
    cb = _progress(sim, report)

    def depth_gradings():
        return np.array([analysis.grading(sim.lattice[i], PLOT_SIZES) for i in rows])

    out = dict(t=[0.0], sbar=[sim.row_mean().copy()], initial_gradings=depth_gradings(),
               alpha_t=[], alpha=[], grading_t=[], gradings_at=[])
    start = _time.perf_counter()
    for t in ts:
        sim.run(until=t, progress=cb)
        out["t"].append(t)
        out["sbar"].append(sim.row_mean().copy())
        if any(abs(t - a) < 1e-9 for a in alpha_times):
            out["alpha_t"].append(t)
            out["alpha"].append(alpha_or_nan(sim.lattice))
        if any(abs(t - g) < 1e-9 for g in grading_times):
            out["grading_t"].append(t)
            out["gradings_at"].append(depth_gradings())
    res = {k: np.array(v) for k, v in out.items()}
    res["final_gradings"] = depth_gradings()
    res["lognormal"] = None
    if record.get("lognormal", False):
        fits = []
        for i in rows:
            try:
                f = analysis.lognormal_fit(sim.lattice[i])
                fits.append([f.mu, f.sigma, f.ks_statistic, f.p_value])
            except ValueError:
                fits.append([math.nan] * 4)
        res["lognormal"] = np.array(fits)
    return ColumnResult(**res, z=(np.arange(nz) + 0.5) / nz, depths=np.array(depths), rows=np.array(rows),
                        sizes=PLOT_SIZES, steps=sim.steps, cells=nz * nx, crushes=sim.crushes,
                        wall=_time.perf_counter() - start)


RUNNERS = dict(comminution=run_comminution, boxcount=run_boxcount, cycles=run_cycles, column=run_column)


# ---------------------------------------------------------------------------
# The continuum member (docs/continuum.md): one deterministic solve per member
# ---------------------------------------------------------------------------

CONTINUUM_SUFFIX = " · continuum"


def continuum_cost(scene):
    """Progress-bar weight: a solve costs about as much as 10^4 cell-updates per row and time."""
    return scene["lattice"]["nz"] * 10**4 * scene["time"]["end"]


def _cdf_alpha(F, sizes):
    keep = F > 0
    if np.count_nonzero(keep) < 3:
        return float("nan")
    return float(3.0 - np.polyfit(np.log(sizes[keep]), np.log(F[keep]), 1)[0])


def run_continuum(scene, record, report=None, threads=1, mirror="column", quick=False):
    """grainca.continuum.solve of the member's scene (form "ca", the CA's mean field), reduced
    like the CA member: row means over time, gradings at the recorded depths, alpha of the
    pooled grading at the recorded times."""
    from .. import continuum

    end = scene["time"]["end"]
    fit_sizes = analysis.log_sizes(FIT["smin"], FIT["smax"], FIT["n"])
    # quick: a coarser size grid and split step where comminution makes the solve costly
    # (without comminution the default 40 classes per decade cost nothing)
    opts = dict(classes_per_decade=5.0, dt=0.1) if quick and "comminution" in scene else {}
    start = _time.perf_counter()
    if mirror == "comminution":
        snaps = [float(t) for t in record.get("snapshots", [0.0, end])]
        ts = [0.0] + _times(end, float(record.get("alpha_every", end / 20)), snaps)
        r = continuum.solve(scene, ts, form="ca", **opts)
        F = r.cdf(fit_sizes)[:, 0, :]
        keep = [k for k, t in enumerate(ts) if any(abs(t - s) < 1e-9 for s in snaps)]
        return ComminutionResult(t=np.array(ts), alpha=np.array([_cdf_alpha(f, fit_sizes) for f in F]),
                                 mean_size=r.mean_size[:, 0], snap_t=np.array(ts)[keep],
                                 gradings=r.cdf(PLOT_SIZES)[keep, 0, :], sizes=PLOT_SIZES,
                                 wall=_time.perf_counter() - start)
    nz = scene["lattice"]["nz"]
    depths = [float(z) for z in record.get("depths", [0.9, 0.5, 0.1])]
    rows = [min(nz - 1, int(z * nz)) for z in depths]
    alpha_times = [float(t) for t in record.get("alpha_times", [])]
    ts = [0.0] + _times(end, float(record.get("every", end / 100)), alpha_times)
    r = continuum.solve(scene, ts, form="ca", **opts)
    pooled = r.cdf(fit_sizes).mean(axis=1)       # rows of equal volume: the whole column's grading
    alpha_t = [t for t in alpha_times if t in ts]       # as the CA's: the recorded times up to the end
    alpha = [_cdf_alpha(pooled[ts.index(t)], fit_sizes) for t in alpha_t]
    return ColumnResult(t=np.array(ts), sbar=r.mean_size, z=r.z, depths=np.array(depths), rows=np.array(rows),
                        final_gradings=r.cdf(PLOT_SIZES)[-1][rows], sizes=PLOT_SIZES, alpha_t=np.array(alpha_t),
                        alpha=np.array(alpha), wall=_time.perf_counter() - start)


@dataclass(frozen=True)
class Task:
    """One run of a member: the CA's runner of ``kind``, or (``continuum``) the continuum's mirror of it."""
    kind: str                # a runner of RUNNERS
    scene: dict
    record: dict
    threads: int = 1
    continuum: bool = False
    quick: bool = False      # the continuum's quick resolution (run_continuum)

    def cost(self) -> float:
        """Cell-updates the run costs at most (the progress bar's weight)."""
        return continuum_cost(self.scene) if self.continuum else cost(self.scene, self.kind)

    def run(self, report=None):
        """The run's result, of its kind's type (results.py)."""
        if self.continuum:
            return run_continuum(self.scene, self.record, mirror=self.kind, quick=self.quick)
        return RUNNERS[self.kind](self.scene, self.record, report=report, threads=self.threads)
