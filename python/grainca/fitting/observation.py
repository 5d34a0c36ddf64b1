"""What a fit compares with: row means and/or cumulative gradings, read and checked.

``as_observation`` takes a grainca output file, an ``.npz`` file, an xarray Dataset or a
dict and returns an :class:`Observation`, or raises ValueError naming what is wrong
(the file, the array, the index) before any model runs.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from typing import Mapping, Optional

import numpy as np

from .. import _core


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


def _read_npz(path: str) -> dict:
    """The arrays of an .npz file, refused (ValueError naming the file) if it is not a
    regular file, not an npz (a zip of .npy arrays), or declares an array larger than
    the bytes it holds, before any array is read."""
    import zipfile

    from .. import io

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
    from .. import io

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
        _read_means(obs, observed, where)
    if "grading" in observed and "cdf" in observed:
        raise ValueError(f"{where}: give grading (cells per size bin) or cdf (cumulative fractions), not both")
    if "grading" in observed or "cdf" in observed:
        _read_gradings(obs, observed, where)
    if obs.mean_size is None and obs.cdf is None:
        raise ValueError(f"{where}: holds neither mean_size nor a grading (cdf or grading with size)")
    return obs


def _read_means(obs: Observation, observed: Mapping, where: str) -> None:
    """obs.time, obs.z and obs.mean_size from ``observed``, checked."""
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


def _read_gradings(obs: Observation, observed: Mapping, where: str) -> None:
    """obs.grading_time, obs.grading_z, obs.size and obs.cdf (from a cdf, or a grading's cells per bin)
    from ``observed``, checked."""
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
