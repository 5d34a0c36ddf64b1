"""The paper's equivalent continuum model, solved for any scene it can express.

    grainca.continuum.solve(scene, times, form="ca" | "paper", ...)

State: ``phi[i, k]``, the volume fraction of row ``i`` held by size class ``k``
(``sum_k phi[i, k] = 1``: a row is ``N_x`` cells of equal volume, and so is a row of the
continuum). Every mechanism is an exchange of volume between two rows (segregation.py,
mixing.py) or between two classes of one row (comminution.py), so every row keeps its
volume to rounding, whatever the step. Each splitting step advances comminution, then
segregation, then mixing, each by the whole step.

Touches the compiled engine (``_core``) through grainca.scene only: validating the scene
and asking which of its rules are on. The mechanisms, classes and result are numpy.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Mapping, Optional, Sequence

import numpy as np

from ..scene import rules_on, validate_scene
from .advection import AdvectionSteps, FlowSchedule, inflow_sizes, inflow_state, powerlaw_inflow_floor
from .classes import _Classes, _initial_values, initial_state, size_classes
from .comminution import ComminutionSteps, _Comminution
from .mixing import MixingSteps
from .result import ContinuumResult
from .scope import _why_not
from .segregation import SegregationSteps, _Segregation

__all__ = ["solve", "FORMS"]

FORMS = ("ca", "paper")
#: bounds of solve's arguments: beyond them a solve would not end in any reasonable time
#: (each splitting step or sub-step costs at least tens of microseconds)
MAX_STEPS = 10**7          #: splitting steps, and sub-steps of each rule, over the whole solve
MAX_QUAD = 256             #: sub-points per class of the eligibility integral
MAX_NZ = 2**31             #: rows (the scene's bound on lattice.nz)


def solve(scene, times: Sequence[float], form: str = "ca", *, nz: Optional[int] = None,
          classes_per_decade: Optional[float] = None, s_floor: float = 1e-20, dt: Optional[float] = None,
          cfl: float = 0.5, quad: int = 4) -> ContinuumResult:
    """Solve the continuum model of ``scene`` and return the state at ``times``.

    ``scene``: a path or dict (validated as ``grainca.Simulation`` would); ``times``: increasing
    times >= 0. ``form``: ``"ca"`` (the mean field of the CA's own rules, with the scene's
    rate conversion) or ``"paper"`` (the paper's equation as written). Resolution: ``nz`` rows
    (default the scene's ``N_z``), ``classes_per_decade`` log-spaced size classes (default 10)
    down to ``s_floor`` times the largest initial size when comminution is on (without it the
    distinct initial sizes are the classes, binned on the same log grid, default 40 per decade,
    when there are more than 64), ``dt`` the splitting step (default: ``0.05 / (k_b max|gdot|)`` with comminution,
    ``dz^2/D`` with mixing, else the gap to the next time), ``cfl`` the fraction of the largest
    explicit segregation step (every Euler stage positive at ``cfl <= 1``), ``quad``
    sub-points per class in the eligibility integral. The rules solved are those the engine
    switches on (``grainca.scene.rules_on``). Raises ``ValueError`` for what the
    continuum cannot express (``[cycles]``, neighbour means, array starts; see ``expressible``),
    and for an argument beyond its bound, before any work (``nz`` 1..2^31, ``quad`` 1..256,
    ``0 < s_floor < 1``, at most MAX_CLASSES classes and MAX_STEPS splitting steps or
    sub-steps, the result within the memory available), naming it.
    """
    sc = validate_scene(scene)
    if form not in FORMS:
        raise ValueError(f"form = {form!r} must be one of {FORMS}")
    on = rules_on(sc)
    why = _why_not(sc, on)
    if why:
        raise ValueError(f"the continuum cannot express this scene: {why}")
    times = _times(times)
    opts = _Options.checked(on["comminution"], classes_per_decade, cfl, dt, s_floor, quad)
    nz = sc["lattice"]["nz"] if nz is None else _whole("nz", nz, 1, MAX_NZ)
    _check_memory(8 * nz * (times.size + 16))   # at least one class: before any row is made
    grid = _Grid.of(sc, nz)

    values, weights, layered_at = _initial_values(sc)
    if "flow" in sc:
        return _solve_flow(sc, form, on, times, opts, grid, values, weights, layered_at)
    cl = size_classes(values, on["comminution"], opts.s_floor, opts.classes_per_decade)
    # the result holds every class of every row at every time, and the steps a few copies of a state
    _check_memory(8 * cl.sizes.size * grid.nz * (times.size + 16))
    phi = initial_state(values, weights, layered_at, cl, grid.nz)

    model = _Model.of(sc, form, on, grid, cl, opts.quad)
    dt_split = model.split_step(opts.dt, grid)
    model.check_step_counts(float(times[-1]), dt_split, opts)
    steps = model.steppers(grid, opts.cfl)
    out, split_steps = _march(phi, times, dt_split, steps)

    seg = next((s for s in steps if isinstance(s, SegregationSteps)), None)
    info = {"split_steps": split_steps, "segregation_substeps": seg.substeps if seg else 0,
            "retries": seg.retries if seg else 0, "dt_split": dt_split, "classes": int(cl.sizes.size),
            "nz": grid.nz, "limit": model.limit(opts.dt)}
    return ContinuumResult(t=times, z=grid.z, mean_size=out @ cl.sizes, phi=out, sizes=cl.sizes, edges=cl.edges,
                           scene=sc, form=form, info=info)


def _solve_flow(sc, form, on, times, opts, grid, values, weights, layered_at) -> ContinuumResult:
    """A scene with [flow] (docs/continuum.md, section 14): N_c stations, each the closed
    column's state; every splitting step advances each station by the closed column's
    mechanisms, then applies the advection of each engine step it spans, with the CA's own
    schedule q_i(n) (advection.py)."""
    nc = int(sc["flow"]["stations"])
    dt_scene = float(sc["time"]["dt"])
    k = _steps_per_split(opts.dt, dt_scene)
    ends = _engine_steps(times, dt_scene)
    if ends[-1] > MAX_STEPS:
        raise ValueError(f"t = {times[-1]:g} is {ends[-1]:.3g} steps of time.dt = {dt_scene:g}, more than "
                         f"{MAX_STEPS:.0e}: a flow scene advects at every step of the engine")
    _check_memory(8 * nc * grid.nz * (times.size + 16))
    schedule = FlowSchedule(sc, grid.nz)
    extra = inflow_sizes(sc)
    grid_values = np.concatenate([values, [1.0] if extra is None else extra])
    cl = size_classes(grid_values, on["comminution"], opts.s_floor, opts.classes_per_decade,
                      continuous_below=powerlaw_inflow_floor(sc))
    K = cl.sizes.size
    # every class of every row of every station at every time, the outflow's at every time
    _check_memory(8 * K * grid.nz * ((nc + 1) * times.size + 16 * nc))
    start = initial_state(values, weights, layered_at, cl, grid.nz)
    # one array per station, each as the mechanisms return it (their memory order decides the
    # order of numpy's sums), so a station that nothing enters is the closed column bit for bit
    phi = [start.copy() for _ in range(nc)]
    advection = AdvectionSteps(schedule, inflow_state(sc, cl, grid.nz))

    model = _Model.of(sc, form, on, grid, cl, opts.quad)
    model.check_step_counts(float(times[-1]), k * dt_scene, opts)
    steps = model.steppers(grid, opts.cfl)
    out = np.empty((times.size, nc) + start.shape)
    outflow = np.empty((times.size, grid.nz, K))
    inflow = np.empty((times.size, grid.nz, K))
    n = split_steps = 0
    for r, end in enumerate(ends):
        while n < end:
            span = min(k, end - n)
            for c in range(nc):
                for mechanism in steps:
                    phi[c] = mechanism.advance(phi[c], span * dt_scene)
            for j in range(span):
                phi = advection.advance(phi, n + j)
            n += span
            split_steps += 1
        out[r], outflow[r], inflow[r] = phi, advection.outflow, advection.inflow

    seg = next((s for s in steps if isinstance(s, SegregationSteps)), None)
    info = {"split_steps": split_steps, "segregation_substeps": seg.substeps if seg else 0,
            "retries": seg.retries if seg else 0, "dt_split": k * dt_scene, "classes": int(K),
            "nz": grid.nz, "limit": "given" if opts.dt is not None else "the engine's step (advection)",
            "stations": nc, "engine_steps": int(ends[-1])}
    station = (np.arange(nc) + 0.5) * float(sc["flow"]["dx"])
    return ContinuumResult(t=times, z=grid.z, mean_size=out @ cl.sizes, phi=out, sizes=cl.sizes, edges=cl.edges,
                           scene=sc, form=form, info=info, station=station, outflow=outflow, inflow=inflow)


def _steps_per_split(dt: Optional[float], dt_scene: float) -> int:
    """Engine steps per splitting step of a flow scene: 1 by default; a given ``dt`` must be
    a whole number of them (advection moves the CA's cells of each engine step)."""
    if dt is None:
        return 1
    k = int(round(dt / dt_scene))
    if k < 1 or abs(k * dt_scene - dt) > 1e-9 * dt:
        raise ValueError(f"dt = {dt:g} must be a whole number of the scene's time.dt = {dt_scene:g} in a flow "
                         "scene: its advection is the engine's, step by step")
    return k


def _engine_steps(times: np.ndarray, dt_scene: float) -> np.ndarray:
    """Each time as a whole number of engine steps (a flow scene's state exists at steps only)."""
    n = np.rint(times / dt_scene).astype(np.int64)
    bad = np.abs(n * dt_scene - times) > 1e-9 * np.maximum(1.0, times)
    if bad.any():
        t = times[np.argmax(bad)]
        raise ValueError(f"times: t = {t:g} is not a whole number of steps of time.dt = {dt_scene:g} (a flow "
                         "scene advects the engine's cells step by step)")
    return n


def _march(phi: np.ndarray, times: np.ndarray, dt_split: float, steps) -> tuple:
    """Operator splitting to each requested time: every step advances each mechanism in turn by
    the whole step (the last step before a time ends on it). Returns (states, steps taken)."""
    out = np.empty((times.size,) + phi.shape)
    t = 0.0
    n_steps = 0
    for n, T in enumerate(times):
        while T - t > 1e-12 * max(1.0, T):
            span = min(dt_split, T - t)
            for mechanism in steps:
                phi = mechanism.advance(phi, span)
            t += span
            n_steps += 1
        out[n] = phi
    return out, n_steps


# --------------------------------------------------------------------------- #
# The arguments
# --------------------------------------------------------------------------- #

def _real(name: str, v) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float, np.integer, np.floating)):
        raise ValueError(f"{name} = {v!r} must be a real number")
    return float(v)


def _whole(name: str, v, lo: int, hi: int) -> int:
    if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or not lo <= v <= hi:
        raise ValueError(f"{name} = {v!r} must be a whole number from {lo} to {hi}")
    return int(v)


def _times(times) -> np.ndarray:
    if np.iscomplexobj(times):
        raise ValueError("times must be real numbers (got complex ones)")
    try:
        times = np.asarray(times, dtype=float).ravel()
    except (TypeError, ValueError):
        raise ValueError("times must be a sequence of numbers") from None
    if times.size == 0 or not np.all(np.isfinite(times)) or np.any(times < 0) or np.any(np.diff(times) < 0):
        raise ValueError("times must be a non-empty sequence of finite, non-decreasing times >= 0")
    return times


@dataclass(frozen=True)
class _Options:
    """solve's resolution arguments, each checked against its bound."""
    classes_per_decade: float
    cfl: float
    dt: Optional[float]
    s_floor: float
    quad: int

    @classmethod
    def checked(cls, comminution: bool, classes_per_decade, cfl, dt, s_floor, quad) -> "_Options":
        if classes_per_decade is None:
            # comminution: 10 per decade over ~20 decades; without it a few decades at most
            classes_per_decade = 10.0 if comminution else 40.0
        classes_per_decade = _real("classes_per_decade", classes_per_decade)
        if not (classes_per_decade > 0 and math.isfinite(classes_per_decade)):
            raise ValueError(f"classes_per_decade = {classes_per_decade} must be finite and > 0")
        cfl = _real("cfl", cfl)
        if not (0 < cfl <= 1):
            raise ValueError(f"cfl = {cfl} must lie in (0, 1] (above 1 an explicit stage can make phi negative)")
        if dt is not None:
            dt = _real("dt", dt)
            if not (dt > 0 and math.isfinite(dt)):
                raise ValueError(f"dt = {dt} must be finite and > 0")
        s_floor = _real("s_floor", s_floor)
        if not 0 < s_floor < 1:
            raise ValueError(f"s_floor = {s_floor} must lie in (0, 1): the smallest class's lower edge, as a "
                             "fraction of the largest initial size")
        return cls(classes_per_decade, cfl, dt, s_floor, _whole("quad", quad, 1, MAX_QUAD))


def _check_memory(nbytes: float) -> None:
    from ..io import _available_memory

    free = _available_memory()
    if free is not None and nbytes > free:
        raise ValueError(f"times, nz and the size classes need {nbytes / 2**30:.3g} GiB for the result, more than the "
                         f"{free / 2**30:.3g} GiB of memory available (fewer times, rows or classes_per_decade)")


# --------------------------------------------------------------------------- #
# The grid and the mechanisms on it
# --------------------------------------------------------------------------- #

def _shear(profile, z, nz_scene, nz):
    if isinstance(profile, str):
        if profile == "simple":
            return np.ones_like(z)
        return np.sqrt(np.clip(1.0 - z, 0.0, None))
    g = np.abs(np.asarray(profile, dtype=float))
    if nz != nz_scene:
        raise ValueError(f"nz = {nz}: a shear profile given as {nz_scene} numbers is defined on the scene's "
                         f"{nz_scene} rows only (solve with nz = {nz_scene})")
    return g


@dataclass(frozen=True)
class _Grid:
    """The solve's rows: ``nz`` of height ``dz`` (the scene's ``nz_scene`` unless asked), their
    centres ``z``, and ``|gdot|`` at the centres (``g``) and at the interior faces (``g_face``)."""
    nz: int
    nz_scene: int
    dz: float
    z: np.ndarray
    g: np.ndarray
    g_face: np.ndarray

    @classmethod
    def of(cls, sc: Mapping[str, Any], nz: int) -> "_Grid":
        nz_scene = sc["lattice"]["nz"]
        dz = 1.0 / nz
        z = (np.arange(nz) + 0.5) * dz
        prof = sc["shear"]["profile"]
        g = _shear(prof, z, nz_scene, nz)
        if isinstance(prof, str):
            g_face = _shear(prof, np.arange(1, nz) * dz, nz_scene, nz) if nz > 1 else np.zeros(0)
        else:
            g_face = 0.5 * (g[:-1] + g[1:])
        return cls(nz, nz_scene, dz, z, g, g_face)


@dataclass(frozen=True)
class _Model:
    """The mechanisms of a scene on the solve's grid, their rates converted as the form and
    the scene's ``rates.conversion`` say (docs/continuum.md, section 9)."""
    segregation: Optional[_Segregation]
    comminution: Optional[_Comminution]
    D: float

    @classmethod
    def of(cls, sc: Mapping[str, Any], form: str, on: Mapping[str, bool], grid: _Grid, cl: _Classes,
           quad: int) -> "_Model":
        literal = sc["rates"]["conversion"] == "literal" and form == "ca"
        dt_scene = sc["time"]["dt"]
        seg = None
        if on["segregation"] and grid.nz > 1:
            seg = _Segregation(cl.sizes, grid.g, grid.g_face, sc["segregation"]["k_s"], grid.dz, form,
                               own_means=literal, literal_dt=dt_scene if literal else None,
                               dz_ratio=grid.dz * grid.nz_scene)
        com = None
        if on["comminution"]:
            b = sc["comminution"]["k_b"] * grid.g
            if literal:
                if np.any(b * dt_scene >= 1):
                    raise ValueError("comminution: k_b |gdot| time.dt >= 1 with the literal conversion")
                b = -np.log1p(-b * dt_scene) / dt_scene
            com = _Comminution(cl, b, sc["comminution"]["beta"], quad=quad)
        D = sc["mixing"]["D"] if on["mixing"] else 0.0
        if literal and D > 0:
            lam_scene = D * dt_scene * grid.nz_scene ** 2
            if lam_scene >= 1:
                raise ValueError("mixing: D time.dt / dz^2 >= 1 with the literal conversion")
            D = D / (1.0 - lam_scene)
        return cls(seg, com, D)

    def split_step(self, dt: Optional[float], grid: _Grid) -> float:
        """The splitting step: ``dt`` if given, else the largest the mechanisms allow."""
        if dt is not None:
            return float(dt)
        limits = []
        if self.comminution is not None:
            limits.append(0.05 / max(1e-300, float(np.max(self.comminution.b))))
        if self.D > 0 and grid.nz > 1:
            limits.append(grid.dz * grid.dz / self.D)
        return min(limits) if limits else math.inf

    def limit(self, dt: Optional[float]) -> str:
        """What set the splitting step (the result's ``info["limit"]``)."""
        return ("comminution (k_b dt = 0.05)" if dt is None and self.comminution is not None else
                "mixing (D dt/dz^2 = 1)" if dt is None and self.D > 0 else
                "given" if dt is not None else "segregation CFL only")

    def check_step_counts(self, end: float, dt_split: float, opts: _Options) -> None:
        """The splitting steps, and comminution's explicit sub-steps, to the last time: at most MAX_STEPS."""
        if end / dt_split > MAX_STEPS:
            raise ValueError(f"dt = {dt_split:g}{' (the default, from the scene)' if opts.dt is None else ''} takes "
                             f"{end / dt_split:.3g} splitting steps to t = {end:g}, more than {MAX_STEPS:.0e}: "
                             f"dt must be at least {end / MAX_STEPS:.3g}")
        com, cfl = self.comminution, opts.cfl
        if com is not None and end * float(np.max(com.b)) / cfl > MAX_STEPS:
            raise ValueError(f"comminution: k_b |gdot| = {float(np.max(com.b)):.3g} takes "
                             f"{end * float(np.max(com.b)) / cfl:.3g} explicit sub-steps to t = {end:g} at "
                             f"cfl = {cfl:g}, more than {MAX_STEPS:.0e}")

    def steppers(self, grid: _Grid, cfl: float) -> list:
        """Each mechanism's advance over a span, in the splitting order."""
        steps = []
        if self.comminution is not None:
            steps.append(ComminutionSteps(self.comminution, cfl))
        if self.segregation is not None:
            steps.append(SegregationSteps(self.segregation, cfl, MAX_STEPS))
        if self.D > 0 and grid.nz > 1:
            steps.append(MixingSteps(self.D, grid.dz))
        return steps
