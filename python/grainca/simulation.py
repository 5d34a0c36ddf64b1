"""The Python face of the engine."""

from __future__ import annotations

import math
import os
from typing import Callable, Dict, Mapping, Optional, Union

import numpy as np

from . import _core
from .scene import SceneLike, _plain, load_scene


# As the executable's --threads: more is surely a mistake (and 2**70 no C int).
MAX_THREADS = 4096
# As the scene's bounds (cpp/include/grainca/scene.hpp): time.end / time.dt at most 2^52
# steps (the step count, and so time = steps * dt, stays exact in a double), and a
# [cycles] count at most 2^32.
MAX_STEPS = 2**52
MAX_CYCLES = 2**32


def _check_threads(n) -> None:
    if isinstance(n, bool) or not isinstance(n, int) or not 1 <= n <= MAX_THREADS:
        raise ValueError(f"threads must be a whole number from 1 to {MAX_THREADS} (got {n!r})")


class Simulation:
    """A grainca simulation of one scene.

    Parameters
    ----------
    scene
        Path to a TOML scene file, or a dict of the same structure
        (docs/scenes.md). Validated on construction; a bad scene raises
        ``ValueError`` naming the key.
    lattice
        Optional initial grainsizes, an ``(N_z, N_x)`` array of finite sizes
        > 0. Overrides the scene's ``[initial]`` table (which may then be
        omitted).
    threads
        OpenMP threads, exactly. ``None``: all the CPUs this process may use
        while that is measured to be faster, and one thread while other
        programs hold the cores: the steps measure both as they run and take
        the faster (:attr:`threads_used` says which; docs/performance.md,
        "Threads"). The result does not depend on it, bit for bit. A lattice of
        fewer than 2^16 cells (``grainca._core.parallel_min_cells``) runs on
        one thread whatever is asked: there, waking the threads at every
        parallel loop costs more than sharing the loop saves.
    checkpoint
        Optional path of a grainca file (an output file or a checkpoint, see
        docs/output.md) to start from: its lattice, step and counters. Its scene
        must be ``scene`` up to ``time.end``; otherwise ``ValueError`` names the
        first key that differs. See also :meth:`from_checkpoint`.
    """

    def __init__(self, scene: SceneLike, lattice: Optional[np.ndarray] = None, threads: Optional[int] = None,
                 checkpoint: Optional[Union[str, "os.PathLike[str]"]] = None):
        if isinstance(scene, (str, os.PathLike)):
            scene = load_scene(scene)
        elif not isinstance(scene, Mapping):
            raise TypeError(f"scene must be a path or a dict, not {type(scene).__name__}")
        scene = _plain(scene)
        if lattice is not None:
            lattice = np.asarray(lattice, dtype=np.float64)
            scene = dict(scene)
            scene.setdefault("initial", {"kind": "array"})
        if threads is not None:
            _check_threads(threads)
        if checkpoint is not None:
            if lattice is not None:
                raise ValueError("give a lattice or a checkpoint, not both")
            self._start_from(scene, checkpoint, threads)
            return
        self._sim = _core.Simulation(scene, lattice, threads or 0)

    def _start_from(self, scene: Mapping, checkpoint, threads: Optional[int]) -> None:
        from . import io

        f = io.open(checkpoint)
        # The file's scene, as the file has it: one of grainca <= 0.2.0 may end between two steps.
        mine = _core.parse_scene(scene, stored=True)
        diff = io.scene_difference(mine, f.scene)
        if diff:
            raise ValueError(f"{f.path} is from another scene ({diff} differs)")
        lattice = f.lattice if mine["initial"]["kind"] == "array" else None
        self._sim = _core.Simulation(mine, lattice, threads or 0, stored=True)
        self._sim.restore(f.lattice, f.steps, f.cycles_done, f.totals)

    @classmethod
    def from_checkpoint(cls, path: Union[str, "os.PathLike[str]"], threads: Optional[int] = None) -> "Simulation":
        """A simulation that continues from a grainca file: an output file, a
        checkpoint, or the latest checkpoint of an unfinished run (``OUT.h5``
        whose ``OUT.h5.run/`` is still there). Running it on gives, bit for bit,
        what the uninterrupted run gives."""
        from . import io

        return cls(io.open(path).scene, threads=threads, checkpoint=path)

    # -- state ---------------------------------------------------------------
    @property
    def lattice(self) -> np.ndarray:
        """The grainsizes, ``(N_z, N_x)`` float64: a read-only live view (no copy).

        It shows the state as it is now and changes as the simulation runs;
        take ``.copy()`` to keep a snapshot.
        """
        return self._sim.lattice

    @property
    def time(self) -> float:
        """Model time, ``steps * dt``."""
        return self._sim.time

    @property
    def steps(self) -> int:
        return self._sim.steps

    @property
    def cycles_done(self) -> int:
        """Completed cycles of crushing (scenes with ``[cycles]``)."""
        return self._sim.cycles_done

    @property
    def counters(self) -> Dict[str, int]:
        """Every event counter so far, by name: the rules' counters (``grainca.io.COUNTERS``).
        Each is also a property: ``crushes``, ``segregation_swaps``, ``mixing_swaps``, and
        ``segregation_substeps`` (one per step with segregation on, more for a step whose
        largest pair ``c`` exceeded ``segregation.c_max``; docs/model.md)."""
        return self._sim.counters

    @property
    def last_step_counts(self) -> Dict[str, int]:
        """What the last step added to every counter, by name (all 0 before the first step,
        and after ``from_checkpoint``): ``last_step_counts["segregation_substeps"]`` is that
        step's segregation sub-steps ``k`` (1 when it was not split, 0 with segregation off;
        per band, ``segregation.substep_k = "band"``, the largest ``k`` of its pairs of rows)."""
        return self._sim.last_step_counts

    @property
    def segregation_pair_substeps(self) -> np.ndarray:
        """The sub-steps ``k_P`` each pair of rows took in the last step, by its lower row
        (``N_z - 1`` values; docs/model.md, "Sub-steps"): its own with ``segregation.substep_k
        = "band"``, the step's one ``k`` for all with ``"lattice"``; all 1 in the strict mode
        and before the first step; empty without segregation."""
        return self._sim.segregation_pair_substeps

    @property
    def threads(self) -> int:
        return self._sim.threads

    @threads.setter
    def threads(self, n: int) -> None:
        _check_threads(n)
        self._sim.threads = n

    @property
    def threads_used(self) -> int:
        """The threads the next step runs on: :attr:`threads`, or one for a lattice of
        fewer than ``grainca._core.parallel_min_cells`` cells; with ``threads=None``,
        what the run has measured to be faster so far (it may change as it runs)."""
        return self._sim.threads_used

    @property
    def scene(self) -> dict:
        """The scene in canonical form (every default filled in)."""
        return self._sim.scene

    @property
    def scene_text(self) -> str:
        """The canonical scene as TOML text."""
        return self._sim.scene_text

    def row_mean(self) -> np.ndarray:
        """Mean grainsize of each row, ``(N_z,)``."""
        return self._sim.row_mean()

    def absorbing(self) -> bool:
        """True when only comminution acts and no cell can break any more."""
        return self._sim.absorbing()

    def active_cells(self) -> int:
        """Cells that could break now (eligible, in a row with shear)."""
        return self._sim.active_cells()

    # -- running -------------------------------------------------------------
    def step(self) -> bool:
        """One step; False (and nothing changes) at an absorbing state."""
        return self._sim.step()

    def run(self, steps: Optional[int] = None, until: Optional[float] = None, cycles: Optional[int] = None,
            progress: Union[None, bool, Callable[[int, float], None]] = None) -> "Simulation":
        """Run the simulation.

        With ``steps``, take that many steps; with ``until``, run to model time
        ``until``; with ``cycles``, run that many cycles of crushing; with none,
        run the scene to its end (``time.end``, or all its cycles). A run stops
        early at an absorbing state. ``progress(steps, time)`` is called about
        five times a second; ``progress=True`` draws a tqdm bar of the steps
        instead. Ctrl-C stops the run between steps and raises
        ``KeyboardInterrupt``; the simulation stays usable.
        """
        given = [x is not None for x in (steps, until, cycles)]
        if sum(given) > 1:
            raise ValueError("give at most one of steps, until and cycles")
        self._check_run(steps, until, cycles)
        if progress is True:
            return self._run_with_bar(steps, until, cycles)
        if progress is False:
            progress = None
        if steps is not None:
            self._sim.run_to_step(self.steps + int(steps), progress)
        elif until is not None:
            self._sim.run_to_step(max(self.steps, self._sim.step_at(float(until))), progress)
        elif cycles is not None:
            self._sim.run_cycles(int(cycles), progress)
        else:
            sc = self.scene
            if "cycles" in sc:
                self._sim.run_cycles(sc["cycles"]["count"], progress)
            else:
                self._sim.run_to_step(self._sim.step_at(sc["time"]["end"]), progress)
        return self

    def _check_run(self, steps, until, cycles) -> None:
        """ValueError naming the argument and its bound, before the engine sees it."""
        if steps is not None:
            if isinstance(steps, bool) or not isinstance(steps, (int, np.integer)) or steps < 0:
                raise ValueError(f"steps must be a non-negative integer (got {steps!r})")
            if self.steps + int(steps) > MAX_STEPS:
                raise ValueError(f"steps = {steps} would run to step {self.steps + int(steps)}, beyond the bound of "
                                 f"2^52 steps (as time.end / time.dt)")
        if until is not None:
            if isinstance(until, bool) or not isinstance(until, (int, float, np.integer, np.floating)) or \
                    not math.isfinite(until) or until < 0:
                raise ValueError(f"until must be a finite time >= 0 (got {until!r})")
            dt = self.scene["time"]["dt"]
            if float(until) / dt > MAX_STEPS:
                raise ValueError(f"until = {until!r} is beyond the bound of 2^52 steps of time.dt = {dt!r} "
                                 f"(as time.end / time.dt)")
        if cycles is not None:
            if isinstance(cycles, bool) or not isinstance(cycles, (int, np.integer)) or not 0 <= cycles <= MAX_CYCLES:
                raise ValueError(f"cycles must be an integer from 0 to 2^32 (as [cycles] count; got {cycles!r})")

    def _run_with_bar(self, steps, until, cycles) -> "Simulation":
        from ._progress import Bar

        sc = self.scene
        if steps is not None:
            total = self.steps + int(steps)
        elif until is not None:
            total = max(self.steps, self._sim.step_at(float(until))) if math.isfinite(until) else None
        elif cycles is None and "cycles" not in sc:
            total = self._sim.step_at(sc["time"]["end"])
        else:
            total = None  # cycles: their steps are not known ahead
        with Bar(total, "step", initial=self.steps, enabled=True) as bar:
            self.run(steps=steps, until=until, cycles=cycles, progress=lambda n, t: bar.to(n, f"t = {t:.4g}"))
            bar.to(self.steps)
        return self

    def _repr_html_(self) -> str:
        """A summary table for notebooks."""
        from . import io
        from ._html import table

        sc = self.scene
        rules = [r for r in (*_core.rules, "cycles") if r in sc] or ["none"]
        m = self.row_mean()
        rows = [("scene", sc.get("description") or ""),
                ("lattice", f"{sc['lattice']['nz']} &times; {sc['lattice']['nx']} (z &times; x), "
                            f"seed {sc['lattice']['seed']}", True),
                ("rules", ", ".join(rules)),
                ("steps", str(self.steps)),
                ("time", f"{self.time:g}" + (f" of {sc['time']['end']:g}" if sc["time"].get("end") is not None else "")),
                ("events", io.events(self.counters)),
                ("row mean size", f"bottom {m[0]:.4g}, top {m[-1]:.4g}"),
                ("threads", str(self.threads))]
        return table("grainca.Simulation", rows)

    def __repr__(self) -> str:
        sc = self.scene
        rules = [r for r in _core.rules if r in sc]
        return (f"<grainca.Simulation {sc['lattice']['nz']}x{sc['lattice']['nx']} "
                f"rules={'+'.join(rules) or 'none'} t={self.time:g} steps={self.steps}>")


def _counter_property(counter: dict) -> property:
    name = counter["name"]

    def get(self) -> int:
        return self._sim.counters[name]

    get.__name__ = name
    get.__doc__ = counter["long_name"][:1].upper() + counter["long_name"][1:] + "."
    return property(get)


# One property per counter of the rule registry: sim.crushes, sim.segregation_swaps, ...
for _c in _core.counters:
    setattr(Simulation, _c["name"], _counter_property(_c))
del _c
