"""Model no more than a scene needs: the cheapest measured model and resolution for a tolerance.

    grainca.advise(scene, tolerance=0.01)
    python -m grainca.advise SCENE.toml --tolerance 0.01

The advice comes from the convergence study of ``tools/accuracy.py``
(docs/accuracy.md), shipped as ``grainca/data/accuracy.json``. ``tolerance`` is
a relative L1 error of the row-mean size, ``integral |sbar - sbar_ref| dz /
integral sbar_ref dz``, averaged over t = 0.5, 1, 2 of the reference problem
that matches the scene's rules (segregation, segregation + mixing, mixing).

The rule (docs/accuracy.md, "The rule advise uses"):

1. The continuum solver (``grainca.continuum.finite_volume``) is admissible
   when the scene is a two-size mixture (``bidisperse`` or ``layered``), has no
   comminution, shear ``simple`` or ``inclined``, and the segregation rule, if
   on, uses the row mean (the continuum equation is that rule's mean-field
   limit). Otherwise only the CA can run the scene.
2. Among the measured runs of the admissible models on the matching reference
   problem, take the cheapest (wall time) whose measured error (mean over seeds
   plus two seed standard deviations, for the CA) is within the tolerance.
3. If none is, extrapolate the most accurate measured run of each admissible
   model with its measured order (FV: in N; CA: the large-N_x floor in N_z) and
   say so: the advice is then an estimate, not a measurement.
4. With comminution on, the CA is the only model; its N_x is the smallest
   measured N_x meeting the tolerance on the matching segregation/mixing
   problem, at the measured N_z nearest the scene's if any N_x meets it
   there, else at any N_z (comminution alone: no measurement applies, the
   scene's own resolution is kept). Run time is scaled from the measured cost per
   cell-update, which does not include comminution.

Wall times are those of the study (one thread, a shared two-core machine) scaled
linearly to the scene's end time: an estimate within a factor of about two.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
from dataclasses import dataclass, field
from typing import Any, Mapping, Optional

from .scene import SceneLike, validate_scene

__all__ = ["Advice", "advise", "load_accuracy_data"]

DATA = os.path.join(os.path.dirname(os.path.abspath(__file__)), "data", "accuracy.json")
_STUDY_END = 2.0   # the study's runs go to t = 2


@dataclass(frozen=True)
class Advice:
    """What advise recommends for a scene."""
    model: str                          # "continuum" or "ca"
    resolution: dict                    # continuum: scheme, N; CA: nz, nx, dt
    estimated_error: Optional[float]    # relative L1 error of sbar (None: no measurement applies)
    estimated_wall_time: Optional[float]  # seconds, one thread
    reason: str
    measured: bool = True               # False when extrapolated beyond the measurements
    alternatives: list = field(default_factory=list, compare=False, repr=False)

    def __str__(self) -> str:
        err = "n/a" if self.estimated_error is None else f"{self.estimated_error:.2%}"
        wall = "n/a" if self.estimated_wall_time is None else f"{self.estimated_wall_time:.3g} s"
        res = ", ".join(f"{k} = {v}" for k, v in self.resolution.items())
        return (f"model: {self.model} ({res})\nestimated error: {err} (relative L1 of sbar)\n"
                f"estimated wall time: {wall} (one thread)\n{'measured' if self.measured else 'EXTRAPOLATED'}: "
                f"{self.reason}")


def load_accuracy_data(path: Optional[str] = None) -> dict:
    """The results of tools/accuracy.py (by default the copy shipped in the package)."""
    with open(path or DATA) as f:
        return json.load(f)


def _rules(sc: Mapping[str, Any]) -> dict:
    return {"comminution": "comminution" in sc and sc["comminution"].get("k_b", 0) > 0,
            "segregation": "segregation" in sc and sc["segregation"].get("k_s", 0) > 0,
            "mixing": "mixing" in sc and sc["mixing"].get("D", 0) > 0}


def _problem(rules: dict) -> Optional[str]:
    if rules["segregation"] and rules["mixing"]:
        return "segregation-mixing"
    if rules["segregation"]:
        return "segregation"
    if rules["mixing"]:
        return "mixing"
    return None


def _end_time(sc: Mapping[str, Any]) -> float:
    return float(sc.get("time", {}).get("end", _STUDY_END))


def _continuum_admissible(sc: Mapping[str, Any], rules: dict) -> tuple:
    if rules["comminution"]:
        return False, "comminution is on, and the continuum solver has no comminution"
    kind = sc.get("initial", {}).get("kind")
    if kind not in ("bidisperse", "layered"):
        return False, f"initial.kind = {kind!r} is not a two-size mixture, the continuum solver's only case"
    profile = sc.get("shear", {}).get("profile", "simple")
    if profile not in ("simple", "inclined"):
        return False, "a user shear profile (the study measured simple shear only)"
    if rules["segregation"] and sc["segregation"].get("mean", "row") != "row":
        return False, "segregation.mean is not 'row', of which the continuum equation is the limit"
    return True, ""


def advise(scene: SceneLike, tolerance: float = 0.01, data: Optional[dict] = None) -> Advice:
    """The cheapest model and resolution that meets ``tolerance`` for ``scene`` (see the module doc).

    ``scene``: a path to a TOML scene or a dict (validated as ``grainca.Simulation`` would).
    ``tolerance``: relative L1 error of the row-mean size, e.g. 0.01 for 1 %.
    """
    if not (isinstance(tolerance, (int, float)) and math.isfinite(tolerance) and tolerance > 0):
        raise ValueError(f"tolerance must be a finite number > 0 (got {tolerance!r})")
    sc = validate_scene(scene)
    data = data or load_accuracy_data()
    rules = _rules(sc)
    problem = _problem(rules)
    end = _end_time(sc)
    scale = end / _STUDY_END
    nz_scene, nx_scene = sc["lattice"]["nz"], sc["lattice"]["nx"]

    if problem is None:
        # comminution alone (or nothing): no reference problem measures it
        cost = _median_cost_per_update(data)
        dt = float(sc["time"]["dt"])
        steps = math.ceil(end / dt)
        return Advice("ca", {"nz": nz_scene, "nx": nx_scene, "dt": dt}, None, cost * nz_scene * nx_scene * steps,
                      "comminution alone: only the CA models it and no reference problem measures its error; "
                      "the scene's own resolution is kept and the run time is the measured segregation cost "
                      "per cell-update times the scene's cell-updates", measured=False)

    res = data["results"][problem]
    norm = res["norm"]
    ok_continuum, why_not = _continuum_admissible(sc, rules)
    candidates = []
    if ok_continuum:
        for r in res["fv"]:
            candidates.append(("continuum", {"scheme": r["method"], "N": r["n"], "cfl": r["cfl"]},
                               r["error"] / norm, r["wall"] * scale))
    for r in res["ca_grid"] + res["ca_dt"]:
        if "error" not in r:
            continue
        err = (r["error"] + 2 * r["error_sd"]) / norm
        candidates.append(("ca", {"nz": r["nz"], "nx": r["nx"], "dt": r["dt"]}, err, r["wall"] * scale))

    meeting = [c for c in candidates if c[2] <= tolerance]
    if rules["comminution"]:
        meeting = [c for c in meeting if c[0] == "ca"]
        # keep the scene's N_z where the study measured it (the nearest measured N_z), else any N_z
        nzs = sorted({c[1]["nz"] for c in candidates if c[0] == "ca"})
        nz_near = min(nzs, key=lambda n: (abs(math.log(n / nz_scene)), n)) if nzs else None
        at_nz = [c for c in meeting if c[1]["nz"] == nz_near]
        ca_ok = sorted(at_nz or meeting, key=lambda c: (c[1]["nx"], c[3]))
        if ca_ok:
            m, resol, err, wall = ca_ok[0]
            where = (f"at N_z = {nz_near}, the measured N_z nearest the scene's {nz_scene}" if at_nz
                     else f"no N_x meets it at N_z = {nz_near}, the measured N_z nearest the scene's, so N_z = "
                          f"{resol['nz']}")
            return Advice(m, resol, err, wall,
                          f"comminution is on, so only the CA can run this scene; {where}, N_x = {resol['nx']} "
                          f"is the smallest measured N_x whose error on the '{problem}' reference problem "
                          f"(mean + 2 sd over seeds) is within {tolerance:.2%}; dt gives pair probabilities "
                          f"c ~ 0.1 for these sizes (check the scene's own largest s/sbar); the wall time "
                          f"excludes the cost of comminution", alternatives=ca_ok[1:6])
    elif meeting:
        best = min(meeting, key=lambda c: c[3])
        m, resol, err, wall = best
        others = sorted(meeting, key=lambda c: c[3])[1:6]
        if m == "continuum":
            why = (f"the continuum solver ({resol['scheme']}, N = {resol['N']}) is the cheapest measured run "
                   f"within {tolerance:.2%} on the '{problem}' reference problem")
        else:
            why = (f"the CA at N_z = {resol['nz']}, N_x = {resol['nx']} is the cheapest measured run within "
                   f"{tolerance:.2%} on the '{problem}' reference problem"
                   + ("" if ok_continuum else f" (no continuum: {why_not})"))
        return Advice(m, resol, err, wall, why, alternatives=others)

    # Nothing measured meets the tolerance: extrapolate with the measured orders.
    ords = data["orders"][problem]
    guesses = []
    if ok_continuum and not rules["comminution"]:
        for scheme in ("godunov", "lax-wendroff", "muscl"):
            pts = [r for r in res["fv"] if r["method"] == scheme]
            if not pts or ords[scheme] <= 0.1:
                continue
            r = min(pts, key=lambda r: r["error"])
            factor = (r["error"] / norm / tolerance) ** (1.0 / ords[scheme])
            n = int(math.ceil(r["n"] * factor))
            power = 3 if rules["mixing"] else 2   # steps ~ 1/dz (advective) or 1/dz^2 (diffusive)
            guesses.append(("continuum", {"scheme": scheme, "N": n, "cfl": r["cfl"]}, tolerance,
                            r["wall"] * scale * factor ** power))
    order = ords.get("ca_floor_nz_fine", 0.0)
    ca = [r for r in res["ca_grid"] if "error" in r]
    r = min(ca, key=lambda r: r["error"])
    if order > 0.05:
        factor = ((r["error"] + 2 * r["error_sd"]) / norm / tolerance) ** (1.0 / order)
        nz = int(math.ceil(r["nz"] * factor))
        # steps ~ N_z (segregation) or N_z^2 (mixing), cells ~ N_z N_x, and N_x grows with N_z to stay off the noise
        wall = r["wall"] * scale * factor ** (2 + (2 if rules["mixing"] else 1))
        guesses.append(("ca", {"nz": nz, "nx": r["nx"] * int(math.ceil(factor)), "dt": r["dt"] / factor},
                        tolerance, wall))
    if not guesses:
        raise ValueError(f"no measured run meets tolerance {tolerance} and the orders give no extrapolation")
    m, resol, err, wall = min(guesses, key=lambda c: c[3])
    return Advice(m, resol, err, wall,
                  f"no measured run meets {tolerance:.2%} on the '{problem}' problem; extrapolated from the most "
                  f"accurate measured run with the measured order ("
                  + ("CA floor in N_z" if m == "ca" else f"{resol['scheme']} in N") + ")"
                  + ("; comminution is on, so the CA" if rules["comminution"] else ""),
                  measured=False, alternatives=guesses)


def _median_cost_per_update(data: dict) -> float:
    costs = sorted(r["wall"] / r["cell_updates"] for res in data["results"].values()
                   for r in res["ca_grid"] if "error" in r and r["cell_updates"] > 10**7)
    return costs[len(costs) // 2] if costs else 2e-9


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m grainca.advise", description=__doc__.split("\n\n")[0])
    ap.add_argument("scene", help="a TOML scene file")
    ap.add_argument("--tolerance", type=float, default=0.01,
                    help="relative L1 error of the row-mean size (default 0.01 = 1 %%)")
    ap.add_argument("--data", help="results.json of tools/accuracy.py (default: the copy in the package)")
    args = ap.parse_args(argv)
    try:
        a = advise(args.scene, args.tolerance, load_accuracy_data(args.data) if args.data else None)
    except (ValueError, FileNotFoundError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    print(a)
    return 0


if __name__ == "__main__":
    sys.exit(main())
