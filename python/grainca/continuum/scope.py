"""What the continuum can express: ``expressible(scene)`` and the reason when it cannot.

Touches the compiled engine (``_core``) through grainca.scene: validating the scene and
asking which of its rules are on (``rules_on``, the engine's own test).
"""

from __future__ import annotations

from typing import Any, Mapping, Optional

from ..scene import rules_on, validate_scene

__all__ = ["expressible"]


def _why_not(sc: Mapping[str, Any], on: Mapping[str, bool]) -> Optional[str]:
    """None if the continuum can express the canonical scene ``sc`` whose rules ``on`` are on,
    else the reason, naming the key."""
    if "cycles" in sc:
        return ("[cycles]: cycles of crushing reshuffle neighbours along x, and the continuum's internal "
                "coordinate s keeps no neighbours to reshuffle (the paper's own point)")
    kind = sc["initial"]["kind"]
    if kind == "array":
        return "initial.kind = \"array\": a lattice of individual cells has no continuum grading to start from"
    if on["segregation"] and sc["segregation"].get("mean", "row") != "row":
        return (f"segregation.mean = {sc['segregation']['mean']!r}: a neighbour mean depends on which cell sits "
                "next to which, which the continuum does not know (only 'row' is expressible)")
    if on["comminution"]:
        n = sc["comminution"].get("neighbourhood", 1)
        if n != 1:
            return (f"comminution.neighbourhood = {n}: the eligibility of the continuum is derived for the two "
                    "nearest neighbours (neighbourhood = 1) only")
        if kind == "powerlaw" and sc["initial"].get("order", "random") == "sorted":
            return ("initial.order = \"sorted\" with comminution: sorted neighbours are alike, and the "
                    "continuum's eligibility assumes neighbours drawn independently from the row's grading")
    return None


def expressible(scene) -> Optional[str]:
    """None if ``solve`` can run ``scene``, else the reason it cannot (a sentence naming the key)."""
    sc = validate_scene(scene)
    return _why_not(sc, rules_on(sc))
