"""What a fit is asked, checked before any model runs: the :class:`Problem`.

Each check raises ValueError naming the argument and what is wrong with it. The order of
the checks is the order :func:`grainca.fit` runs them in, so that of several mistakes the
first is named.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Dict, List, Mapping, Optional

import numpy as np

from ..scene import rules_on, validate_scene
from .observation import Observation
from .parameters import Param, with_value


@dataclass
class Problem:
    """A checked fit: the base scene, the observations, the coefficients and the options."""
    base: dict
    obs: Observation
    plist: List[Param]
    weights: Dict[str, np.ndarray]
    use_mean: bool
    use_grading: bool
    seeds: List[int]
    check_seeds: List[int]          #: the CA runs of the continuum's check
    x0: List[float]                 #: the start, in the unit coordinate
    bootstrap: int
    scan: int
    budget: int                     #: model runs of each local optimisation (CA: of each pass)
    jacobian_step: Optional[float]  #: None: the model's default
    threads: Optional[int]
    t_start: float                  #: time.perf_counter() when the fit began
    workers: int = 1                #: independent CA runs at once (fitting/parallel.py)


def base_scene(scene) -> dict:
    """The validated base scene; a scene with [cycles] is refused (no time axis)."""
    base = validate_scene(scene)
    if "cycles" in base:
        raise ValueError("scene: a scene with [cycles] has no time axis to fit along; fit a plain comminution "
                         "scene with time.end")
    return base


def check_model_and_times(model: str, obs: Observation, base: dict) -> None:
    if model not in ("auto", "ca", "continuum"):
        raise ValueError(f"model must be 'auto', 'ca' or 'continuum', not {model!r}")
    end = float(base["time"]["end"])
    for name, t in (("time", obs.time), ("grading_time", obs.grading_time)):
        if t is not None and t[-1] > end * (1 + 1e-9):
            raise ValueError(f"{obs.source}: {name} = {t[-1]:g} is past the scene's end, time.end = {end:g}")


def comminution_on(base: dict) -> bool:
    """Whether the base scene's comminution rule is on: the engine's own answer
    (grainca.scene.rules_on), the one place fitting asks which rules are on."""
    return rules_on(base)["comminution"]


def blocks_used(obs: Observation, use, base: dict, plist) -> tuple:
    """(fit the row means, fit the gradings): ``use``, or by default the row means if given and the
    gradings if given and comminution is on (or fitted, or there are no row means)."""
    if use is None:
        comminution = comminution_on(base) or any(p.key.startswith("comminution.") for p in plist)
        return obs.has_mean, obs.has_grading and (comminution or not obs.has_mean)
    use = [use] if isinstance(use, str) else list(use)
    bad = sorted(set(use) - {"mean_size", "grading"})
    if bad or not use:
        raise ValueError(f"use must name 'mean_size' and/or 'grading', got {use!r}")
    use_mean, use_grading = "mean_size" in use, "grading" in use
    if use_mean and not obs.has_mean:
        raise ValueError(f"{obs.source}: use includes mean_size, but the observations have none")
    if use_grading and not obs.has_grading:
        raise ValueError(f"{obs.source}: use includes grading, but the observations have none")
    return use_mean, use_grading


def block_weights(weights, obs: Observation, use_mean: bool, use_grading: bool) -> Dict[str, np.ndarray]:
    """Each fitted block's per-point weights, of the observations' shape."""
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


def seed_list(seeds, base: dict) -> List[int]:
    """The CA's seeds: distinct integers >= 0, by default the scene's own."""
    if seeds is None:
        seeds = [int(base["lattice"]["seed"])]
    elif isinstance(seeds, (int, np.integer)):
        seeds = [int(seeds)]
    else:
        seeds = [int(s) for s in seeds]
    if not seeds or any(s < 0 for s in seeds) or len(set(seeds)) != len(seeds):
        raise ValueError(f"seeds must be distinct integers >= 0, got {seeds!r}")
    return seeds


def check_options(model: str, scan, bootstrap, tolerance, check_seeds) -> None:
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


def check_seed_list(seeds: List[int], count: int) -> List[int]:
    """The seeds of the continuum's check against the CA: the fit's, then the next ones up."""
    return (list(seeds) + [max(seeds) + 1 + k for k in range(count)])[:count]


def budget(max_evaluations, plist) -> int:
    if max_evaluations is None:
        return 30 * (len(plist) + 1)
    if isinstance(max_evaluations, (int, np.integer)) and max_evaluations >= 2 * len(plist) + 2:
        return int(max_evaluations)
    raise ValueError(f"max_evaluations must be an integer >= {2 * len(plist) + 2}, got {max_evaluations!r}")


def check_jacobian_step(jacobian_step) -> Optional[float]:
    if jacobian_step is None:
        return None
    h = float(jacobian_step)
    if not (0 < h < 0.5):
        raise ValueError(f"jacobian_step must lie in (0, 0.5), got {jacobian_step!r}")
    return h


def check_reachable_bounds(base: dict, plist, threads) -> None:
    """In the strict mode (segregation.substeps = "off"; by default the engine splits such steps into
    sub-steps) the engine refuses a segregation probability it cannot represent (c > 2 with the
    calibrated conversion) on the initial lattice when a simulation is built: check the largest k_s
    now, so that a bound the time step cannot reach is named before the fit starts."""
    from ..simulation import Simulation

    for p in plist:
        if p.key == "segregation.k_s":
            try:
                Simulation(with_value(base, p.key, p.hi), threads=threads)
            except ValueError as e:
                raise ValueError(f"parameter segregation.k_s: upper bound {p.hi:g} is refused with this scene's "
                                 f"time.dt: {e}") from None
