"""Fitting a scene's coefficients to measured row means and gradings (docs/fitting.md).

    result = grainca.fit("scene.toml", "measured.h5", {"segregation.k_s": (0.2, 5), "mixing.D": (1e-4, 0.05)})
    result.values, result.uncertainty, result.model, result.scene, result.figure("fit.png")
    python -m grainca fit scene.toml measured.h5 --param segregation.k_s=0.2:5 --param mixing.D=1e-4:0.05 -o out

The mismatch is a weighted least squares of two blocks, each a mean over its points:

    cost = w_m * mean_{t,z} ((sbar_model - sbar_obs) / <sbar_obs>)^2  +  w_g * mean_{t,z,s} (F_model - F_obs)^2

``<sbar_obs>`` is the mean of all observed row means (so the first block is a relative
error and both are dimensionless); ``F`` is the cumulative volume grading at the
observed sizes. Model values at observed heights are interpolated linearly between
row centres (clamped in the half rows at the walls), at observed times linearly
between the two engine steps around them. Per-point weights may replace ``w``.

The model is the CA (``grainca.Simulation``, in-process, with fixed seeds) or the
continuum solver ``grainca.continuum.solve`` where it accepts the scene. ``model="auto"``
chooses as ``grainca.advise`` does, the cheaper model whose measured error is within the
tolerance: it fits the continuum, runs the CA at the continuum's fitted values
(``check_seeds`` seeds) and keeps the continuum only if their difference is within the
requested tolerance or, by default, moves no coefficient by more than the standard error
the data's scatter leaves on it; else it fits the CA.

Optimiser. The continuum is deterministic and smooth: scipy's bounded trust-region
least squares (``least_squares``, trf) in a unit cube per coefficient (logarithmic
for a positive range of a decade or more), Jacobian by forward differences. The CA's
cost is not smooth even with fixed seeds: a rule drawn in its event form (swap or
break probability below 1/32: geometric gaps) gives a fresh realisation for any
change of its coefficient, and elsewhere a few flipped decisions cascade. So for the
CA: a Latin-hypercube scan picks the start, then a regression Gauss-Newton in a
shrinking box: the residual vector is fitted linearly to every run within the box,
the fit's noise is removed from its curvature (regression dilution would shorten
every step), and the centre moves to the minimiser of the expected cost. It runs
twice, the second pass from the first's end with the full box again (one pass froze
short of the minimum along the k_s-D valley: docs/fitting.md, why D came back low).

Uncertainty (standard errors, see docs/fitting.md):
- ``curvature``: the Gauss-Newton sandwich ``A^-1 J^T V J A^-1`` (``A = J^T J``,
  ``V`` the residual variance of each block at the estimate, residuals taken as
  independent): how well the data, with their scatter about the model, fix the
  coefficients. The only term for the deterministic continuum.
- ``seeds`` (CA only): the CA fit is repeated with ``bootstrap`` fresh sets of
  seeds; the estimate is the mean of the fits and this term the standard error of
  that mean (their standard deviation / sqrt(fits)): the error the CA's own noise,
  correlated in z and t, leaves on it.
- ``data`` (CA only): the data's scatter moves every fit alike, so averaging fits
  does not remove it. With the data's scatter taken to be correlated like the CA's
  noise, its effect is a single fit's spread over seeds times
  ``sqrt(var_data / var_model)``, both variances measured at the estimate from the
  seed sets' residuals.
- ``model`` (continuum only): the shift of the estimate that the continuum's difference
  from the CA at the fitted values causes, ``(J^T J)^-1 J^T delta`` (one Gauss-Newton step
  of the CA from the continuum's answer), with its standard error over the check's runs;
  and its ``data`` term: one CA realisation's effect times ``sqrt(var_data / var_model)``.
The total is ``seeds`` (CA) or ``model`` (continuum) in quadrature with the larger of
``curvature`` and ``data`` (two estimates of the data's effect under different assumptions).
A CA direction not resolved above the noise gets a curvature term that reaches the bounds.
"""

from __future__ import annotations

import copy
import math
import os
import time as _time
from dataclasses import dataclass, field
from typing import Any, Dict, List, Mapping, Optional, Sequence, Tuple, Union

import numpy as np

from . import _core, analysis
from .scene import SceneLike, _plain, validate_scene

__all__ = ["fit", "FitResult", "Observation", "as_observation", "observe"]

# Tables whose keys are not coefficients of the model: refusing them keeps a fit from
# changing the grid, the clock or the random streams under the optimiser.
_NOT_FITTABLE = ("lattice", "time", "output", "cycles", "rates", "shear", "schema", "description")
_PASSES = 2            # regression Gauss-Newton passes of a CA fit (docs/fitting.md: why D came back low; 4 did not reach the all-three N_z = 20 optimum either)
_PENALTY = 1e3          # residual of a trial the engine refused (per block, times sqrt(block weight))


# --------------------------------------------------------------------------- #
# Observations
# --------------------------------------------------------------------------- #

@dataclass
class Observation:
    """What a fit compares with: row means and/or cumulative gradings.

    ``mean_size[t, z]`` at ``time`` x ``z``; ``cdf[t, z, k]`` = fraction of the
    volume (cells) of the material at height ``grading_z[z]`` and time
    ``grading_time[t]`` with size <= ``size[k]``.
    """
    time: Optional[np.ndarray] = None
    z: Optional[np.ndarray] = None
    mean_size: Optional[np.ndarray] = None
    grading_time: Optional[np.ndarray] = None
    grading_z: Optional[np.ndarray] = None
    size: Optional[np.ndarray] = None
    cdf: Optional[np.ndarray] = None
    source: str = "observations"

    @property
    def has_mean(self) -> bool:
        return self.mean_size is not None

    @property
    def has_grading(self) -> bool:
        return self.cdf is not None


def _array(v, name, ndim, where):
    if np.iscomplexobj(v):
        raise ValueError(f"{where}: {name} holds complex numbers; observations are real")
    try:
        a = np.asarray(v, dtype=np.float64)
    except (TypeError, ValueError):
        raise ValueError(f"{where}: {name} is not an array of numbers") from None
    if a.ndim != ndim:
        raise ValueError(f"{where}: {name} must be {ndim}-D, got shape {a.shape}")
    if a.size == 0:
        raise ValueError(f"{where}: {name} is empty")
    if not np.all(np.isfinite(a)):
        bad = np.argwhere(~np.isfinite(a))[0]
        raise ValueError(f"{where}: {name} holds a NaN or infinite value (at index {tuple(int(i) for i in bad)})")
    return a


def _axis(v, name, where, lo=None, hi=None):
    a = _array(v, name, 1, where)
    if a.size > 1 and not np.all(np.diff(a) > 0):
        raise ValueError(f"{where}: {name} must be strictly increasing")
    if lo is not None and a[0] < lo:
        raise ValueError(f"{where}: {name} = {a[0]:g} is below {lo:g}")
    if hi is not None and a[-1] > hi:
        raise ValueError(f"{where}: {name} = {a[-1]:g} is above {hi:g}")
    return a


def _informative_sizes(cdf: np.ndarray, size: np.ndarray):
    """Keep the sizes at which some observed F lies strictly inside (0, 1), and one on each side."""
    inside = np.any((cdf > 0) & (cdf < 1), axis=(0, 1))
    if not inside.any():
        return cdf, size
    k = np.flatnonzero(inside)
    lo, hi = max(0, k[0] - 1), min(size.size, k[-1] + 2)
    return cdf[:, :, lo:hi], size[lo:hi]


def observe(scene: SceneLike, times, *, sizes=None, threads: Optional[int] = 1) -> dict:
    """What the CA itself shows of ``scene``: observations in the layout :func:`fit` reads.

    Runs ``scene`` once (its own seed and grid) and records each row's mean grainsize
    at ``times`` (model times >= 0, strictly increasing), and with ``sizes`` each row's
    grading ``F(size)`` at the same times. The result is a dict with ``time``, ``z``
    (row centres, as a fraction of the height) and ``mean_size[t, z]``, plus ``size``
    and ``cdf[t, z, k]`` with ``sizes``: synthetic data to check that a fit recovers
    known coefficients, or a model curve to compare with a measurement. A run that
    reaches an absorbing state keeps its last state for the later times.
    """
    from . import analysis
    from .simulation import Simulation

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
    means, cdfs = [], []
    for when in t:
        if when > sim.time and not sim.absorbing():
            sim.run(until=float(when))
        means.append(sim.row_mean().copy())
        if grading_sizes is not None:
            cdfs.append(analysis.grading(sim.lattice, grading_sizes))
    nz = sim.lattice.shape[0]
    out = {"time": t, "z": (np.arange(nz) + 0.5) / nz, "mean_size": np.array(means)}
    if grading_sizes is not None:
        out.update(size=grading_sizes, cdf=np.array(cdfs))
    return out


def _read_npz(path: str) -> dict:
    """The arrays of an .npz file, refused (ValueError naming the file) if it is not a
    regular file, not an npz (a zip of .npy arrays), or declares an array larger than
    the bytes it holds, before any array is read."""
    import zipfile

    from . import io

    if not os.path.exists(path):
        raise FileNotFoundError(f"no observation file {path!r}")
    io.regular_file(path)
    if not zipfile.is_zipfile(path):
        raise ValueError(f"{path}: not an .npz file (an .npz is a zip archive of .npy arrays, as numpy.savez writes)")
    try:
        with zipfile.ZipFile(path) as z:
            for info in z.infolist():
                with z.open(info) as m:
                    fmt = np.lib.format
                    version = fmt.read_magic(m)
                    header = fmt.read_array_header_1_0 if version == (1, 0) else fmt.read_array_header_2_0
                    shape, _, dtype = header(m)
                if dtype.hasobject:
                    raise ValueError(f"array {info.filename} holds Python objects, not numbers")
                declared = int(np.prod(shape, dtype=object)) * dtype.itemsize
                if declared > info.file_size:
                    raise ValueError(f"array {info.filename} declares {' x '.join(map(str, shape))} values "
                                     f"({declared:,} bytes) but holds {info.file_size:,} bytes")
        with np.load(path, allow_pickle=False) as f:
            return {k: f[k] for k in f.files}
    except (ValueError, OSError, EOFError, zipfile.BadZipFile) as e:
        raise ValueError(f"{path}: not a readable .npz file ({' '.join(str(e).split())})") from None


def as_observation(observed, source: Optional[str] = None) -> Observation:
    """Read and check observations (see :func:`fit`); ValueError names what is wrong."""
    from . import io

    if isinstance(observed, Observation):
        return observed
    if isinstance(observed, (str, os.PathLike)):
        path = os.fspath(observed)
        if path.endswith(".npz"):
            return as_observation(_read_npz(path), source=path)
        return as_observation(io.open(path), source=path)
    if isinstance(observed, io.Output):
        # gradings at up to 11 records, evenly spaced (a file has ~100; the residual vector stays small)
        pick = np.unique(np.linspace(0, observed.time.size - 1, min(11, observed.time.size)).round().astype(int))
        d = {"time": observed.time, "z": observed.z, "mean_size": observed.mean_size,
             "grading": observed.grading[pick], "grading_time": observed.time[pick], "size": observed.size}
        if observed.time.size > 1 and not np.all(np.diff(observed.time) > 0):
            raise ValueError(f"{observed.path}: its records' times repeat (a [cycles] run), which a fit in time "
                             "cannot use")
        return as_observation(d, source=source or observed.path)
    if hasattr(observed, "data_vars") and hasattr(observed, "coords"):   # an xarray Dataset
        d = {k: observed[k].values for k in list(observed.data_vars) + list(observed.coords)}
        return as_observation(d, source=source or "xarray Dataset")
    if not isinstance(observed, Mapping):
        raise TypeError(f"observed is a grainca file, an .npz file, an xarray Dataset or a dict, "
                        f"not {type(observed).__name__}")
    where = source or "observed"
    known = {"time", "z", "mean_size", "grading", "cdf", "size", "grading_time", "grading_z",
             "x", "lattice", "scene", "step", "cycle", "snapshot_time", "snapshot_step", "snapshots",
             *(c["name"] for c in _core.counters)}
    unknown = sorted(set(observed) - known)
    if unknown:
        raise ValueError(f"{where}: unknown entry {unknown[0]!r} (a fit reads time, z, mean_size, and "
                         f"cdf or grading with size, grading_time, grading_z)")
    obs = Observation(source=where)
    if "mean_size" in observed:
        for k in ("time", "z"):
            if k not in observed:
                raise ValueError(f"{where}: mean_size needs {k}")
        obs.time = _axis(observed["time"], "time", where, lo=0.0)
        obs.z = _axis(observed["z"], "z", where, lo=0.0, hi=1.0)
        m = _array(observed["mean_size"], "mean_size", 2, where)
        if m.shape != (obs.time.size, obs.z.size):
            raise ValueError(f"{where}: mean_size has shape {m.shape}, not (time, z) = "
                             f"({obs.time.size}, {obs.z.size})")
        if not np.all(m > 0):
            bad = np.argwhere(~(m > 0))[0]
            raise ValueError(f"{where}: mean_size must be > 0 (a grainsize), got {m[tuple(bad)]:g} at "
                             f"time = {obs.time[bad[0]]:g}, z = {obs.z[bad[1]]:g}")
        obs.mean_size = m
    if "grading" in observed and "cdf" in observed:
        raise ValueError(f"{where}: give grading (cells per size bin) or cdf (cumulative fractions), not both")
    if "grading" in observed or "cdf" in observed:
        name = "grading" if "grading" in observed else "cdf"
        if "size" not in observed:
            raise ValueError(f"{where}: {name} needs size (the sizes of its columns)")
        size = _axis(observed["size"], "size", where)
        if not size[0] > 0:
            raise ValueError(f"{where}: size must be > 0 (a grainsize), got {size[0]:g}")
        gt = observed.get("grading_time", observed.get("time"))
        gz = observed.get("grading_z", observed.get("z"))
        if gt is None or gz is None:
            raise ValueError(f"{where}: {name} needs grading_time and grading_z (or time and z)")
        obs.grading_time = _axis(gt, "grading_time", where, lo=0.0)
        obs.grading_z = _axis(gz, "grading_z", where, lo=0.0, hi=1.0)
        g = _array(observed[name], name, 3, where)
        shape = (obs.grading_time.size, obs.grading_z.size, size.size)
        if g.shape != shape:
            raise ValueError(f"{where}: {name} has shape {g.shape}, not (time, z, size) = {shape}")
        if name == "grading":
            if not np.all(g >= 0):
                raise ValueError(f"{where}: grading (cells per size bin) must be >= 0")
            total = g.sum(axis=2, keepdims=True)
            if not np.all(total > 0):
                raise ValueError(f"{where}: grading has a (time, z) with no cells")
            cdf = np.cumsum(g, axis=2) / total
        else:
            cdf = g
            if not np.all((cdf >= 0) & (cdf <= 1)):
                raise ValueError(f"{where}: cdf (cumulative fractions) must lie in [0, 1]")
            if not np.all(np.diff(cdf, axis=2) >= 0):
                raise ValueError(f"{where}: cdf must not decrease with size")
        obs.cdf, obs.size = _informative_sizes(cdf, size)
    if obs.mean_size is None and obs.cdf is None:
        raise ValueError(f"{where}: holds neither mean_size nor a grading (cdf or grading with size)")
    return obs


# --------------------------------------------------------------------------- #
# Parameters
# --------------------------------------------------------------------------- #

@dataclass(frozen=True)
class _Param:
    key: str
    lo: float
    hi: float
    log: bool

    def to_value(self, u):
        u = min(1.0, max(0.0, float(u)))
        if self.log:
            return math.exp(math.log(self.lo) + u * (math.log(self.hi) - math.log(self.lo)))
        return self.lo + u * (self.hi - self.lo)

    def to_unit(self, v):
        if self.log:
            return (math.log(v) - math.log(self.lo)) / (math.log(self.hi) - math.log(self.lo))
        return (v - self.lo) / (self.hi - self.lo)

    def slope(self, u):
        """d value / d u at u."""
        if self.log:
            return self.to_value(u) * (math.log(self.hi) - math.log(self.lo))
        return self.hi - self.lo


def _set(scene: dict, key: str, value: float) -> dict:
    out = copy.deepcopy(scene)
    table, name = key.split(".", 1)
    out.setdefault(table, {})[name] = float(value)
    return out


def _parse_params(base: dict, params: Mapping[str, Any], log_scale) -> List[_Param]:
    if not isinstance(params, Mapping) or not params:
        raise ValueError("params must be a non-empty dict {dotted scene key: (lo, hi)}")
    out = []
    for key, bounds in params.items():
        if not isinstance(key, str) or key.count(".") != 1:
            raise ValueError(f"parameter {key!r} must be a dotted scene key such as 'segregation.k_s'")
        table, name = key.split(".")
        if table in _NOT_FITTABLE:
            raise ValueError(f"parameter {key}: [{table}] holds no coefficient of the model; fit the rules' "
                             "coefficients (comminution, segregation, mixing) or initial.*")
        try:
            lo, hi = (float(b) for b in bounds)
        except (TypeError, ValueError):
            raise ValueError(f"parameter {key}: bounds must be a pair of numbers (lo, hi), got {bounds!r}") from None
        if not (math.isfinite(lo) and math.isfinite(hi)):
            raise ValueError(f"parameter {key}: bounds ({lo:g}, {hi:g}) must be finite")
        if not lo < hi:
            raise ValueError(f"parameter {key}: lower bound {lo:g} must be below upper bound {hi:g}")
        current = base.get(table, {}).get(name)
        if current is not None and (isinstance(current, bool) or not isinstance(current, (int, float))):
            raise ValueError(f"parameter {key} is not a number in the scene (it is {current!r})")
        # The scene validator knows each key's admissible range and rejects unknown keys: ask it at both
        # ends (the admissible sets are intervals, so the ends decide).
        for which, v in (("lower", lo), ("upper", hi)):
            try:
                canon = validate_scene(_set(base, key, v))
            except ValueError as e:
                raise ValueError(f"parameter {key}: {which} bound {v:g} is refused by the scene: {e}") from None
            got = canon.get(table, {}).get(name)
            if isinstance(got, bool) or not isinstance(got, float):
                raise ValueError(f"parameter {key} is not a real-valued scene key (the scene holds {got!r})")
        log = log_scale.get(key) if isinstance(log_scale, Mapping) else None
        if log is None:
            log = lo > 0 and hi / lo >= 10.0
        elif log and not lo > 0:
            raise ValueError(f"parameter {key}: a logarithmic scale needs a lower bound > 0 (got {lo:g})")
        out.append(_Param(key, lo, hi, bool(log)))
    return out


# --------------------------------------------------------------------------- #
# Models
# --------------------------------------------------------------------------- #

def _interp_weights(x_obs: np.ndarray, x_grid: np.ndarray):
    """Indices and weights of linear interpolation on x_grid (clamped at its ends)."""
    if x_grid.size == 1:
        z = np.zeros(x_obs.size, dtype=int)
        return z, z, np.zeros(x_obs.size)
    j = np.clip(np.searchsorted(x_grid, x_obs) - 1, 0, x_grid.size - 2)
    w = np.clip((x_obs - x_grid[j]) / (x_grid[j + 1] - x_grid[j]), 0.0, 1.0)
    return j, j + 1, w


def _model_times(obs: Observation, use_mean: bool, use_grading: bool) -> np.ndarray:
    """Every time at which the model is compared with the observations, sorted."""
    times = []
    if use_mean:
        times.append(obs.time)
    if use_grading:
        times.append(obs.grading_time)
    return np.unique(np.concatenate(times))


class _CAModel:
    """The CA run in-process at fixed seeds; values at the observed points, averaged over seeds.

    Its cost in the number of observations is linear with a small constant: the engine is
    stepped to each step the observed times need (at most the run's steps), and the values
    at the observed times and heights are interpolated in whole arrays."""
    name = "ca"

    def __init__(self, obs: Observation, use_mean: bool, use_grading: bool, threads: Optional[int]):
        self.obs, self.use_mean, self.use_grading, self.threads = obs, use_mean, use_grading, threads
        self._plans = {}

    def _steps(self, t: np.ndarray, dt: float):
        """The engine steps below and above each time of ``t`` and the weight of the one
        above (0 for a time on a step): linear interpolation between the two steps."""
        pos = t / dt
        lo = np.floor(pos + 1e-9).astype(np.int64)
        frac = np.where(pos - lo > 1e-9, pos - lo, 0.0)
        return lo, lo + (frac > 0), frac

    def _plan(self, dt: float):
        """The steps the observed times need (run to the lower, record, one more step if a time
        is off the grid), those of the gradings, and where each time's two steps are among
        them: the same for every run of a fit (dt is not fitted), so made once."""
        if dt not in self._plans:
            obs = self.obs
            blocks = {}
            if self.use_mean:
                blocks["mean"] = self._steps(obs.time, dt)
            if self.use_grading:
                blocks["grading"] = self._steps(obs.grading_time, dt)
            needed = np.unique(np.concatenate([np.concatenate([lo, hi]) for lo, hi, _ in blocks.values()]))
            cdf_steps = np.unique(np.concatenate(blocks["grading"][:2])) if self.use_grading else needed[:0]
            where = {}
            for name, (lo, hi, f) in blocks.items():
                steps = cdf_steps if name == "grading" else needed
                where[name] = (np.searchsorted(steps, lo), np.searchsorted(steps, hi), f)
            self._plans[dt] = needed, cdf_steps, where
        return self._plans[dt]

    def _heights(self, block: str, zc: np.ndarray):
        """_interp_weights of a block's observed heights on the rows zc, made once per fit
        (the rows are not fitted)."""
        key = (block, zc.size)
        if key not in self._plans:
            self._plans[key] = _interp_weights(self.obs.z if block == "mean" else self.obs.grading_z, zc)
        return self._plans[key]

    def predict(self, scene: dict, seeds: Sequence[int]):
        from .simulation import Simulation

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
            done = 0
            means = np.empty((needed.size, nz))
            cdfs = np.empty((cdf_steps.size, nz, obs.size.size)) if self.use_grading else None
            c = 0
            for i, k in enumerate(needed.tolist()):
                if k > done and not sim.absorbing():
                    sim.run(steps=k - done)
                done = k
                means[i] = sim.row_mean()
                if c < cdf_steps.size and cdf_steps[c] == k:
                    cdfs[c] = analysis.grading(sim.lattice, obs.size)      # (nz, S)
                    c += 1

            def at(table, block, j):
                # row j of table at each time: (1 - f) table[lo] + f table[hi], and exactly table[lo]
                # where every time is on a step (f = 0)
                i_lo, i_hi, f = block
                a = table[np.ix_(i_lo, j)]
                if not np.any(f):
                    return a
                f = f.reshape((-1,) + (1,) * (a.ndim - 1))
                return (1 - f) * a + f * table[np.ix_(i_hi, j)]

            # The two rows around each observed height at each time: element by element the same
            # sums as interpolating every row in time and then in height, in arrays the size of the
            # observations rather than of (times x rows).
            if self.use_mean:
                j0, j1, w = self._heights("mean", zc)
                m_sum = m_sum + at(means, where["mean"], j0) * (1 - w) + at(means, where["mean"], j1) * w
            if self.use_grading:
                j0, j1, w = self._heights("grading", zc)
                g_sum = g_sum + at(cdfs, where["grading"], j0) * (1 - w)[None, :, None] + \
                    at(cdfs, where["grading"], j1) * w[None, :, None]
        n = float(len(seeds))
        return (m_sum / n if self.use_mean else None), (g_sum / n if self.use_grading else None)

    def reductions(self, scene: dict, blocks) -> dict:
        """For each block of residuals (name, data, weight) whose observations outnumber the
        CA's values they are interpolated from, along time or height, a _Reduction: the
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
            lo, hi, f = self._steps(t, dt)
            steps = np.unique(np.concatenate([lo, hi]))
            j0, j1, w = _interp_weights(z, zc)
            axes = [_Axis(np.searchsorted(steps, lo), np.searchsorted(steps, hi), f, steps.size),
                    _Axis(j0, j1, w, nz)]
            red = _Reduction.of(axes, data.reshape(shape), wt)
            if red is not None:
                out[name] = red
        return out


class _Axis:
    """Observations along one axis (time, height) as linear interpolations of the model's
    values there: o_a = (1 - f_a) g[i0_a] + f_a g[i1_a], i.e. o = A g. With more
    observations than values, and the values fixed by them (A^T A = U^T U, banded
    Cholesky, well conditioned), ``reduce`` gives the part of x in A's span in orthonormal
    coordinates, U^-T A^T x: as many numbers as values, the same inner products with
    anything in the span."""

    def __init__(self, i0, i1, f, n: int):
        from scipy import sparse
        from scipy.linalg import LinAlgError, cholesky_banded

        self.U = None
        m = len(i0)
        self.A = sparse.csr_matrix((np.concatenate([1 - f, f]), (np.concatenate([np.arange(m)] * 2),
                                                                  np.concatenate([i0, i1]))), shape=(m, n))
        if m <= n or np.any(np.abs(np.asarray(i1) - np.asarray(i0)) > 1):
            return
        H = (self.A.T @ self.A).tocsr()
        ab = np.zeros((2, n))            # upper banded form: superdiagonal, diagonal
        ab[1] = H.diagonal()
        ab[0, 1:] = H.diagonal(1)
        try:
            U = cholesky_banded(ab)
        except LinAlgError:
            return                       # values the observations do not fix: keep every observation
        if U[1].min() <= 1e-6 * U[1].max():
            return
        self.U = U

    def reduce(self, x: np.ndarray) -> np.ndarray:
        """x (along axis 0) reduced, if this axis reduces; else x."""
        from scipy.linalg import solve_banded

        if self.U is None:
            return x
        b = self.A.T @ x.reshape(x.shape[0], -1)
        lower = np.zeros_like(self.U)    # U^T in lower banded form: diagonal, subdiagonal
        lower[0], lower[1, :-1] = self.U[1], self.U[0, 1:]
        return solve_banded((1, 0), lower, b).reshape((-1,) + x.shape[1:])


class _Reduction:
    """A CA block's residual vector r = w (p - d), p = (A_t x A_z) g linear in the CA's values
    g, replaced by Q^T r for an orthonormal basis Q of that span (each axis its _Axis):
    |r|^2 = |Q^T r|^2 + c0, with c0 = w^2 (|d|^2 - |Q^T d|^2) the same for every model
    evaluation, and every regression and curvature of the fit, which see the residuals only
    through their differences, slopes and sums of squares, the same. A constant weight only
    (per-point weights are not separable along the axes)."""

    def __init__(self, axes, data: np.ndarray, weight: float):
        self.axes, self.weight = axes, weight
        self.data = self._reduce(data)
        self.c0 = weight ** 2 * max(0.0, float(np.sum(data ** 2)) - float(np.sum(self.data ** 2)))
        self.size = self.data.size       # components kept
        self.count = data.size           # observations they stand for

    @classmethod
    def of(cls, axes, data: np.ndarray, wt: np.ndarray) -> Optional["_Reduction"]:
        if all(a.U is None for a in axes) or np.ptp(wt) != 0:
            return None
        return cls(axes, data, float(wt[0]))

    def _reduce(self, x: np.ndarray) -> np.ndarray:
        x = self.axes[0].reduce(x)                                    # time: axis 0
        return np.moveaxis(self.axes[1].reduce(np.moveaxis(x, 1, 0)), 0, 1)   # height: axis 1

    def residual(self, prediction: np.ndarray) -> np.ndarray:
        return (self._reduce(prediction) - self.data).ravel() * self.weight


def _two_sizes(scene: dict):
    ini = scene.get("initial", {})
    if ini.get("kind") in ("bidisperse", "layered"):
        return float(ini["small"]), float(ini["large"])
    return None


class _ContinuumModel:
    """grainca.continuum.solve (issue 15's contract): .t, .z, .mean_size (len(times) x N_z)."""
    name = "continuum"

    def __init__(self, obs: Observation, use_mean: bool, use_grading: bool, solve):
        self.obs, self.use_mean, self.use_grading, self.solve = obs, use_mean, use_grading, solve

    def predict(self, scene: dict, seeds=None):
        obs = self.obs
        t_all = _model_times(obs, self.use_mean, self.use_grading)
        res = self.solve(scene, t_all, form="ca")
        t = np.asarray(res.t, dtype=float)
        zc = np.asarray(res.z, dtype=float)
        m = np.asarray(res.mean_size, dtype=float)
        if m.shape != (t_all.size, zc.size) or not np.allclose(t, t_all, rtol=1e-9, atol=1e-12):
            raise RuntimeError("grainca.continuum.solve did not return mean_size at the times asked for")
        out_m = out_g = None
        if self.use_mean:
            j0, j1, w = _interp_weights(obs.z, zc)
            rows = m[np.searchsorted(t_all, obs.time)]
            out_m = rows[:, j0] * (1 - w) + rows[:, j1] * w
        if self.use_grading:
            # a two-size mixture: F(s) = 0 below the small size, phi from s_small to below s_large, 1 above
            small, large = _two_sizes(scene)
            j0, j1, w = _interp_weights(obs.grading_z, zc)
            rows = m[np.searchsorted(t_all, obs.grading_time)]
            sbar = rows[:, j0] * (1 - w) + rows[:, j1] * w
            phi = np.clip((large - sbar) / (large - small), 0.0, 1.0)
            s = obs.size[None, None, :]
            out_g = np.where(s < small, 0.0, np.where(s < large, phi[:, :, None], 1.0))
        return out_m, out_g


def _continuum_solve():
    from . import continuum

    return getattr(continuum, "solve", None)


def _continuum_check(ca, scene, seeds, blocks, r_best, pred_best, J, A_inv, plist, u_best, scale, notes):
    """The continuum's difference from the CA at the continuum's fitted values, and its effect on the estimate.

    With residuals r(u) = (model(u) - data) w, the continuum's estimate u_C solves J^T r_C = 0. Writing the
    CA's residual at u_C as r_C + delta (delta = (CA - continuum) w at u_C) and linearising both models alike
    about u_C, the CA's own estimate is u_C - shift with

        shift = (J^T J)^-1 J^T delta,

    one Gauss-Newton step of the CA from the continuum's answer. ``delta`` is measured with one CA run per seed;
    the spread of the per-seed shifts gives the shift's standard error. Returns None (with a note) if the
    engine refuses the run.
    """
    shifts, means, grads, deltas = [], [], [], []
    for s in seeds:
        try:
            m, g = ca.predict(scene, [s])
        except ValueError as e:
            notes.append(f"the CA check of the continuum's answer was refused by the engine: {e}")
            return None
        parts = {"mean_size": m, "grading": g}
        r_ca = np.concatenate([(parts[name].ravel() - data) * wt for name, data, wt in blocks])
        deltas.append(r_ca - r_best)
        shifts.append(A_inv @ (J.T @ deltas[-1]))
        means.append(m)
        grads.append(g)
    shifts = np.array(shifts)
    n = len(seeds)
    sd_one = shifts.std(axis=0, ddof=1) if n > 1 else np.full(shifts.shape[1], np.inf)
    shift_se = sd_one / math.sqrt(n)
    # The data's scatter, if correlated like the CA's noise (data made by a CA, or by a system it models), moves
    # the estimate by more than the curvature term (independent residuals) says, as in the CA's own "data" term:
    # one CA realisation's noise moves it by sd_one, the data's by sd_one sqrt(var_data / var_model), with
    # var_model = E|delta_k - mean delta|^2 and var_data = |r_C + mean delta|^2 (the data against the CA's mean,
    # less the mean's own noise var_model / n).
    data_term, ratio = None, None
    if n > 2:
        D = np.array(deltas)
        dbar = D.mean(axis=0)
        var_model = float(np.sum((D - dbar) ** 2)) / (n - 1)
        var_data = max(0.0, float(np.sum((r_best + dbar) ** 2)) - var_model / n)
        if var_model > 0:
            ratio = var_data / var_model
            data_term = sd_one * math.sqrt(ratio)
    # The relative L1 difference of the row means (advise's metric), from the mean over the check's seeds; its
    # own CA noise inflates it by about sqrt(2/pi) sd_k / sqrt(n) per point, reported alongside.
    first = blocks[0][0]
    if first == "mean_size":
        vals, cont = np.array(means), pred_best["mean_size"]
    else:
        vals, cont, scale = np.array(grads), pred_best["cdf"], 1.0
    vals, cont = vals.reshape(n, -1), np.asarray(cont).ravel()
    diff = float(np.mean(np.abs(vals.mean(axis=0) - cont))) / scale
    noise = (float(np.mean(vals.std(axis=0, ddof=1))) * math.sqrt(2 / math.pi) / math.sqrt(n) / scale
             if n > 1 else float("nan"))
    return {"seeds": list(seeds), "shift_unit": shifts.mean(axis=0), "shift_unit_se": shift_se,
            "relative_l1": diff, "relative_l1_noise": noise, "metric": first, "u_best": np.array(u_best),
            "data_unit": data_term, "noise_ratio": ratio}


def _public_check(mc, plist):
    """The check in the coefficients' own units (what FitResult.model_check holds)."""
    if mc is None:
        return None
    u, d, se = mc["u_best"], mc["shift_unit"], mc["shift_unit_se"]
    return {"seeds": mc["seeds"], "relative_l1": mc["relative_l1"], "relative_l1_noise": mc["relative_l1_noise"],
            "metric": mc["metric"],
            "shift": {p.key: p.to_value(ui) - p.to_value(ui - di) for p, ui, di in zip(plist, u, d)},
            "shift_se": {p.key: abs(p.slope(ui)) * float(si) for p, ui, si in zip(plist, u, se)},
            "ca_equivalent": {p.key: p.to_value(ui - di) for p, ui, di in zip(plist, u, d)},
            "shift_unit": [float(x) for x in d], "shift_unit_se": [float(x) for x in se]}


def _regression_gauss_newton(evaluate, u0, budget: int, radius: float = 0.2, smallest: float = 0.01):
    """Minimise |r(u)|^2 on the unit cube for a noisy residual vector r (the CA's).

    Each iteration evaluates the centre and the 2p points centre +- radius along each
    axis, fits r ~ a + J (u - centre) by least squares to every point evaluated within
    the radius (so the noise of single runs averages out), and moves the centre to
    the minimiser of the expected cost in the box of that radius (``_local_quadratic``).
    The radius shrinks every iteration, by 0.8, or by 0.95 when the step reached its
    edge. The answer is the last centre,
    the model's minimiser, not the best single evaluation (which favours lucky noise).
    Returns (centre, message).
    """
    from scipy.optimize import minimize

    u = np.clip(np.asarray(u0, dtype=float), 0.0, 1.0)
    p = u.size
    pts: Dict[tuple, np.ndarray] = {}

    def run(v):
        v = np.clip(v, 0.0, 1.0)
        key = tuple(np.round(v, 12))
        if key not in pts:
            r, _, refused = evaluate(v)
            pts[key] = None if refused is not None else r
        return pts[key]

    def step(centre, rad):
        A, b, n = _local_quadratic(pts, centre, rad)
        if A is None:
            return None, n
        lo = np.maximum(-rad, -centre)
        hi = np.minimum(rad, 1.0 - centre)
        res = minimize(lambda d: 0.5 * d @ A @ d + b @ d, np.zeros(p), jac=lambda d: A @ d + b,
                       method="L-BFGS-B", bounds=list(zip(lo, hi)))
        return res.x, n

    message = "evaluation budget used"
    for _ in range(100):
        if len(pts) + 2 * p + 1 > budget:
            break
        run(u)
        for i in range(p):
            for sgn in (1.0, -1.0):
                v = u.copy()
                v[i] += sgn * radius
                if 0.0 <= v[i] <= 1.0:
                    run(v)
                else:   # at a bound: the mirrored point keeps two points on the axis
                    v[i] = u[i] - 2 * sgn * radius
                    if 0.0 <= v[i] <= 1.0:
                        run(v)
        d, n = step(u, radius)
        if d is None:
            message = "too few admissible evaluations near the centre (the engine refused the others)"
            break
        u = np.clip(u + d, 0.0, 1.0)
        # The radius shrinks every iteration (faster when the step stays inside it): with a noisy cost a
        # ratio test cannot tell a good step from a lucky one, and a radius kept open lets noise-driven
        # steps random-walk the centre.
        radius *= 0.95 if np.max(np.abs(d)) >= 0.99 * radius else 0.8
        if radius < smallest:
            message = f"the trust radius fell below {smallest} of the range"
            break
    return u, message



def _local_regression(pts, centre, rad):
    """Fit r ~ a + J (u - centre) to the evaluated points within rad of centre (max norm).

    Returns (a, J, M, noise, n): M = (X^T X)^-1 of the design and noise = the variance
    of each residual component about the fit (the diagonal of Sigma), from its residuals.
    """
    near = [(np.array(k), r) for k, r in pts.items() if r is not None
            and np.max(np.abs(np.array(k) - centre)) <= rad * (1 + 1e-9)]
    p = centre.size
    if len(near) < p + 1:
        return None, None, None, None, len(near)
    X = np.array([np.concatenate([[1.0], k - centre]) for k, _ in near])
    R = np.array([r for _, r in near])
    coef, *_ = np.linalg.lstsq(X, R, rcond=None)
    M = np.linalg.pinv(X.T @ X)
    dof = len(near) - p - 1
    noise = np.sum((R - X @ coef) ** 2, axis=0) / dof if dof > 0 else np.zeros(R.shape[1])
    return coef[0], coef[1:].T, M, noise, len(near)


def _local_quadratic(pts, centre, rad):
    """The expected cost |a + J d|^2 / 2 as (A, b) of d^T A d / 2 + b^T d, corrected for noise.

    With a and J fitted by regression to noisy residuals, E[J^T J] = J_true^T J_true +
    tr(Sigma) M_ss and E[J^T a] = J_true^T a_true + tr(Sigma) M_s0 (the coefficients'
    covariance is M times Sigma): the noise inflates the curvature and would shorten
    every step (regression dilution). Both terms are removed, and A is kept positive.
    """
    a, J, M, noise, n = _local_regression(pts, centre, rad)
    if a is None:
        return None, None, n
    tr = float(np.sum(noise))
    noise_level = tr * float(np.max(np.linalg.eigvalsh(M[1:, 1:])))
    return _positive(J.T @ J - tr * M[1:, 1:], noise_level), J.T @ a - tr * M[1:, 0], n


def _positive(A, noise_level=0.0):
    """A symmetric matrix with its eigenvalues raised to a floor: the size of the noise term that
    was removed (a curvature below it is not resolved at the regression's scale, and is taken to be
    that size), and at least 1e-9 of the largest."""
    w, V = np.linalg.eigh(0.5 * (A + A.T))
    floor = max(noise_level, 1e-9 * max(float(np.max(np.abs(w))), 1e-300))
    return (V * np.maximum(w, floor)) @ V.T


# --------------------------------------------------------------------------- #
# Result
# --------------------------------------------------------------------------- #

@dataclass
class FitResult:
    """What :func:`fit` found. ``uncertainty`` holds one standard error per key."""
    values: Dict[str, float]
    uncertainty: Dict[str, float]
    #: 95 %: +- q se in the fitting coordinate (q: Student's t over the fits, or 1.96)
    interval: Dict[str, Tuple[float, float]]
    uncertainty_parts: Dict[str, Dict[str, float]]  #: "curvature", and (CA) "seeds" and "data" standard errors
    uncertainty_method: str
    model: str
    model_reason: str
    scene: dict                                 #: the fitted scene, canonical (validated), runnable as is
    scene_text: str
    cost: float
    history: List[dict]
    observation: Observation
    prediction: Dict[str, Optional[np.ndarray]]  #: the fitted model at the observed points (mean over seed sets)
    prediction_seed_sets: int                   #: how many seed sets that mean is over
    seeds: List[int]
    bootstrap_fits: List[dict]                  #: CA: the re-fits with fresh seeds behind the "seeds" term
    n_evaluations: int
    wall_time: float
    message: str
    notes: List[str] = field(default_factory=list)
    #: the continuum's check against the CA at its fitted values (see _continuum_check), or None
    model_check: Optional[dict] = None
    log_scale: Dict[str, bool] = field(default_factory=dict)
    bounds: Dict[str, Tuple[float, float]] = field(default_factory=dict)

    def __str__(self) -> str:
        name = "CA" if self.model == "ca" else self.model
        lines = [f"fit with the {name} ({self.model_reason}); cost {self.cost:.4g} after "
                 f"{self.n_evaluations} model evaluations"]
        for k, v in self.values.items():
            lo, hi = self.interval[k]
            parts = ", ".join(f"{n} {p[k]:.2g}" for n, p in self.uncertainty_parts.items())
            lines.append(f"  {k} = {v:.4g} +- {self.uncertainty[k]:.2g}  (95 %: {lo:.4g} .. {hi:.4g}; {parts})")
        lines.append(f"uncertainty: {self.uncertainty_method}")
        mc = self.model_check
        if mc is not None:
            lines.append(f"continuum against the CA at the continuum's fitted values ({len(mc['seeds'])} CA runs): "
                         f"relative L1 of the row means {mc['relative_l1']:.2%} (of which about "
                         f"{mc['relative_l1_noise']:.2%} is the check's own CA noise); the CA would give about "
                         + ", ".join(f"{k} = {v:.4g}" for k, v in mc["ca_equivalent"].items()))
        lines += [f"note: {n}" for n in self.notes]
        return "\n".join(lines)

    def write_scene(self, path) -> str:
        """Write the fitted scene as TOML (canonical form) and return the path."""
        from ._durable import write_text

        return write_text(path, self.scene_text)   # aside, then renamed; OSError names the file

    def figure(self, path=None):
        """Data against the fitted model: row-mean profiles, gradings (if fitted) and the cost history.

        Returns the matplotlib Figure, or with ``path`` writes a PNG there and returns the path.
        """
        from .figures import _pyplot

        plt = _pyplot()
        obs, pred = self.observation, self.prediction
        panels = (["mean"] if pred.get("mean_size") is not None else []) + \
                 (["grading"] if pred.get("cdf") is not None else []) + ["history"]
        fig, axes = plt.subplots(1, len(panels), figsize=(4.6 * len(panels), 4), constrained_layout=True)
        axes = np.atleast_1d(axes)
        for ax, panel in zip(axes, panels):
            if panel == "mean":
                pick = np.unique(np.linspace(0, obs.time.size - 1, min(5, obs.time.size)).round().astype(int))
                for c, i in enumerate(pick):
                    col = f"C{c}"
                    ax.plot(obs.mean_size[i], obs.z, "o", ms=3, color=col, alpha=0.6)
                    ax.plot(pred["mean_size"][i], obs.z, "-", color=col, label=f"t = {obs.time[i]:.3g}")
                ax.set_xlabel(r"row mean size $\bar s$")
                ax.set_ylabel("z / H")
                ax.set_title("row means: data (dots), fit (lines)" + (
                    f"\nfit: mean over {self.prediction_seed_sets} seed sets" if self.prediction_seed_sets > 1 else ""),
                    fontsize=10)
                ax.legend(fontsize=8)
            elif panel == "grading":
                ti = obs.grading_time.size - 1
                pick = np.unique(np.linspace(0, obs.grading_z.size - 1, min(3, obs.grading_z.size)).round().astype(int))
                for c, j in enumerate(pick):
                    col = f"C{c}"
                    ax.semilogx(obs.size, obs.cdf[ti, j], "o", ms=3, color=col, alpha=0.6)
                    ax.semilogx(obs.size, pred["cdf"][ti, j], "-", color=col, label=f"z = {obs.grading_z[j]:.3g}")
                ax.set_xlabel("s")
                ax.set_ylabel("F(s)")
                ax.set_ylim(-0.02, 1.02)
                ax.set_title(f"gradings at t = {obs.grading_time[ti]:.3g}")
                ax.legend(fontsize=8)
            else:
                costs = np.array([h["cost"] for h in self.history if h["kind"] != "bootstrap"])
                refused = np.array([h["refused"] is not None for h in self.history if h["kind"] != "bootstrap"])
                n = np.arange(costs.size)
                ax.semilogy(n[~refused], costs[~refused], ".", color="C0", label="evaluations")
                if refused.any():
                    top = max(costs[~refused].max(), 1e-300) if (~refused).any() else 1.0
                    ax.semilogy(n[refused], np.full(refused.sum(), top), "x", color="C3", label="refused by the engine")
                # The cost reported is the fit's own evaluation at the fitted values; a CA's
                # evaluations are noisy (each one seed set), so single ones scatter about it,
                # some below: the line is the fit's cost, not the least ever seen.
                ax.axhline(self.cost, color="k", lw=0.8, ls="--", label=f"cost at the fitted values {self.cost:.3g}")
                ax.set_xlabel("model evaluation")
                ax.set_ylabel("cost")
                ax.set_title("objective history" + ("\n(CA evaluations are noisy: they scatter about the fit's cost)"
                                                    if self.model == "ca" else ""), fontsize=10)
                ax.legend(fontsize=8)
        fig.suptitle(f"{self.model}: " + ", ".join(f"{k} = {v:.3g} ± {self.uncertainty[k]:.2g}"
                                                  for k, v in self.values.items()), fontsize=10)
        if path is None:
            return fig
        from ._durable import save_figure

        return save_figure(fig, path, dpi=110)   # aside, then renamed; OSError names the file


# --------------------------------------------------------------------------- #
# fit
# --------------------------------------------------------------------------- #

def _weights(weights, obs: Observation, use_mean: bool, use_grading: bool):
    out = {"mean_size": 1.0, "grading": 1.0}
    if weights is None:
        pass
    elif isinstance(weights, Mapping):
        unknown = sorted(set(weights) - set(out))
        if unknown:
            raise ValueError(f"weights: unknown entry {unknown[0]!r} (use 'mean_size' and 'grading')")
        out.update(weights)
    else:
        raise ValueError("weights must be a dict {'mean_size': w, 'grading': w} (numbers or per-point arrays)")
    shapes = {"mean_size": obs.mean_size.shape if use_mean else None,
              "grading": obs.cdf.shape if use_grading else None}
    res = {}
    for k, w in out.items():
        if shapes[k] is None:
            continue
        a = np.broadcast_to(np.asarray(w, dtype=float), shapes[k]) if np.ndim(w) == 0 else np.asarray(w, dtype=float)
        if a.shape != shapes[k]:
            raise ValueError(f"weights[{k!r}] has shape {a.shape}, not that of the observations {shapes[k]}")
        if not np.all(np.isfinite(a)) or not np.all(a >= 0):
            raise ValueError(f"weights[{k!r}] must be finite and >= 0")
        if not np.any(a > 0):
            raise ValueError(f"weights[{k!r}] are all zero")
        res[k] = a
    return res


def fit(scene: SceneLike, observed, params: Mapping[str, Tuple[float, float]], *, model: str = "auto",
        seeds: Union[None, int, Sequence[int]] = None, weights=None, use: Optional[Sequence[str]] = None,
        bootstrap: int = 4, log_scale: Optional[Mapping[str, bool]] = None, start: Optional[Mapping] = None,
        jacobian_step: Optional[float] = None, scan: Optional[int] = None, max_evaluations: Optional[int] = None,
        threads: Optional[int] = 1, tolerance: Optional[float] = None, check_seeds: int = 8) -> FitResult:
    """Fit a scene's coefficients to observations.

    scene
        The base scene (path or dict); the coefficients not fitted, the lattice, the
        time step and the initial condition are taken from it.
    observed
        A grainca output file (read with ``grainca.open``), an ``.npz`` file, an xarray
        Dataset or a dict with ``time``, ``z`` and ``mean_size(time, z)``, and/or a
        grading: ``cdf(grading_time, grading_z, size)`` (cumulative fractions) or
        ``grading`` (cells per bin, the file's layout) with ``size`` (the bins' upper
        sizes); ``grading_time`` and ``grading_z`` default to ``time`` and ``z``.
    params
        ``{dotted scene key: (lo, hi)}``, e.g. ``{"segregation.k_s": (0.2, 5)}``.
    model
        ``"auto"``, ``"ca"`` or ``"continuum"``. ``"auto"`` chooses as ``grainca.advise``
        does, the cheaper model whose measured error is within the tolerance: it fits the
        continuum (where ``grainca.continuum.solve`` accepts the scene), measures the
        continuum's difference from the CA at the fitted values (``check_seeds`` CA runs),
        and keeps the continuum only if that difference is within ``tolerance`` or, by
        default, moves no coefficient by more than its standard error from the data's
        scatter; otherwise it fits the CA.
    tolerance
        For ``"auto"``: the relative L1 error of the row-mean size (advise's metric)
        the continuum must meet against the CA. Default: the tolerance implied by the
        data's noise (see above).
    check_seeds
        CA runs of the continuum's check (default 8; ``"auto"`` needs >= 2). For a
        continuum fit the shift the check measures enters the uncertainty as its
        ``model`` term; 0 omits the check (and the term) for ``model="continuum"``.
    seeds
        The CA's seeds (the model is the mean over them); default the scene's seed.
    weights
        ``{"mean_size": w, "grading": w}``, each a number or an array of the
        observations' shape (per-point weights). Default 1 and 1.
    use
        Which observations to fit: ``"mean_size"``, ``"grading"``. Default: the
        row means if given, and the gradings if given and comminution is on.
    bootstrap
        CA only: sets of fresh seeds for the seed term of the uncertainty (0: none).
    log_scale
        ``{key: bool}`` to force the scale of a coefficient; default logarithmic for
        ``lo > 0`` and ``hi / lo >= 10``.
    start
        ``{key: value}`` starting values; default the base scene's value where it lies
        inside the bounds, else the middle of the range (in the fitting coordinate).
    scan
        Points of the space-filling scan that picks the starting point of the local
        least squares (default 8 per coefficient; 0: start at ``start``).
    max_evaluations
        Budget of model runs of each local optimisation (default 30 per coefficient + 30; for the
        CA, of each of its two passes).
    jacobian_step
        In the unit coordinate: the continuum's forward-difference step (default
        0.01); for the CA (default 0.05) the axial points around the estimate, and
        half the radius of the regression, from which the curvature term is read.
    threads
        OpenMP threads of each CA run (default 1; the result does not depend on it).

    Bad input (unknown keys, bounds outside a key's admissible range, NaNs, sizes
    <= 0, times past the scene's end, ...) raises ``ValueError`` before any model run.
    """
    from scipy.optimize import least_squares, minimize

    t_start = _time.perf_counter()
    base = validate_scene(scene)
    if "cycles" in base:
        raise ValueError("scene: a scene with [cycles] has no time axis to fit along; fit a plain comminution "
                         "scene with time.end")
    end = float(base["time"]["end"])
    obs = as_observation(observed)
    if model not in ("auto", "ca", "continuum"):
        raise ValueError(f"model must be 'auto', 'ca' or 'continuum', not {model!r}")
    for name, t in (("time", obs.time), ("grading_time", obs.grading_time)):
        if t is not None and t[-1] > end * (1 + 1e-9):
            raise ValueError(f"{obs.source}: {name} = {t[-1]:g} is past the scene's end, time.end = {end:g}")
    plist = _parse_params(base, params, log_scale or {})
    keys = [p.key for p in plist]
    comminution_on = ("comminution" in base and base["comminution"].get("k_b", 0) > 0) or \
        any(k.startswith("comminution.") for k in keys)
    if use is None:
        use_mean = obs.has_mean
        use_grading = obs.has_grading and (comminution_on or not obs.has_mean)
    else:
        use = [use] if isinstance(use, str) else list(use)
        bad = sorted(set(use) - {"mean_size", "grading"})
        if bad or not use:
            raise ValueError(f"use must name 'mean_size' and/or 'grading', got {use!r}")
        use_mean, use_grading = "mean_size" in use, "grading" in use
        if use_mean and not obs.has_mean:
            raise ValueError(f"{obs.source}: use includes mean_size, but the observations have none")
        if use_grading and not obs.has_grading:
            raise ValueError(f"{obs.source}: use includes grading, but the observations have none")
    w = _weights(weights, obs, use_mean, use_grading)
    if seeds is None:
        seeds = [int(base["lattice"]["seed"])]
    elif isinstance(seeds, (int, np.integer)):
        seeds = [int(seeds)]
    else:
        seeds = [int(s) for s in seeds]
    if not seeds or any(s < 0 for s in seeds) or len(set(seeds)) != len(seeds):
        raise ValueError(f"seeds must be distinct integers >= 0, got {seeds!r}")
    if scan is not None and not (isinstance(scan, (int, np.integer)) and scan >= 0):
        raise ValueError(f"scan must be an integer >= 0, got {scan!r}")
    if not (isinstance(bootstrap, (int, np.integer)) and bootstrap >= 0):
        raise ValueError(f"bootstrap must be an integer >= 0, got {bootstrap!r}")
    if tolerance is not None and not (isinstance(tolerance, (int, float, np.floating)) and not isinstance(
            tolerance, bool) and math.isfinite(tolerance) and tolerance > 0):
        raise ValueError(f"tolerance must be a finite number > 0 (a relative L1 error of sbar), got {tolerance!r}")
    if not (isinstance(check_seeds, (int, np.integer)) and not isinstance(check_seeds, bool) and check_seeds >= 0):
        raise ValueError(f"check_seeds must be an integer >= 0, got {check_seeds!r}")
    if model == "auto" and check_seeds < 2:
        raise ValueError(f"model='auto' chooses by a CA check of the continuum's answer over check_seeds >= 2 "
                         f"runs (got {check_seeds}); ask for model='ca' or model='continuum' instead")
    if tolerance is not None and model != "auto":
        raise ValueError(f"tolerance chooses the model of model='auto'; with model={model!r} it has no effect")
    check_seeds_list = (list(seeds) + [max(seeds) + 1 + k for k in range(check_seeds)])[:check_seeds]
    x0 = []
    for p in plist:
        table, name = p.key.split(".")
        v = (start or {}).get(p.key)
        if v is not None:
            if not (p.lo <= float(v) <= p.hi):
                raise ValueError(f"start[{p.key!r}] = {v} is outside the bounds ({p.lo:g}, {p.hi:g})")
            x0.append(p.to_unit(float(v)))
            continue
        cur = base.get(table, {}).get(name)
        x0.append(p.to_unit(cur) if isinstance(cur, (int, float)) and p.lo < cur < p.hi else 0.5)
    unknown_start = sorted(set(start or {}) - set(keys))
    if unknown_start:
        raise ValueError(f"start: {unknown_start[0]!r} is not one of the fitted parameters")

    # In the strict mode (segregation.substeps = "off"; by default the engine splits such steps
    # into sub-steps) the engine refuses a segregation probability it cannot represent (c > 2
    # with the calibrated conversion) on the initial lattice when a simulation is built: check
    # the largest k_s now, so that a bound the time step cannot reach is named before the fit starts.
    notes = []
    hi_scene = base
    for p in plist:
        if p.key == "segregation.k_s":
            hi_scene = _set(base, p.key, p.hi)
    if hi_scene is not base:
        from .simulation import Simulation
        try:
            Simulation(hi_scene, threads=threads)
        except ValueError as e:
            raise ValueError(f"parameter segregation.k_s: upper bound {dict(params)['segregation.k_s'][1]:g} "
                             f"is refused with this scene's time.dt: {e}") from None

    # choose the model
    solve = _continuum_solve()
    reason = ""
    if model in ("auto", "continuum"):
        if solve is None:
            reason = "grainca.continuum has no solve() in this version"
        elif use_grading and _two_sizes(base) is None:
            reason = "gradings are fitted and the scene is not a two-size mixture"
        else:
            try:
                trial = [p.to_value(u) for p, u in zip(plist, x0)]
                sc = base
                for p, v in zip(plist, trial):
                    sc = _set(sc, p.key, v)
                solve(validate_scene(sc), np.array([obs.time[0] if obs.has_mean else obs.grading_time[0]]),
                      form="ca")
            except ValueError as e:
                reason = f"grainca.continuum.solve refuses the scene: {e}"
        if reason and model == "continuum":
            raise ValueError(f"model='continuum' is not available: {reason}")
    if max_evaluations is None:
        budget = 30 * (len(plist) + 1)
    elif isinstance(max_evaluations, (int, np.integer)) and max_evaluations >= 2 * len(plist) + 2:
        budget = int(max_evaluations)
    else:
        raise ValueError(f"max_evaluations must be an integer >= {2 * len(plist) + 2}, got {max_evaluations!r}")

    def run_fit(engine, model_reason, notes):
        """The fit with one model (the CA or the continuum); returns the FitResult."""
        is_ca = engine.name == "ca"
        h = float(jacobian_step) if jacobian_step is not None else (0.05 if is_ca else 0.01)
        if not (0 < h < 0.5):
            raise ValueError(f"jacobian_step must lie in (0, 0.5), got {jacobian_step!r}")

        # residuals
        scale = float(np.mean(obs.mean_size)) if use_mean else 1.0
        blocks = []
        if use_mean:
            blocks.append(("mean_size", obs.mean_size.ravel(), np.sqrt(w["mean_size"].ravel() / obs.mean_size.size)
                           / scale))
        if use_grading:
            blocks.append(("grading", obs.cdf.ravel(), np.sqrt(w["grading"].ravel() / obs.cdf.size)))
        # The CA's residuals of a block with more observations than the CA values they are read from are
        # kept in as many numbers as those values (_Reduction: the same fit), so that the runs a CA fit
        # keeps cost memory in proportion to the model, not to the data.
        reduced = engine.reductions(base, blocks) if is_ca else {}
        sizes = [reduced[b[0]].size if b[0] in reduced else b[1].size for b in blocks]
        c0 = sum(r.c0 for r in reduced.values())   # |r|^2 = |reduced r|^2 + c0 for every evaluation
        n_res = sum(sizes)
        n_obs = sum(b[1].size for b in blocks)     # observations: the degrees of freedom
        block_of = np.concatenate([np.full(n, i) for i, n in enumerate(sizes)])

        history: List[dict] = []
        # Every CA evaluation is kept (the regression Gauss-Newton reads them all); of the continuum's only
        # the latest few (its trust region asks again only for the point it is at), so that memory is
        # a constant times the data.
        cache: Dict[tuple, tuple] = {}
        keep = None if is_ca else 4 * (len(plist) + 1)

        def scene_at(u):
            sc = base
            for p, ui in zip(plist, u):
                sc = _set(sc, p.key, p.to_value(ui))
            return sc

        def residual(name, prediction, data, wt):
            if name in reduced:
                return reduced[name].residual(prediction)
            return (prediction.ravel() - data) * wt

        def evaluate(u, kind, run_seeds=None, prediction=False):
            """(residuals, the model at the observed points if ``prediction`` else None, why refused)."""
            run_seeds = list(run_seeds or seeds)
            ukey = (tuple(np.round(np.asarray(u, dtype=float), 12)), tuple(run_seeds))
            sc = scene_at(u)
            if ukey in cache:
                r, refused = cache[ukey]
                if prediction and refused is None:   # the runs are deterministic: the same values again
                    m, g = engine.predict(sc, run_seeds)
                    return r, {"mean_size": m, "cdf": g}, refused
                return r, None, refused
            vals = {p.key: p.to_value(ui) for p, ui in zip(plist, u)}
            refused = pred = None
            try:
                m, g = engine.predict(sc, run_seeds)
                parts = {"mean_size": m, "grading": g}
                r = np.concatenate([residual(name, parts[name], data, wt) for name, data, wt in blocks])
                if prediction:
                    pred = {"mean_size": m, "cdf": g}
            except ValueError as e:
                # the engine refused the trial (e.g. segregation c > 2 mid-run): a large residual makes the
                # trust region step back; the note says so
                refused = str(e)
                r = np.concatenate([np.full(n, _PENALTY / math.sqrt(n)) for n in sizes])
            cost = float(r @ r) + (c0 if refused is None else 0.0)
            history.append({"values": vals, "cost": cost, "refused": refused, "kind": kind, "seeds": run_seeds})
            if keep is not None and len(cache) >= keep:
                del cache[next(iter(cache))]
            cache[ukey] = (r, refused)
            return r, pred, refused

        def jac(u, run_seeds=None):
            r0 = evaluate(u, "objective" if run_seeds is None else "bootstrap", run_seeds)[0]
            J = np.zeros((n_res, len(plist)))
            for i in range(len(plist)):
                for step in ((h, -h) if u[i] + h <= 1.0 else (-h, h)):
                    v = np.array(u, dtype=float)
                    v[i] = v[i] + step
                    if not 0.0 <= v[i] <= 1.0:
                        continue
                    r1, _, refused = evaluate(v, "jacobian" if run_seeds is None else "bootstrap", run_seeds)
                    if refused is None:
                        J[:, i] = (r1 - r0) / step
                        break
            return J

        def optimise(u0, run_seeds=None):
            kind = "objective" if run_seeds is None else "bootstrap"
            if is_ca:
                # Two passes: the second restarts from the first's end with the full radius and its own runs.
                # One pass from a start along the k_s-D valley froze short of the minimum on the side it came
                # from (the radius shrinks every iteration while the steps along the weakly curved valley are
                # shortened by the noise floor of the curvature): measured on the segregation + mixing case of
                # docs/fitting.md from the scan's start, D 16 % low with twice the linearised spread; the
                # restart's +- radius points bracket the minimum, and both went away (docs/fitting.md).
                u1, msg = u0, ""
                for _ in range(_PASSES):
                    u1, msg = _regression_gauss_newton(lambda u: evaluate(u, kind, run_seeds), u1, budget)
                return u1, msg
            sol = least_squares(lambda u: evaluate(u, kind, run_seeds)[0], np.array(u0, dtype=float),
                                jac=lambda u: jac(u, run_seeds), bounds=(0.0, 1.0), method="trf", x_scale=1.0,
                                xtol=1e-3, ftol=1e-4, gtol=1e-8, max_nfev=budget)
            return sol.x, str(sol.message)

        def one_fit(run_seeds=None):
            """Scan, then the local method; the fit with one set of seeds."""
            kind = "objective" if run_seeds is None else "bootstrap"
            r0, _, refused0 = evaluate(np.array(x0), kind, run_seeds)
            if refused0 is not None:
                raise ValueError(f"the model refuses the starting point {scene_values(plist, x0)}: {refused0}")
            # A space-filling scan (Latin hypercube, fixed seed) picks the start: the CA's cost is flat and
            # noisy far from the optimum, where a local method given a poor start stops early.
            u_start, c_start = np.array(x0, dtype=float), float(r0 @ r0)
            n_scan = 8 * len(plist) if scan is None else int(scan)
            if n_scan > 0:
                from scipy.stats import qmc

                for u in qmc.LatinHypercube(d=len(plist), seed=0).random(n_scan):
                    r, _, refused = evaluate(u, "scan" if run_seeds is None else "bootstrap", run_seeds)
                    if refused is None and float(r @ r) < c_start:
                        u_start, c_start = u, float(r @ r)
            return optimise(u_start, run_seeds)

        u_main, message = one_fit()
        # CA: the same fit with `bootstrap` fresh sets of seeds. The estimate is the mean of all the fits
        # (in the fitting coordinate) and their spread / sqrt(count) its error from the CA's own noise.
        fits = [u_main]
        re_fits = []
        if is_ca and bootstrap > 0:
            top = max(seeds)
            for k in range(bootstrap):
                s_k = [top + 1 + k * len(seeds) + j for j in range(len(seeds))]
                try:
                    u_k, _ = one_fit(s_k)
                except ValueError as e:
                    notes.append(f"the fit with seeds {s_k} was refused by the engine: {e}")
                    continue
                fits.append(u_k)
                re_fits.append({"seeds": s_k, "values": scene_values(plist, u_k)})
        u_best = np.mean(np.array(fits), axis=0)
        r_best, pred_best, refused_best = evaluate(u_best, "objective", prediction=True)
        if refused_best is not None:
            u_best = u_main
            notes.append(f"the mean of the fits was refused by the engine ({refused_best}): the fit with seeds "
                         f"{seeds} is reported instead")
            r_best, pred_best, _ = evaluate(u_best, "objective", prediction=True)
        cost = float(r_best @ r_best) + c0

        # uncertainty: Gauss-Newton sandwich with per-block residual variance
        if is_ca:
            # the Jacobian by regression on the points within 2 steps of the estimate (the axial points
            # +- one step, and those the optimiser left there): single differences are noise-dominated
            for i in range(len(plist)):
                for sgn in (1.0, -1.0):
                    v = np.array(u_best, dtype=float)
                    v[i] += sgn * h
                    if 0.0 <= v[i] <= 1.0:
                        evaluate(v, "jacobian")
            mine = {k[0]: c[0] if c[1] is None else None for k, c in cache.items() if k[1] == tuple(seeds)}
            _, J, M, noise, _ = _local_regression(mine, u_best, 2 * h)
        else:
            J = jac(u_best)
            M, noise = np.zeros((len(plist) + 1, len(plist) + 1)), np.zeros(n_res)
        dof = max(1, n_obs - len(plist))
        var = np.zeros(n_res)
        for i, (name, data, _) in enumerate(blocks):
            sel = block_of == i
            c0_i = reduced[name].c0 if name in reduced else 0.0
            var[sel] = (np.sum(r_best[sel] ** 2) + c0_i) / data.size * n_obs / dof
        # the regression's noise inflates J^T J and J^T V J by tr(Sigma) M and tr(V Sigma) M (see _local_quadratic)
        m_top = float(np.max(np.linalg.eigvalsh(M[1:, 1:]))) if is_ca else 0.0
        A_raw = J.T @ J - float(np.sum(noise)) * M[1:, 1:]
        A = _positive(A_raw, float(np.sum(noise)) * m_top)
        A_inv = np.linalg.pinv(A)
        B = _positive((J.T * var) @ J - float(np.sum(var * noise)) * M[1:, 1:], float(np.sum(var * noise)) * m_top)
        cov_curv = A_inv @ B @ A_inv
        if is_ca:
            eig, vec = np.linalg.eigh(0.5 * (A_raw + A_raw.T))
            for lam, v in zip(eig, vec.T):
                if lam < float(np.sum(noise)) * m_top:
                    # The cost is flat to within the CA's noise over +- 2h along v: no curvature to read there.
                    # Look further along v (a profile): at scales T = 4h, 8h, ... up to the bounds' chord through
                    # the estimate, regress the residual vector on the distance t along v over the runs at
                    # t = 0, +-2h, +-T/2, +-T, and take the first scale at which the slope is resolved above the
                    # noise (the same test); its se along v, (b^T V b) / (b^T b)^2 with b the noise-corrected
                    # slope, but at least 2h, is the curvature term along v. If no scale resolves it, nothing
                    # says where along v, inside the bounds, the optimum is: the term is the distance to the
                    # farther end of the chord, and the interval of a coefficient along v spans its bounds.
                    # (With +- 2h alone, the all-three case of docs/fitting.md reported D = 0.0056 +- 0.0064 for
                    # a truth of 0.02; with the chord alone, k_b, which lies a little along that direction,
                    # got +- 0.9 where the gradings fix it to +- 0.1.)
                    ends = [((1.0 - ui) / vi if vi > 0 else -ui / vi, -ui / vi if vi > 0 else (1.0 - ui) / vi)
                            for ui, vi in zip(u_best, v) if abs(vi) > 1e-12]
                    t_hi = min(e[0] for e in ends)
                    t_lo = max(e[1] for e in ends)
                    chord = max(t_hi, -t_lo, 2 * h)
                    reach, scale_found = chord, None
                    probes = {0.0: r_best}
                    T = 4 * h
                    while True:
                        for t in (2 * h, -2 * h, T / 2, -T / 2, T, -T):
                            t = min(max(t, t_lo), t_hi)
                            if t not in probes:
                                r_t, _, refused_t = evaluate(np.clip(u_best + t * v, 0.0, 1.0), "profile")
                                if refused_t is None:
                                    probes[t] = r_t
                        ts = np.array(sorted(probes))
                        if ts.size >= 4:
                            X = np.column_stack([np.ones(ts.size), ts])
                            R = np.array([probes[t] for t in ts])
                            coef, *_ = np.linalg.lstsq(X, R, rcond=None)
                            M1 = np.linalg.pinv(X.T @ X)
                            nse = np.sum((R - X @ coef) ** 2, axis=0) / max(1, ts.size - 2)
                            b_v = coef[1]
                            lam_v = float(b_v @ b_v) - float(np.sum(nse)) * M1[1, 1]
                            if lam_v > float(np.sum(nse)) * M1[1, 1]:
                                reach = min(chord, max(2 * h, math.sqrt(float(np.sum(var * b_v ** 2))) / lam_v))
                                scale_found = T
                                break
                        if T >= chord:
                            break
                        T = min(2 * T, chord)
                    cov_curv = cov_curv + reach ** 2 * np.outer(v, v)
                    mix = ", ".join(f"{c:+.2f} {p.key}" for c, p in zip(v, plist) if abs(c) >= 0.1)
                    if scale_found is None:
                        notes.append(f"the combination ({mix}) of the fitting coordinates is not resolved above the "
                                     f"CA's noise within {2 * h:g} of the estimate nor, along it, out to the bounds: "
                                     f"these observations do not determine it, and its curvature term reaches the "
                                     f"bounds ({reach:.2g} of the range along it)")
                    else:
                        notes.append(f"the combination ({mix}) of the fitting coordinates is not resolved above the "
                                     f"CA's noise within {2 * h:g} of the estimate; along it the cost rises above the "
                                     f"noise within {scale_found:.2g} of the range, and its curvature term is the "
                                     f"standard error read there ({reach:.2g} of the range along it): it is weakly "
                                     "determined by these observations")
        se_u = {"curvature": np.sqrt(np.clip(np.diag(cov_curv), 0, None))}
        if np.any(np.diag(A) == 0):
            flat = [p.key for p, a in zip(plist, np.diag(A)) if a == 0]
            notes.append(f"the cost does not change with {', '.join(flat)} at the estimate (over a step of "
                         f"{h:g} of the range): it is not determined by these observations")
            for i, a in enumerate(np.diag(A)):
                if a == 0:
                    se_u["curvature"][i] = float("inf")
        noise_ratio = None
        prediction_seed_sets = 1
        if len(fits) > 2:
            sd_one = np.std(np.array(fits), axis=0, ddof=1)        # the spread of a single fit over seeds
            se_u["seeds"] = sd_one / math.sqrt(len(fits))
            # The data's own scatter moves the estimate too, and the mean over fits does not average it away.
            # Taken to have the CA's correlation structure (as data made by a larger CA, or by a system the
            # CA models, do), its effect is a single fit's spread times sqrt(rho), rho = var_data / var_model:
            # at the estimate, E|r_k|^2 = var_model + var_data (+ misfit) over the seed sets k, and the
            # scatter of the r_k about their mean gives var_model.
            runs = [evaluate(u_best, "bootstrap" if k else "objective", ss, prediction=True)
                    for k, ss in enumerate([list(seeds)] + [f["seeds"] for f in re_fits])]
            rs = np.array([r for r, _, refused in runs if refused is None])
            preds = [pr for _, pr, refused in runs if refused is None]
            if len(preds) > 2:
                # the figure shows the model at the estimate averaged over the seed sets (less noisy than one)
                pred_best = {k: (np.mean([pr[k] for pr in preds], axis=0) if pred_best[k] is not None else None)
                             for k in pred_best}
                prediction_seed_sets = len(preds)
            if len(rs) > 2:
                var_model = float(np.sum((rs - rs.mean(axis=0)) ** 2)) / (len(rs) - 1)
                total = float(np.mean(np.sum(rs ** 2, axis=1))) + c0
                noise_ratio = max(0.0, total - var_model) / var_model if var_model > 0 else float("inf")
                se_u["data"] = sd_one * math.sqrt(noise_ratio)
        model_check = None
        if not is_ca and check_seeds > 0:
            model_check = _continuum_check(
                _CAModel(obs, use_mean, use_grading, threads), scene_at(u_best), check_seeds_list, blocks, r_best,
                pred_best, J, A_inv, plist, u_best, scale, notes)
            if model_check is not None:
                # The continuum is deterministic, so its curvature term sees only the data's scatter about it;
                # the difference between the continuum and the CA (what the data are compared with when they are
                # a CA run or a system the CA models) moves the estimate by the shift measured here, which is
                # not noise and does not shrink with more data: it enters in quadrature with its own se.
                se_u["model"] = np.sqrt(model_check["shift_unit"] ** 2 + model_check["shift_unit_se"] ** 2)
                if model_check["data_unit"] is not None:
                    se_u["data"] = model_check["data_unit"]
        if "data" in se_u:
            # the curvature and data terms both estimate the data's effect (independent residuals, or the CA's
            # correlations): take the larger, with the seeds term (CA) or the model term (continuum) in quadrature
            other = se_u["seeds"] if is_ca else se_u["model"]
            total_u = np.sqrt(other ** 2 + np.maximum(se_u["curvature"], se_u["data"]) ** 2)
        else:
            total_u = np.sqrt(sum(v ** 2 for v in se_u.values()))
        values = {p.key: p.to_value(u) for p, u in zip(plist, u_best)}
        parts = {name: {p.key: abs(p.slope(u)) * float(s) for p, u, s in zip(plist, u_best, v)}
                 for name, v in se_u.items()}
        uncertainty = {p.key: abs(p.slope(u)) * float(s) for p, u, s in zip(plist, u_best, total_u)}
        # A 95 % interval: with a seed term its scale comes from the spread of len(fits) fits, so Student's t
        # with len(fits) - 1 degrees of freedom (2.78 for 5 fits), else 1.96.
        from scipy.stats import t as student_t

        q = float(student_t.ppf(0.975, len(fits) - 1)) if "seeds" in se_u else 1.96
        interval = {}
        for p, u, s in zip(plist, u_best, total_u):
            lo = p.to_value(u - q * s) if math.isfinite(s) else p.lo
            hi = p.to_value(u + q * s) if math.isfinite(s) else p.hi
            interval[p.key] = (lo, hi)
        if "data" in se_u and not is_ca:
            method = (f"model (the shift of the estimate that the continuum's difference from the CA at the fitted "
                      f"values causes, measured with {len(model_check['seeds'])} CA runs, with its standard error) "
                      f"in quadrature with the larger of curvature (Gauss-Newton sandwich, residuals independent) "
                      f"and data (one CA realisation's effect on the estimate times sqrt(var_data / var_model) = "
                      f"sqrt({model_check['noise_ratio']:.3g}): the data's scatter taken to be correlated like the "
                      f"CA's noise)")
        elif "data" in se_u:
            method = (f"seeds (standard error of the mean of {len(fits)} fits with independent seeds) in quadrature "
                      f"with the larger of curvature (Gauss-Newton sandwich, residuals independent) and data (a "
                      f"single fit's spread over seeds times sqrt(var_data / var_model) = sqrt({noise_ratio:.3g}): the "
                      f"data's scatter taken to be correlated like the CA's noise)")
        elif is_ca:
            method = ("curvature only (Gauss-Newton sandwich, residuals independent): with fewer than 3 fits there "
                      "is no seed term, and the CA's noise, correlated in z and t, is not in it (use bootstrap >= 2)")
        elif "model" in se_u:
            method = (f"curvature (Gauss-Newton sandwich, residuals independent, variance per block: the data's "
                      f"scatter about the deterministic continuum) in quadrature with model (the shift of the "
                      f"estimate that the continuum's difference from the CA at the fitted values causes, measured "
                      f"with {len(model_check['seeds'])} CA runs, with its standard error)")
        else:
            method = ("curvature only (Gauss-Newton sandwich, residuals independent, variance per block): the "
                      "continuum is deterministic, so the residuals are the data's scatter about it; the continuum's "
                      "difference from the CA is NOT in it (check_seeds = 0)")
            notes.append("the uncertainty omits the continuum's difference from the CA (check_seeds = 0): on CA-made "
                         "data it can be several times the reported standard error (docs/fitting.md)")
        for p, u in zip(plist, u_best):
            if u <= 1e-6 or u >= 1 - 1e-6:
                notes.append(f"{p.key} ended on its {'lower' if u <= 0.5 else 'upper'} bound "
                             f"({p.to_value(u):g}): widen the bounds")
        n_refused = sum(1 for hh in history if hh["refused"] is not None)
        if n_refused:
            first = next(hh for hh in history if hh["refused"] is not None)
            notes.append(f"{n_refused} trial(s) were refused by the engine and scored as a large cost "
                         f"(first: {first['refused']}); segregation sub-steps (issue 13) will remove this")
        fitted = validate_scene(scene_at(u_best))
        return FitResult(
            values=values, uncertainty=uncertainty, interval=interval, uncertainty_parts=parts,
            uncertainty_method=method, model=engine.name, model_reason=model_reason, scene=fitted,
            scene_text=_core.scene_text(_plain(fitted)), cost=cost, history=history, observation=obs,
            prediction=pred_best, prediction_seed_sets=prediction_seed_sets, seeds=list(seeds), bootstrap_fits=re_fits,
            n_evaluations=len(history), model_check=_public_check(model_check, plist),
            wall_time=_time.perf_counter() - t_start, message=message, notes=notes,
            log_scale={p.key: p.log for p in plist}, bounds={p.key: (p.lo, p.hi) for p in plist})
    if model == "ca" or reason:
        return run_fit(_CAModel(obs, use_mean, use_grading, threads),
                       "asked for" if model == "ca" else f"since {reason}", notes)
    res_c = run_fit(_ContinuumModel(obs, use_mean, use_grading, solve),
                    "asked for" if model == "continuum" else "", list(notes))
    if model == "continuum":
        return res_c
    # model="auto": advise's rule (docs/accuracy.md), the cheaper admissible model whose measured error is within
    # the tolerance. The continuum is the cheaper; its error is measured on this scene at its fitted values against
    # the CA (advise's table measures both against the exact continuum, which neither CA-made data nor the CA at
    # the scene's N_z are).
    mc = res_c.model_check
    if mc is None:
        ok, why = False, "the CA check of the continuum's answer was refused by the engine"
    else:
        eps = mc["relative_l1"]
        # the standard error from the data's scatter: the larger of the curvature and data terms, as in the total
        pp = res_c.uncertainty_parts
        curv = np.array([max(pp["curvature"][p.key], pp.get("data", pp["curvature"])[p.key])
                         / abs(p.slope(p.to_unit(res_c.values[p.key]))) for p in plist])
        # the shift counted at its upper 2-se bound, as advise counts the CA's error at mean + 2 sd
        worst = (np.abs(mc["shift_unit"]) + 2 * np.array(mc["shift_unit_se"])) / np.maximum(curv, 1e-300)
        implied = eps / float(np.max(worst)) if np.max(worst) > 0 else float("inf")
        if tolerance is not None:
            tol, source = float(tolerance), "the requested tolerance"
        else:
            tol, source = implied, ("the tolerance implied by the data's noise (the difference at which the "
                                    "continuum would move a coefficient by one standard error of its fit)")
        ok = eps <= tol
        why = (f"the continuum's measured difference from the CA at its fitted values, relative L1 of the row "
               f"means {eps:.2%} ({len(mc['seeds'])} CA runs), is {'within' if ok else 'above'} {source}, "
               f"{tol:.2%}")
    if ok:
        res_c.model_reason = f"since {why}"
        return res_c
    res = run_fit(_CAModel(obs, use_mean, use_grading, threads), f"since {why}", notes)
    res.model_check = mc
    if mc is not None:
        res.notes.append("the continuum's fit (not used): " + ", ".join(
            f"{k} = {v:.4g} +- {res_c.uncertainty[k]:.2g}" for k, v in res_c.values.items()))
    return res


def scene_values(plist, u) -> dict:
    return {p.key: p.to_value(ui) for p, ui in zip(plist, u)}
