"""The one rule by which the CA is read at given times and heights, and ``observe``.

A time ``t`` lies between the engine steps ``lo = floor(t / dt)`` and ``hi``; the CA's
value there is ``(1 - f) value[lo] + f value[hi]`` with ``f = t / dt - lo``, and exactly
``value[lo]`` for a time on a step (to 1e-9 of a step). A height between row centres is
read the same way between the two rows around it, clamped in the half rows at the walls.
:func:`observe` (what the CA itself shows) and the fit's CA model (``models.CAModel``) both
read a run through :func:`record` and :func:`at_times`, so a fit of ``observe``'s output at
the scene's own coefficients and seed has zero cost, at any times.
"""

from __future__ import annotations

from typing import Optional

import numpy as np

from .. import analysis
from ..scene import SceneLike


def interp_weights(x_obs: np.ndarray, x_grid: np.ndarray):
    """Indices and weights of linear interpolation on x_grid (clamped at its ends)."""
    if x_grid.size == 1:
        z = np.zeros(x_obs.size, dtype=int)
        return z, z, np.zeros(x_obs.size)
    j = np.clip(np.searchsorted(x_grid, x_obs) - 1, 0, x_grid.size - 2)
    w = np.clip((x_obs - x_grid[j]) / (x_grid[j + 1] - x_grid[j]), 0.0, 1.0)
    return j, j + 1, w


def steps_around(t: np.ndarray, dt: float):
    """The engine steps below and above each time of ``t`` and the weight of the one
    above (0 for a time on a step): linear interpolation between the two steps."""
    pos = t / dt
    lo = np.floor(pos + 1e-9).astype(np.int64)
    frac = np.where(pos - lo > 1e-9, pos - lo, 0.0)
    return lo, lo + (frac > 0), frac


def record(sim, steps: np.ndarray, cdf_steps: np.ndarray, sizes: Optional[np.ndarray], stop=None):
    """Run ``sim`` through the sorted ``steps``; the row means at each, ``(steps, nz)``, and with
    ``sizes`` the gradings at ``cdf_steps`` (a subset of ``steps``), ``(cdf_steps, nz, sizes)``.
    A run that reaches an absorbing state keeps its last state for the later steps. With ``stop``
    (a threading.Event) the run ends with KeyboardInterrupt soon after it is set: a run in a worker
    thread does not see Ctrl-C itself (fitting/parallel.py)."""
    nz = sim.lattice.shape[0]
    done = 0
    means = np.empty((steps.size, nz))
    cdfs = np.empty((cdf_steps.size, nz, sizes.size)) if sizes is not None else None
    progress = None
    if stop is not None:
        def progress(_steps, _time):
            if stop.is_set():
                raise KeyboardInterrupt("the fit was stopped")
        if stop.is_set():
            raise KeyboardInterrupt("the fit was stopped")
    c = 0
    for i, k in enumerate(steps.tolist()):
        if k > done and not sim.absorbing():
            sim.run(steps=k - done, progress=progress)
        done = k
        means[i] = sim.row_mean()
        if c < cdf_steps.size and cdf_steps[c] == k:
            cdfs[c] = analysis.grading(sim.lattice, sizes)      # (nz, S)
            c += 1
    return means, cdfs


def at_times(table: np.ndarray, block, j: np.ndarray) -> np.ndarray:
    """Rows ``j`` of ``table`` (recorded at steps, along axis 0) at each time of ``block`` =
    (index of the step below, of the step above, weight of the one above) into the table:
    (1 - f) table[lo] + f table[hi], and exactly table[lo] where every time is on a step (f = 0)."""
    i_lo, i_hi, f = block
    a = table[np.ix_(i_lo, j)]
    if not np.any(f):
        return a
    f = f.reshape((-1,) + (1,) * (a.ndim - 1))
    return (1 - f) * a + f * table[np.ix_(i_hi, j)]


def observe(scene: SceneLike, times, *, sizes=None, threads: Optional[int] = 1) -> dict:
    """What the CA itself shows of ``scene``: observations in the layout :func:`fit` reads.

    Runs ``scene`` once (its own seed and grid) and records each row's mean grainsize
    at ``times`` (model times >= 0, strictly increasing), and with ``sizes`` each row's
    grading ``F(size)`` at the same times. The result is a dict with ``time``, ``z``
    (row centres, as a fraction of the height) and ``mean_size[t, z]``, plus ``size``
    and ``cdf[t, z, k]`` with ``sizes``: synthetic data to check that a fit recovers
    known coefficients, or a model curve to compare with a measurement. A time between
    two steps is read between them as the fit's CA model reads it (linearly; exactly the
    step's values at a step). A run that reaches an absorbing state keeps its last state
    for the later times.
    """
    from ..simulation import Simulation

    t = np.asarray(times, dtype=float)
    if t.ndim != 1:
        raise ValueError(f"observe: times must be a 1-D sequence (got shape {t.shape})")
    if t.size == 0:
        raise ValueError("observe: times is empty")
    shown = np.array2string(t, threshold=8)
    if not np.all(np.isfinite(t)):
        raise ValueError(f"observe: times must be finite (got {shown})")
    if t[0] < 0:
        raise ValueError(f"observe: times must be >= 0 (got {shown})")
    if np.any(np.diff(t) <= 0):
        raise ValueError(f"observe: times must be strictly increasing (got {shown})")
    grading_sizes = None
    if sizes is not None:
        grading_sizes = np.asarray(sizes, dtype=float)
        if grading_sizes.ndim != 1 or grading_sizes.size == 0 or not np.all(grading_sizes > 0):
            raise ValueError("observe: sizes must be a non-empty 1-D sequence of sizes > 0")
    sim = Simulation(scene, threads=threads)
    lo, hi, f = steps_around(t, float(sim.scene["time"]["dt"]))
    steps = np.unique(np.concatenate([lo, hi]))
    means, cdfs = record(sim, steps, steps if grading_sizes is not None else steps[:0], grading_sizes)
    block = (np.searchsorted(steps, lo), np.searchsorted(steps, hi), f)
    rows = np.arange(means.shape[1])
    out = {"time": t, "z": (rows + 0.5) / rows.size, "mean_size": at_times(means, block, rows)}
    if grading_sizes is not None:
        out.update(size=grading_sizes, cdf=at_times(cdfs, block, rows))
    return out
