"""The fitted coefficients: each a dotted scene key with bounds and a scale.

A fit moves in the unit cube: each coefficient's unit coordinate ``u`` in [0, 1] maps to
its value between its bounds, linearly or, for a positive range of a decade or more,
logarithmically (``Param``, the shape of lmfit's ``Parameter``: it owns its bounds
transform). ``parse_params`` checks the keys and bounds against the scene's own
validator; ``start_point`` is the fit's starting point in that cube.
"""

from __future__ import annotations

import copy
import math
from dataclasses import dataclass
from typing import Any, List, Mapping, Optional, Sequence

from ..scene import validate_scene

# Tables whose keys are not coefficients of the model: refusing them keeps a fit from
# changing the grid, the clock or the random streams under the optimiser.
_NOT_FITTABLE = ("lattice", "time", "output", "cycles", "rates", "shear", "schema", "description")


@dataclass(frozen=True)
class Param:
    """One fitted coefficient: its scene key, bounds and scale, and the map from the unit coordinate."""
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


def with_value(scene: dict, key: str, value: float) -> dict:
    """A copy of ``scene`` with the dotted ``key`` set to ``value``."""
    out = copy.deepcopy(scene)
    table, name = key.split(".", 1)
    out.setdefault(table, {})[name] = float(value)
    return out


def parse_params(base: dict, params: Mapping[str, Any], log_scale) -> List[Param]:
    """The fitted coefficients of ``params`` ({dotted key: (lo, hi)}); ValueError names a bad key or bound."""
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
                canon = validate_scene(with_value(base, key, v))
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
        out.append(Param(key, lo, hi, bool(log)))
    return out



def scene_at(base: dict, plist: Sequence[Param], u) -> dict:
    """The scene at the unit coordinates ``u``."""
    sc = base
    for p, ui in zip(plist, u):
        sc = with_value(sc, p.key, p.to_value(ui))
    return sc


def values_at(plist: Sequence[Param], u) -> dict:
    """{key: value} at the unit coordinates ``u``."""
    return {p.key: p.to_value(ui) for p, ui in zip(plist, u)}


def start_point(plist: Sequence[Param], base: dict, start: Optional[Mapping]) -> List[float]:
    """The unit coordinates a fit starts from: ``start``'s values, else the base scene's where they lie
    inside the bounds, else the middle of the range; ValueError for a start outside the bounds or of a
    key not fitted."""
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
    unknown_start = sorted(set(start or {}) - {p.key for p in plist})
    if unknown_start:
        raise ValueError(f"start: {unknown_start[0]!r} is not one of the fitted parameters")
    return x0
