"""Size classes: the grid of sizes the continuum's state lives on, and the scene's start on it.

Pure numpy: nothing here touches the compiled engine (the scene arrives validated).

A state ``phi[i, k]`` is the volume fraction of row ``i`` held by class ``k``. Without
comminution the distinct initial sizes are the classes (exact point classes), or, when
there are more than MAX_POINT_CLASSES of them, a log grid; with comminution always a log
grid down to a floor, since fragments take every size below their parent.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Mapping, Optional

import numpy as np

__all__ = ["engine_size_edges"]

#: the largest number of distinct initial sizes kept as exact point classes (no comminution)
MAX_POINT_CLASSES = 64
#: size classes (a bound of solve's arguments: beyond it a solve would not end in any reasonable time)
MAX_CLASSES = 10**5


@dataclass(frozen=True)
class _Classes:
    sizes: np.ndarray                 # (K,) the size each class stands for, ascending
    edges: Optional[np.ndarray]       # (K + 1,) log-spaced edges, or None for exact point sizes
    h: float = 0.0                    # log width of a class (log grid)


def _log_classes(s_top: float, s_floor: float, per_decade: float) -> _Classes:
    """Log-spaced classes whose top class has mean s_top and whose bottom edge is <= s_floor.

    A class holds its volume spread uniformly in ln s over [e_k, e_k+1]; the size it
    stands for is that density's mean, the logarithmic mean (e_k+1 - e_k)/h.
    """
    h = math.log(10.0) / per_decade
    top_edge = s_top * h / (1.0 - math.exp(-h))
    K = max(2, int(math.ceil(math.log(top_edge / s_floor) / h - 1e-9)))
    edges = top_edge * np.exp(-h * (K - np.arange(K + 1)))
    edges[-1] = top_edge
    return _Classes(sizes=(edges[1:] - edges[:-1]) / h, edges=edges, h=h)


def _place(values: np.ndarray, weights: np.ndarray, cl: _Classes) -> np.ndarray:
    """Volume fractions per class of point sizes, each split between the two classes
    whose sizes bracket it so that volume and mean size are both kept exactly."""
    s = cl.sizes
    out = np.zeros(s.size)
    if cl.edges is None:
        idx = np.searchsorted(s, values)
        np.add.at(out, idx, weights)
        return out
    k = np.clip(np.searchsorted(s, values, side="right") - 1, 0, s.size - 2)
    frac = np.clip((s[k + 1] - values) / (s[k + 1] - s[k]), 0.0, 1.0)
    np.add.at(out, k, weights * frac)
    np.add.at(out, k + 1, weights * (1.0 - frac))
    return out


def _initial_values(sc: Mapping[str, Any]):
    """The engine's initial sizes as (values, weights) of one row, plus the layered split.

    powerlaw: the N_x sizes F^(1/(3 - alpha)), F = k/N_x, every row the same (initial.hpp);
    bidisperse: each column holds round(phi N_z) smalls in random order, so every row's
    expected small fraction is round(phi N_z)/N_z; layered: the same cells, smalls in the
    bottom round(phi N_z) rows.
    """
    ini = sc["initial"]
    nz, nx = sc["lattice"]["nz"], sc["lattice"]["nx"]
    if ini["kind"] == "powerlaw":
        v = (np.arange(1, nx + 1) / nx) ** (1.0 / (3.0 - ini["alpha"]))
        return v, np.full(nx, 1.0 / nx), None
    n_small = int(round(ini["fraction_small"] * nz))   # std::llround: half away from zero
    if ini["fraction_small"] * nz - math.floor(ini["fraction_small"] * nz) == 0.5:
        n_small = int(math.floor(ini["fraction_small"] * nz)) + 1
    f = n_small / nz
    v = np.array([ini["small"], ini["large"]], dtype=float)
    return v, np.array([f, 1.0 - f]), (n_small / nz if ini["kind"] == "layered" else None)


def engine_size_edges(max_size: float) -> np.ndarray:
    """The engine's grading bins (docs/output.md): 8 per decade over 12 decades below
    the power of ten at or above the largest initial size."""
    top = math.ceil(math.log10(max_size))
    return 10.0 ** (top - 12 + np.arange(97) / 8.0)


def _check_classes(s_top: float, s_floor: float, per_decade: float) -> None:
    """The classes _log_classes would make from s_floor to s_top, counted before they are made."""
    decades = math.log10(s_top / s_floor)
    if decades * per_decade > MAX_CLASSES:
        raise ValueError(f"classes_per_decade = {per_decade:g} over {decades:.3g} decades makes "
                         f"{decades * per_decade:.3g} size classes, more than {MAX_CLASSES}")


def size_classes(values: np.ndarray, comminution: bool, s_floor: float, per_decade: float) -> _Classes:
    """The classes for initial sizes ``values``: a log grid down to ``s_floor`` times the largest
    with comminution, else the distinct sizes (a log grid over them when there are too many)."""
    top = float(values.max())
    if comminution:
        _check_classes(top, s_floor * top, per_decade)
        return _log_classes(top, s_floor * top, per_decade)
    distinct = np.unique(values)
    if distinct.size <= MAX_POINT_CLASSES:
        return _Classes(sizes=distinct, edges=None)
    _check_classes(top, float(values.min()) * 0.999, per_decade)
    return _log_classes(top, float(values.min()) * 0.999, per_decade)


def point_sizes(sc: Mapping[str, Any], comminution: bool) -> Optional[np.ndarray]:
    """The exact sizes the continuum solves ``sc`` on (its point classes, ascending), or None where
    it solves on a log grid: a grading of point classes is a staircase with a step at each."""
    cl = size_classes(_initial_values(sc)[0], comminution, 1.0, 1.0) if not comminution else None
    return None if cl is None or cl.edges is not None else cl.sizes


def initial_state(values: np.ndarray, weights: np.ndarray, layered_at: Optional[float], cl: _Classes,
                  nz: int) -> np.ndarray:
    """phi[i, k] at t = 0 on ``nz`` rows: every row the same, or, for a layered start, smalls
    filling z < layered_at, each row's small fraction its cell average of that step."""
    row = _place(values, weights, cl)
    if layered_at is None:
        return np.tile(row, (nz, 1))
    dz = 1.0 / nz
    small = np.clip((layered_at - np.arange(nz) * dz) / dz, 0.0, 1.0)
    pure_small = _place(values[:1], np.ones(1), cl)
    pure_large = _place(values[1:], np.ones(1), cl)
    return small[:, None] * pure_small[None, :] + (1.0 - small)[:, None] * pure_large[None, :]


# Sums over the classes, which every exchange and the fragment distribution need.

def _excl_cumsum(x):
    """sum over classes strictly below k, along the last axis."""
    c = np.cumsum(x, axis=-1)
    return np.concatenate([np.zeros(x.shape[:-1] + (1,)), c[..., :-1]], axis=-1)


def _excl_rcumsum(x):
    """sum over classes strictly above k, along the last axis."""
    c = np.cumsum(x[..., ::-1], axis=-1)[..., ::-1]
    return np.concatenate([c[..., 1:], np.zeros(x.shape[:-1] + (1,))], axis=-1)
