"""Advection between stations ([flow], docs/flow.md): the CA's own schedule and its mean field.

Pure numpy: nothing here touches the compiled engine (the scene arrives validated).

The CA moves ``m_i(n) = C_i(n + 1) - C_i(n)`` cells of row ``i`` across every station
boundary in step ``n``, with ``C_i(n) = n floor(r_i) + floor(n frac(r_i))`` and
``r_i = N_x u_i dt / dx`` (cpp/include/grainca/flow/advection.hpp), and the leaving cells
are a uniform sample of their station's row. So the expectation of any quantity the grains
carry obeys, per row and size class, exactly

    phi_c(n + 1) = (1 - q_i(n)) phi_c(n) + q_i(n) phi_{c-1}(n),     q_i(n) = m_i(n) / N_x,

with ``phi_{-1}`` the inflow's grading: a first-order upwind scheme on the stations whose
Courant number is the CA's own ``q_i(n)``. What leaves the last station is the outflow.
"""

from __future__ import annotations

from typing import Any, Mapping, Optional

import numpy as np

from .classes import _Classes, _place, _round_half_away, initial_state

__all__ = ["flow_velocity", "FlowSchedule", "AdvectionSteps"]


def _abs_shear(sc: Mapping[str, Any], nz: int) -> np.ndarray:
    """|gdot| of ``nz`` rows at their centres, computed as the engine's shear_rate does
    (params.hpp: ``sqrt(1 - (i + 1/2) / nz)`` for "inclined"), so the velocity is its bits."""
    prof = sc["shear"]["profile"]
    if prof == "simple":
        return np.ones(nz)
    if isinstance(prof, str):
        return np.sqrt(1.0 - (np.arange(nz) + 0.5) / nz)
    if nz != sc["lattice"]["nz"]:
        raise ValueError(f"nz = {nz}: a shear profile given as {sc['lattice']['nz']} numbers is defined on the "
                         f"scene's {sc['lattice']['nz']} rows only (solve with nz = {sc['lattice']['nz']})")
    return np.abs(np.asarray(prof, dtype=float))


def flow_velocity(sc: Mapping[str, Any], nz: Optional[int] = None) -> np.ndarray:
    """u_i of ``nz`` rows (default the scene's) as the engine's flow_velocity computes it:
    "shear" the integral of |gdot| from the base to the row centre,
    ``u_i = dz (|gdot_0| + ... + |gdot_{i-1}| + |gdot_i| / 2)``, summed in that order; a
    number plug flow; an array row by row (the scene's rows only)."""
    nz = sc["lattice"]["nz"] if nz is None else nz
    v = sc["flow"].get("velocity", "shear")
    if isinstance(v, str):
        g = _abs_shear(sc, nz)
        dz = 1.0 / nz
        u = np.empty(nz)
        below = 0.0
        for i in range(nz):
            u[i] = dz * (below + 0.5 * g[i])
            below += g[i]
        return u
    if isinstance(v, (int, float)):
        return np.full(nz, float(v))
    if nz != sc["lattice"]["nz"]:
        raise ValueError(f"nz = {nz}: flow.velocity given as {sc['lattice']['nz']} numbers is defined on the "
                         f"scene's {sc['lattice']['nz']} rows only (solve with nz = {sc['lattice']['nz']})")
    return np.asarray(v, dtype=float)


class FlowSchedule:
    """The cells of each row crossing every station boundary: ``r_i = min(N_x u_i dt / dx, N_x)``
    cells a step, ``C_i(n) = n floor(r_i) + floor(n frac(r_i))`` by the start of step ``n``
    (the engine's FlowSchedule, in the same floating-point operations)."""

    def __init__(self, sc: Mapping[str, Any], nz: Optional[int] = None):
        nx = float(sc["lattice"]["nx"])
        dt, dx = float(sc["time"]["dt"]), float(sc["flow"]["dx"])
        u = flow_velocity(sc, nz)
        r = np.minimum(nx * u * dt / dx, nx)
        self.nx = nx
        self.whole = np.floor(r)
        self.frac = r - self.whole

    def crossed_by(self, n: int) -> np.ndarray:
        x = float(n)
        return (x * self.whole).astype(np.int64) + np.floor(x * self.frac).astype(np.int64)

    def moving(self, n: int) -> np.ndarray:
        """m_i(n): the cells of each row crossing each boundary in step n."""
        return self.crossed_by(n + 1) - self.crossed_by(n)

    def q(self, n: int) -> np.ndarray:
        """q_i(n) = m_i(n) / N_x: the chance of a cell of row i to leave its station in step n."""
        return self.moving(n) / self.nx


def inflow_sizes(sc: Mapping[str, Any]) -> Optional[np.ndarray]:
    """The sizes of the inflow's grading ([flow.inflow], or [initial]'s without it) that a
    class grid must hold; None for a powerlaw inflow, continuous on (0, 1] (the grid must
    then be logarithmic, down to ``powerlaw_inflow_floor``)."""
    g = sc["flow"].get("inflow") or sc["initial"]
    if g["kind"] == "powerlaw":
        return None
    return np.array([g["small"], g["large"]], dtype=float)


def inflow_state(sc: Mapping[str, Any], cl: _Classes, nz: int) -> np.ndarray:
    """phi_{-1}[i, k]: the expected grading of the grains entering station 0's row ``i``.

    bidisperse: each grain small with probability ``fraction_small`` (drawn, not rounded);
    layered: rows ``i < round(fraction_small N_z)`` small, the others large (on ``nz`` rows
    other than the scene's, each row the cell average of that step); powerlaw: the
    continuous ``F(s) = s^(3 - alpha)`` on (0, 1], each log class receiving its exact volume
    at its exact mean size (placed between neighbouring classes so that both are kept).
    """
    g = sc["flow"].get("inflow") or sc["initial"]
    if g["kind"] == "powerlaw":
        if cl.edges is None:
            raise ValueError("a powerlaw inflow needs logarithmic size classes")   # solve makes them
        a = 3.0 - float(g["alpha"])
        e = np.minimum(cl.edges, 1.0)
        e[0] = 0.0                       # the bottom class also takes what lies below the grid
        F = e ** a
        w = np.diff(F)
        moment = a / (a + 1.0) * np.diff(e ** (a + 1.0))
        keep = w > 0
        row = _place(moment[keep] / w[keep], w[keep], cl)
        return np.tile(row, (nz, 1))
    values = np.array([g["small"], g["large"]], dtype=float)
    fs = float(g["fraction_small"])
    if g["kind"] == "bidisperse":
        return initial_state(values, np.array([fs, 1.0 - fs]), None, cl, nz)
    nz_scene = sc["lattice"]["nz"]
    return initial_state(values, np.array([fs, 1.0 - fs]), _round_half_away(fs * nz_scene) / nz_scene, cl, nz)


def powerlaw_inflow_floor(sc: Mapping[str, Any], volume: float = 1e-12) -> Optional[float]:
    """The size below which a powerlaw inflow holds ``volume`` (the bottom of a log grid
    that must hold it without comminution), or None for an inflow of point sizes."""
    g = sc["flow"].get("inflow") or sc["initial"]
    if g["kind"] != "powerlaw":
        return None
    return volume ** (1.0 / (3.0 - float(g["alpha"])))


class AdvectionSteps:
    """One step of advection across all stations at once: per row and class
    ``phi_c <- (1 - q) phi_c + q phi_{c-1}``, ``phi_{-1}`` the inflow; what leaves the last
    station is added to ``outflow`` (and what enters station 0 to ``inflow``) in expected cells,
    ``m_i(n)`` times the volume fraction, per row and class (cumulative, as the engine's tallies)."""

    def __init__(self, schedule: FlowSchedule, phi_in: np.ndarray):
        self.schedule, self.phi_in = schedule, phi_in
        nz, K = phi_in.shape
        self.outflow = np.zeros((nz, K))
        self.inflow = np.zeros((nz, K))

    def advance(self, phi: list, n: int) -> list:
        """The stations' states (a list of (nz, K) arrays, station 0 first) after step ``n``'s
        advection, all at once: each station's new state from the old states only."""
        m = self.schedule.moving(n)
        if not m.any():
            return phi
        q = (m / self.schedule.nx)[:, None]
        mc = m.astype(float)[:, None]
        self.outflow += mc * phi[-1]
        self.inflow += mc * self.phi_in
        before = [self.phi_in] + phi[:-1]
        return [(1.0 - q) * p + q * b for p, b in zip(phi, before)]
