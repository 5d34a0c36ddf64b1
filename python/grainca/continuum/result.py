"""What ``solve`` returns: the state at the requested times, its grading, and its ways out.

Touches the compiled engine (``_core``) only for the scene's canonical text in
``to_xarray``; writing goes through output.py, which imports nothing of the solver.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Optional

import numpy as np

from .. import _core
from .classes import _initial_values, engine_size_edges
from .output import write_result

__all__ = ["ContinuumResult"]


@dataclass
class ContinuumResult:
    """What ``solve`` returns. ``phi[t, i, k]`` is the volume fraction of row ``i`` in class ``k``."""
    t: np.ndarray                 #: (T,) the requested times
    z: np.ndarray                 #: (N_z,) row centres
    mean_size: np.ndarray         #: (T, N_z) row mean size sbar = sum_k phi s_k; (T, N_c, N_z) with [flow]
    phi: np.ndarray               #: (T, N_z, K) volume fraction per size class; (T, N_c, N_z, K) with [flow]
    sizes: np.ndarray             #: (K,) the size each class stands for
    edges: Optional[np.ndarray]   #: (K + 1,) class edges (log grid), None for exact point classes
    scene: dict                   #: the canonical scene solved
    form: str
    info: dict = field(default_factory=dict)   #: steps taken, what limited them
    #: [flow] only (else None): (N_c,) the stations' centres downslope, (c + 1/2) dx
    station: Optional[np.ndarray] = None
    #: [flow] only: (T, N_z, K) expected cells of each row and class that have left the last
    #: station by each time (cumulative, as the engine's outflow_grading), and entered station 0
    outflow: Optional[np.ndarray] = None
    inflow: Optional[np.ndarray] = None

    def cdf(self, s) -> np.ndarray:
        """F(s): the volume fraction of each row with size <= s, ``(T, N_z, len(s))``.

        Exact for the solver's representation: point classes are steps; a log class
        holds its volume uniformly in ln s between its edges (F = 1 from the largest
        initial size up).
        """
        return self._below(self.phi, s, 1.0)

    def _below(self, x, s, total):
        """The part of ``x`` (per class, last axis) at sizes <= s; ``total`` above the largest class."""
        s = np.atleast_1d(np.asarray(s, dtype=float))
        cum = np.concatenate([np.zeros(x.shape[:-1] + (1,)), np.cumsum(x, axis=-1)], axis=-1)
        if self.edges is None:
            n = np.searchsorted(self.sizes, s, side="right")
            return cum[..., n]
        u = np.log(self.edges)
        pos = (np.log(s) - u[0]) / (u[1] - u[0])
        n = np.clip(np.floor(pos).astype(int), 0, self.sizes.size - 1)
        w = np.clip(pos - n, 0.0, 1.0)
        F = cum[..., n] + w * x[..., n]
        F = np.where(pos < 0, 0.0, F)
        # sizes never grow: nothing lies above the largest initial size, although the top
        # class's log-uniform density reaches a little beyond it (its mean is that size)
        return np.where((pos >= self.sizes.size) | (s >= self.sizes[-1] * (1 - 1e-12)), total, F)

    def grading(self, size_edges=None) -> np.ndarray:
        """Volume fraction of each row in the bins of ``size_edges`` (default: the engine's
        bins, docs/output.md: bin 0 is (0, edge_0], bin k is (edge_k-1, edge_k]), ``(T, N_z, bins)``
        (``(T, N_c, N_z, bins)`` with [flow])."""
        edges = self.size_edges() if size_edges is None else np.asarray(size_edges, dtype=float)
        F = self.cdf(edges)
        return np.diff(np.concatenate([np.zeros(F.shape[:-1] + (1,)), F], axis=-1), axis=-1)

    def outflow_grading(self, size_edges=None) -> np.ndarray:
        """[flow]: the expected cells of each row that have left the last station by each time, in
        the bins of ``size_edges`` (default the engine's), ``(T, N_z, bins)``: the engine's
        ``outflow_grading`` (cumulative)."""
        if self.outflow is None:
            raise ValueError("outflow_grading: the scene has no [flow] table, so nothing flows out")
        return self._tally_grading(self.outflow, size_edges)

    def inflow_grading(self, size_edges=None) -> np.ndarray:
        """[flow]: the expected cells of each row that have entered the first station by each
        time, in the bins of ``size_edges`` (default the engine's), ``(T, N_z, bins)``: the
        engine's ``inflow_grading`` (cumulative)."""
        if self.inflow is None:
            raise ValueError("inflow_grading: the scene has no [flow] table, so nothing flows in")
        return self._tally_grading(self.inflow, size_edges)

    def _tally_grading(self, tally, size_edges):
        edges = self.size_edges() if size_edges is None else np.asarray(size_edges, dtype=float)
        F = self._below(tally, edges, tally.sum(axis=-1, keepdims=True))
        return np.diff(np.concatenate([np.zeros(F.shape[:-1] + (1,)), F], axis=-1), axis=-1)

    def size_edges(self) -> np.ndarray:
        """The engine's grading bins for this scene's largest initial size (with [flow], or the
        inflow's largest, as the engine's: flow/advection.hpp, inflow_largest)."""
        v, _, _ = _initial_values(self.scene)
        top = float(np.max(v))
        flow = self.scene.get("flow")
        if flow is not None:
            g = flow.get("inflow") or self.scene["initial"]
            top = max(top, 1.0 if g.get("kind", "powerlaw") == "powerlaw" else max(float(g["small"]), float(g["large"])))
        return engine_size_edges(top)

    def to_xarray(self):
        """An xarray Dataset: mean_size(time, z), phi(time, z, size_class), grading(time, z, size); with
        [flow] a station axis after time, and outflow_grading(time, z, size)."""
        import xarray as xr
        edges = self.size_edges()
        if self.station is not None:
            ds = xr.Dataset(
                {"mean_size": (("time", "station", "z"), self.mean_size),
                 "phi": (("time", "station", "z", "size_class"), self.phi),
                 "grading": (("time", "station", "z", "size"), self.grading(edges)),
                 "outflow_grading": (("time", "z", "size"), self.outflow_grading(edges))},
                coords={"time": self.t, "station": self.station, "z": self.z, "size": edges,
                        "size_class": self.sizes},
                attrs={"model": "continuum", "form": self.form, "scene": _core.scene_text(self.scene)})
            ds["grading"].attrs["meaning"] = "volume fraction of the row in each engine size bin"
            ds["outflow_grading"].attrs["meaning"] = ("expected cells of the row that have left the last "
                                                      "station by the time, in each engine size bin")
            return ds
        ds = xr.Dataset(
            {"mean_size": (("time", "z"), self.mean_size),
             "phi": (("time", "z", "size_class"), self.phi),
             "grading": (("time", "z", "size"), self.grading(edges))},
            coords={"time": self.t, "z": self.z, "size": edges, "size_class": self.sizes},
            attrs={"model": "continuum", "form": self.form, "scene": _core.scene_text(self.scene)})
        ds["grading"].attrs["meaning"] = "volume fraction of the row in each engine size bin"
        return ds

    def write(self, path) -> str:
        """Write the result in the engine's output layout (docs/output.md, docs/continuum.md); with
        [flow], a channel's layout (docs/flow.md, "Output"), its tallies in expected cells."""
        return write_result(self, path)
