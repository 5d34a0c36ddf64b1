"""The two models a fit can use, each giving its values at the observed points.

``CAModel``: the CA run in-process at fixed seeds, read by ``sampling``'s rule (the one
``observe`` uses) and averaged over the seeds. ``ContinuumModel``: the continuum solver
``grainca.continuum.solve``, read at the same heights. Both answer ``predict(scene, seeds)``
with ``(mean_size, cdf)`` at the observed points (None for a block not fitted).
"""

from __future__ import annotations

import copy
import threading
from typing import Optional, Sequence

import numpy as np

from .observation import Observation
from .reduction import Axis, Reduction
from .sampling import at_times, interp_weights, record, steps_around


def model_times(obs: Observation, use_mean: bool, use_grading: bool) -> np.ndarray:
    """Every time at which the model is compared with the observations, sorted."""
    times = []
    if use_mean:
        times.append(obs.time)
    if use_grading:
        times.append(obs.grading_time)
    return np.unique(np.concatenate(times))


def two_sizes(scene: dict):
    """(small, large) of a two-size mixture's initial condition, else None."""
    ini = scene.get("initial", {})
    if ini.get("kind") in ("bidisperse", "layered"):
        return float(ini["small"]), float(ini["large"])
    return None


class CAModel:
    """The CA run in-process at fixed seeds; values at the observed points, averaged over seeds.

    Its cost in the number of observations is linear with a small constant: the engine is
    stepped to each step the observed times need (at most the run's steps), and the values
    at the observed times and heights are interpolated in whole arrays."""
    name = "ca"

    def __init__(self, obs: Observation, use_mean: bool, use_grading: bool, threads: Optional[int],
                 workers: int = 1):
        self.obs, self.use_mean, self.use_grading, self.threads = obs, use_mean, use_grading, threads
        self.workers = workers   #: independent runs at once (fitting/parallel.py); the answer does not depend on it
        self.stop = threading.Event()   #: set on Ctrl-C: every run in a worker ends at its next poll
        self._count = threading.Lock()
        self._plans = {}
        self.runs = 0            #: engine runs made (one per seed): FitResult.model_runs["ca"]
        #: runs kept with their scene, [(scene, seed, mean_size, cdf)], for a later fit to adopt (the
        #: continuum's check keeps its runs: warm.adopt_check_runs)
        self.kept = []

    def _plan(self, dt: float):
        """The steps the observed times need (run to the lower, record, one more step if a time
        is off the grid), those of the gradings, and where each time's two steps are among
        them: the same for every run of a fit (dt is not fitted), so made once."""
        if dt not in self._plans:
            obs = self.obs
            blocks = {}
            if self.use_mean:
                blocks["mean"] = steps_around(obs.time, dt)
            if self.use_grading:
                blocks["grading"] = steps_around(obs.grading_time, dt)
            needed = np.unique(np.concatenate([np.concatenate([lo, hi]) for lo, hi, _ in blocks.values()]))
            cdf_steps = np.unique(np.concatenate(blocks["grading"][:2])) if self.use_grading else needed[:0]
            where = {}
            for name, (lo, hi, f) in blocks.items():
                steps = cdf_steps if name == "grading" else needed
                where[name] = (np.searchsorted(steps, lo), np.searchsorted(steps, hi), f)
            self._plans[dt] = needed, cdf_steps, where
        return self._plans[dt]

    def _heights(self, block: str, zc: np.ndarray):
        """interp_weights of a block's observed heights on the rows zc, made once per fit
        (the rows are not fitted)."""
        key = (block, zc.size)
        if key not in self._plans:
            self._plans[key] = interp_weights(self.obs.z if block == "mean" else self.obs.grading_z, zc)
        return self._plans[key]

    def predict(self, scene: dict, seeds: Sequence[int]):
        from ..simulation import Simulation

        obs = self.obs
        nz = scene["lattice"]["nz"]
        dt = float(scene["time"]["dt"])
        zc = (np.arange(nz) + 0.5) / nz
        needed, cdf_steps, where = self._plan(dt)
        m_sum = 0.0 if self.use_mean else None
        g_sum = 0.0 if self.use_grading else None
        for seed in seeds:
            sc = copy.deepcopy(scene)
            sc["lattice"]["seed"] = int(seed)
            sim = Simulation(sc, threads=self.threads)
            with self._count:
                self.runs += 1
            means, cdfs = record(sim, needed, cdf_steps, obs.size if self.use_grading else None, self.stop)
            # The two rows around each observed height at each time: element by element the same
            # sums as interpolating every row in time and then in height, in arrays the size of the
            # observations rather than of (times x rows).
            if self.use_mean:
                j0, j1, w = self._heights("mean", zc)
                m_sum = m_sum + at_times(means, where["mean"], j0) * (1 - w) + at_times(means, where["mean"], j1) * w
            if self.use_grading:
                j0, j1, w = self._heights("grading", zc)
                g_sum = g_sum + at_times(cdfs, where["grading"], j0) * (1 - w)[None, :, None] + \
                    at_times(cdfs, where["grading"], j1) * w[None, :, None]
        n = float(len(seeds))
        return (m_sum / n if self.use_mean else None), (g_sum / n if self.use_grading else None)

    def reductions(self, scene: dict, blocks) -> dict:
        """For each block of residuals (name, data, weight) whose observations outnumber the
        CA's values they are interpolated from, along time or height, a Reduction: the
        residuals in as many numbers as those values, with the same sums of squares and
        inner products (so the same fit), whatever the number of observations."""
        obs = self.obs
        nz = scene["lattice"]["nz"]
        dt = float(scene["time"]["dt"])
        zc = (np.arange(nz) + 0.5) / nz
        out = {}
        for name, data, wt in blocks:
            t, z, shape = ((obs.time, obs.z, obs.mean_size.shape) if name == "mean_size" else
                           (obs.grading_time, obs.grading_z, obs.cdf.shape))
            lo, hi, f = steps_around(t, dt)
            steps = np.unique(np.concatenate([lo, hi]))
            j0, j1, w = interp_weights(z, zc)
            axes = [Axis(np.searchsorted(steps, lo), np.searchsorted(steps, hi), f, steps.size),
                    Axis(j0, j1, w, nz)]
            red = Reduction.of(axes, data.reshape(shape), wt)
            if red is not None:
                out[name] = red
        return out


class ContinuumModel:
    """grainca.continuum.solve (issue 15's contract): .t, .z, .mean_size (len(times) x N_z)."""
    name = "continuum"

    def __init__(self, obs: Observation, use_mean: bool, use_grading: bool, solve):
        self.obs, self.use_mean, self.use_grading, self.solve = obs, use_mean, use_grading, solve
        self.runs = 0            #: solves made: FitResult.model_runs["continuum"]

    def predict(self, scene: dict, seeds=None):
        obs = self.obs
        t_all = model_times(obs, self.use_mean, self.use_grading)
        self.runs += 1
        res = self.solve(scene, t_all, form="ca")
        t = np.asarray(res.t, dtype=float)
        zc = np.asarray(res.z, dtype=float)
        m = np.asarray(res.mean_size, dtype=float)
        if m.shape != (t_all.size, zc.size) or not np.allclose(t, t_all, rtol=1e-9, atol=1e-12):
            raise RuntimeError("grainca.continuum.solve did not return mean_size at the times asked for")
        out_m = out_g = None
        if self.use_mean:
            j0, j1, w = interp_weights(obs.z, zc)
            rows = m[np.searchsorted(t_all, obs.time)]
            out_m = rows[:, j0] * (1 - w) + rows[:, j1] * w
        if self.use_grading:
            # a two-size mixture: F(s) = 0 below the small size, phi from s_small to below s_large, 1 above
            small, large = two_sizes(scene)
            j0, j1, w = interp_weights(obs.grading_z, zc)
            rows = m[np.searchsorted(t_all, obs.grading_time)]
            sbar = rows[:, j0] * (1 - w) + rows[:, j1] * w
            phi = np.clip((large - sbar) / (large - small), 0.0, 1.0)
            s = obs.size[None, None, :]
            out_g = np.where(s < small, 0.0, np.where(s < large, phi[:, :, None], 1.0))
        return out_m, out_g
