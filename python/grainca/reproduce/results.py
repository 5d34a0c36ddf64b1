"""What a member's run hands to the figures and the report: one type per runner kind.

A continuum mirror of a kind returns that kind's type with the same field names (the
fields only the CA has stay None), so a figure reads both alike: ``r.mean_size`` is the
mean size over time whichever model made it. A run that failed is a ``Failed``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Optional

import numpy as np

__all__ = ["Run", "Failed", "ComminutionResult", "BoxcountResult", "CyclesResult", "ColumnResult"]


class Run:
    """What every result carries beside its kind's fields: the seed and the worker's wall time,
    which run_figures adds once it has the result, and the cost a report totals (none for a
    failed run or a continuum solve)."""
    seed: int = 0
    wall_total: float = math.nan
    steps: int = 0
    cells: int = 0


@dataclass
class Failed(Run):
    """A run that raised: one failed member must not lose the others' hours of work."""
    error: str


@dataclass
class ComminutionResult(Run):
    """Closed comminution (one row): alpha and the mean size at the recorded times, gradings at the snapshots."""
    t: np.ndarray
    alpha: np.ndarray
    mean_size: np.ndarray
    snap_t: np.ndarray
    gradings: np.ndarray          # (snapshot, size): F at ``sizes``
    sizes: np.ndarray
    wall: float
    absorbed_at: float = math.nan  # when the CA had no eligible cell left (nan: never, or a continuum)
    steps: int = 0
    cells: int = 0


@dataclass
class BoxcountResult(Run):
    """alpha of windows of width L around a few centres of one row, and of the whole row."""
    L: np.ndarray
    centres: np.ndarray
    alpha: np.ndarray             # (centre, L)
    alpha_all: float
    wall: float
    steps: int = 0
    cells: int = 0


@dataclass
class CyclesResult(Run):
    """Cycles of crushing: gradings, number curves and alpha after the recorded cycles."""
    cycles: np.ndarray
    gradings: np.ndarray
    numbers: np.ndarray
    alpha: np.ndarray
    alpha_number: np.ndarray
    steps_per_cycle: np.ndarray
    sizes: np.ndarray
    wall: float
    steps: int = 0
    cells: int = 0


@dataclass
class ColumnResult(Run):
    """A column (N_z > 1): row means over time, gradings at the recorded depths, alpha at the recorded times."""
    t: np.ndarray
    sbar: np.ndarray              # (time, z) row mean sizes
    z: np.ndarray
    depths: np.ndarray
    rows: np.ndarray              # the row of each depth
    final_gradings: np.ndarray    # (depth, size): F at ``sizes`` at the end
    sizes: np.ndarray
    alpha_t: np.ndarray
    alpha: np.ndarray
    wall: float
    # the CA's alone (None for a continuum)
    initial_gradings: Optional[np.ndarray] = None
    grading_t: Optional[np.ndarray] = None
    gradings_at: Optional[np.ndarray] = None     # (grading time, depth, size)
    lognormal: Optional[np.ndarray] = None       # (depth, [mu, sigma, ks statistic, p value]), if recorded
    crushes: int = 0
    steps: int = 0
    cells: int = 0
