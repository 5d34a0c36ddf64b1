"""Model no more than a scene needs: the cheapest measured model and resolution for a tolerance.

    grainca.advise(scene, tolerance=0.01)
    python -m grainca.advise SCENE.toml --tolerance 0.01

The advice comes from the convergence study of ``tools/accuracy.py``
(docs/accuracy.md), shipped as ``grainca/data/accuracy.json``. ``tolerance`` is
a relative L1 error of the row-mean size, ``integral |sbar - sbar_ref| dz /
integral sbar_ref dz``, averaged over t = 0.5, 1, 2 of the reference problem
that matches the scene's rules and start: bidisperse segregation, segregation +
mixing, mixing (reference: the exact or converged continuum solution);
polydisperse segregation with and without mixing (reference: the converged
continuum mean field, which the CA approaches); closed comminution and
comminution with segregation and mixing (reference: a much larger CA run).

The rule (docs/accuracy.md, "The rule advise uses"):

1. The continuum (``grainca.continuum.solve``) is admissible for every scene it can
   express (``grainca.continuum.expressible``); the bidisperse finite-volume schemes
   (``finite_volume``) only for two-size mixtures without comminution in simple or
   inclined shear.
2. Among the measured runs of the admissible models on the matching reference
   problem, take the cheapest (wall time) whose measured error (mean over seeds
   plus two seed standard deviations, for the CA) is within the tolerance.
3. If none is, on the bidisperse problems extrapolate the most accurate measured
   run of each admissible model with its measured order (FV: in N; CA: the
   large-N_x floor in N_z); elsewhere return the most accurate measured run. Either
   way ``measured=False``: the advice is then an estimate.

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

from .scene import SceneLike, rules_on, validate_scene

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


def _problem(sc: Mapping[str, Any], rules: dict) -> Optional[str]:
    """The measured reference problem that matches the scene's rules and start."""
    if rules["comminution"]:
        return "comminution-coupled" if (rules["segregation"] or rules["mixing"]) else "comminution"
    poly = sc.get("initial", {}).get("kind") == "powerlaw"
    if rules["segregation"] and rules["mixing"]:
        return "polydisperse-segregation-mixing" if poly else "segregation-mixing"
    if rules["segregation"]:
        return "polydisperse-segregation" if poly else "segregation"
    if rules["mixing"]:
        return "mixing"       # size-blind: the layered bimixture measures it for any start
    return None


def _end_time(sc: Mapping[str, Any]) -> float:
    return float(sc.get("time", {}).get("end", _STUDY_END))


def _fv_admissible(sc: Mapping[str, Any], rules: dict) -> tuple:
    """The bidisperse finite-volume schemes: two sizes, no comminution, simple or inclined shear."""
    if rules["comminution"]:
        return False, "comminution is on"
    kind = sc.get("initial", {}).get("kind")
    if kind not in ("bidisperse", "layered"):
        return False, f"initial.kind = {kind!r} is not a two-size mixture"
    profile = sc.get("shear", {}).get("profile", "simple")
    if profile not in ("simple", "inclined"):
        return False, "a user shear profile"
    if rules["segregation"] and sc["segregation"].get("mean", "row") != "row":
        return False, "segregation.mean is not 'row'"
    return True, ""


def _results(data: dict, problem: str) -> Optional[dict]:
    if problem in data.get("results", {}):
        return data["results"][problem]
    return data.get("results_extra", {}).get(problem)


def advise(scene: SceneLike, tolerance: float = 0.01, data: Optional[dict] = None) -> Advice:
    """The cheapest model and resolution that meets ``tolerance`` for ``scene`` (see the module doc).

    ``scene``: a path to a TOML scene or a dict (validated as ``grainca.Simulation`` would).
    ``tolerance``: relative L1 error of the row-mean size, e.g. 0.01 for 1 %.
    """
    if not (isinstance(tolerance, (int, float)) and math.isfinite(tolerance) and tolerance > 0):
        raise ValueError(f"tolerance must be a finite number > 0 (got {tolerance!r})")
    from .continuum import expressible
    sc = validate_scene(scene)
    data = data or load_accuracy_data()
    rules = rules_on(sc)
    problem = _problem(sc, rules)
    end = _end_time(sc)
    scale = end / _STUDY_END
    nz_scene, nx_scene = sc["lattice"]["nz"], sc["lattice"]["nx"]
    res = _results(data, problem) if problem else None

    if res is None:
        cost = _median_cost_per_update(data)
        dt = float(sc["time"]["dt"])
        steps = math.ceil(end / dt)
        why = ("no rule is on" if problem is None else
               f"the shipped study has no '{problem}' problem (rerun tools/accuracy.py --extra)")
        return Advice("ca", {"nz": nz_scene, "nx": nx_scene, "dt": dt}, None, cost * nz_scene * nx_scene * steps,
                      f"{why}: the scene's own resolution is kept and the run time is the measured cost per "
                      "cell-update times the scene's cell-updates", measured=False)

    norm = res["norm"]
    why_not = expressible(sc)
    ok_continuum = why_not is None
    ok_fv, _ = _fv_admissible(sc, rules)
    candidates = _measured(res, scale, ok_fv, ok_continuum)

    ref = res.get("reference", {"kind": "the exact or converged continuum solution"})
    ref_s = ref["kind"] + (f" at {ref['nz']} x {ref['nx']}, dt = {ref['dt']:g}" if ref["kind"] == "CA" else "")
    meeting = [c for c in candidates if c[2] <= tolerance]
    if meeting:
        best = min(meeting, key=lambda c: c[3])
        m, resol, err, wall = best
        others = sorted(meeting, key=lambda c: c[3])[1:6]
        what = ", ".join(f"{k} = {v}" for k, v in resol.items())
        why = (f"the {'continuum' if m == 'continuum' else 'CA'} ({what}) is the cheapest measured run within "
               f"{tolerance:.2%} on the '{problem}' reference problem (reference: {ref_s})"
               + ("" if ok_continuum else f"; no continuum: {why_not}"))
        if m == "ca" and rules["comminution"]:
            why += "; dt as measured: check the scene's own largest s/sbar (docs/model.md)"
        return Advice(m, resol, err, wall, why, alternatives=others)

    # Nothing measured meets the tolerance.
    guesses = []
    if problem in data.get("orders", {}) and not rules["comminution"]:
        ords = data["orders"][problem]
        if ok_fv:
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
            wall = r["wall"] * scale * factor ** (2 + (2 if rules["mixing"] else 1))
            guesses.append(("ca", {"nz": nz, "nx": r["nx"] * int(math.ceil(factor)), "dt": r["dt"] / factor},
                            tolerance, wall))
    if guesses:
        m, resol, err, wall = min(guesses, key=lambda c: c[3])
        return Advice(m, resol, err, wall,
                      f"no measured run meets {tolerance:.2%} on the '{problem}' problem; extrapolated from the "
                      "most accurate measured run with the measured order ("
                      + ("CA floor in N_z" if m == "ca" else f"{resol['scheme']} in N") + ")",
                      measured=False, alternatives=guesses)
    # no order to extrapolate with (the polydisperse and comminution problems): the most accurate measured run
    m, resol, err, wall = min(candidates, key=lambda c: (c[2], c[3]))
    return Advice(m, resol, err, wall,
                  f"no measured run meets {tolerance:.2%} on the '{problem}' problem (reference: {ref_s}); this is "
                  f"the most accurate measured run, and nothing measured says how far beyond it to go",
                  measured=False, alternatives=sorted(candidates, key=lambda c: c[2])[1:6])


def _measured(res: dict, scale: float, ok_fv: bool, ok_continuum: bool) -> list:
    """The measured runs of the admissible models: (model, resolution, relative error, wall time at the
    scene's end). The CA's error is its mean over seeds plus two seed standard deviations."""
    norm = res["norm"]
    candidates = []
    if ok_fv:
        for r in res["fv"]:
            candidates.append(("continuum", {"scheme": r["method"], "N": r["n"], "cfl": r["cfl"]},
                               r["error"] / norm, r["wall"] * scale))
    if ok_continuum:
        for r in res.get("continuum", []):
            resol = {"solver": "continuum.solve", "form": r["form"], "nz": r["n"]}
            if r.get("cpd") is not None:
                resol["classes_per_decade"] = r["cpd"]
            candidates.append(("continuum", resol, r["error"] / norm, r["wall"] * scale))
    for r in res["ca_grid"] + res["ca_dt"]:
        if "error" not in r:
            continue
        err = (r["error"] + 2 * r["error_sd"]) / norm
        candidates.append(("ca", {"nz": r["nz"], "nx": r["nx"], "dt": r["dt"]}, err, r["wall"] * scale))
    return candidates


def _median_cost_per_update(data: dict) -> float:
    costs = sorted(r["wall"] / r["cell_updates"] for res in data["results"].values()
                   for r in res["ca_grid"] if "error" in r and r["cell_updates"] > 10**7)
    return costs[len(costs) // 2] if costs else 2e-9


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m grainca.advise", description=__doc__.split("\n\n")[0])
    ap.add_argument("scene", help="a TOML scene file")
    ap.add_argument("--tolerance", type=float, default=0.01,
                    help="relative L1 error of the row-mean size (default 0.01 = 1 %%)")
    ap.add_argument("--data", help="a results file of tools/accuracy.py (default: the package's, "
                                   "grainca/data/accuracy.json, which it writes)")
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
