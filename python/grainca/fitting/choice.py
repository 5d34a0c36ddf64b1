"""The continuum against the CA: whether the continuum takes the scene, its check at its fitted
values, and ``model="auto"``'s choice between the two.

``auto`` follows ``grainca.advise``'s rule (docs/accuracy.md): the cheaper admissible model
whose measured error is within the tolerance. The continuum is the cheaper; its error is
measured on this scene at its fitted values against the CA (advise's table measures both
against the exact continuum, which neither CA-made data nor the CA at the scene's N_z are).
The continuum is reached only through ``grainca.continuum``'s public ``solve``.
"""

from __future__ import annotations

import math
from typing import Optional, Sequence, Tuple

import numpy as np

from ..scene import validate_scene
from .models import two_sizes
from .objective import Objective
from .parallel import ordered_map
from .parameters import scene_at
from .problem import Problem
from .uncertainty import Curvature, Estimate


def continuum_refusal(problem: Problem, model: str) -> str:
    """Why the continuum cannot fit this problem ("" if it can, or if only the CA was asked for);
    ValueError if model="continuum" was asked for and it cannot."""
    if model not in ("auto", "continuum"):
        return ""
    from .. import continuum

    obs = problem.obs
    reason = ""
    if problem.use_grading and two_sizes(problem.base) is None:
        reason = "gradings are fitted and the scene is not a two-size mixture"
    else:
        try:
            sc = scene_at(problem.base, problem.plist, problem.x0)
            continuum.solve(validate_scene(sc), np.array([obs.time[0] if obs.has_mean else obs.grading_time[0]]),
                            form="ca")
        except ValueError as e:
            reason = f"grainca.continuum.solve refuses the scene: {e}"
    if reason and model == "continuum":
        raise ValueError(f"model='continuum' is not available: {reason}")
    return reason


def continuum_check(ca, objective: Objective, est: Estimate, curv: Curvature, seeds: Sequence[int]) -> dict:
    """The continuum's difference from the CA at the continuum's fitted values, and its effect on the estimate.

    With residuals r(u) = (model(u) - data) w, the continuum's estimate u_C solves J^T r_C = 0. Writing the
    CA's residual at u_C as r_C + delta (delta = (CA - continuum) w at u_C) and linearising both models alike
    about u_C, the CA's own estimate is u_C - shift with

        shift = (J^T J)^-1 J^T delta,

    one Gauss-Newton step of the CA from the continuum's answer. ``delta`` is measured with one CA run per seed
    (``ca``, a CAModel); the spread of the per-seed shifts gives the shift's standard error. Raises the
    engine's ValueError if it refuses a run.
    """
    scene = objective.scene_at(est.u)
    shifts, means, grads, deltas = [], [], [], []
    # one run per seed, on the model's workers; everything after in the seeds' order (fitting/parallel.py)
    for s, (m, g) in zip(seeds, ordered_map(lambda s: ca.predict(scene, [s]), seeds, ca.workers, ca.stop)):
        ca.kept.append((scene, int(s), m, g))   # the CA fit that may follow adopts it (warm.adopt_check_runs)
        deltas.append(objective.residuals(m, g) - est.r)
        shifts.append(curv.A_inv @ (curv.J.T @ deltas[-1]))
        means.append(m)
        grads.append(g)
    shifts = np.array(shifts)
    n = len(seeds)
    sd_one = shifts.std(axis=0, ddof=1) if n > 1 else np.full(shifts.shape[1], np.inf)
    shift_se = sd_one / math.sqrt(n)
    data_term, ratio = _data_term(np.array(deltas), est.r, sd_one) if n > 2 else (None, None)
    # The relative L1 difference of the row means (advise's metric), from the mean over the check's seeds; its
    # own CA noise inflates it by about sqrt(2/pi) sd_k / sqrt(n) per point, reported alongside.
    first = objective.blocks[0][0]
    scale = objective.scale
    if first == "mean_size":
        vals, cont = np.array(means), est.prediction["mean_size"]
    else:
        vals, cont, scale = np.array(grads), est.prediction["cdf"], 1.0
    vals, cont = vals.reshape(n, -1), np.asarray(cont).ravel()
    diff = float(np.mean(np.abs(vals.mean(axis=0) - cont))) / scale
    noise = (float(np.mean(vals.std(axis=0, ddof=1))) * math.sqrt(2 / math.pi) / math.sqrt(n) / scale
             if n > 1 else float("nan"))
    return {"seeds": list(seeds), "shift_unit": shifts.mean(axis=0), "shift_unit_se": shift_se,
            "relative_l1": diff, "relative_l1_noise": noise, "metric": first, "u_best": np.array(est.u),
            "data_unit": data_term, "noise_ratio": ratio}


def _data_term(D: np.ndarray, r_best: np.ndarray, sd_one: np.ndarray):
    """The data's scatter, if correlated like the CA's noise (data made by a CA, or by a system it models),
    moves the estimate by more than the curvature term (independent residuals) says, as in the CA's own "data"
    term: one CA realisation's noise moves it by sd_one, the data's by sd_one sqrt(var_data / var_model), with
    var_model = E|delta_k - mean delta|^2 and var_data = |r_C + mean delta|^2 (the data against the CA's mean,
    less the mean's own noise var_model / n). Returns (that term, the ratio), or (None, None)."""
    n = D.shape[0]
    dbar = D.mean(axis=0)
    var_model = float(np.sum((D - dbar) ** 2)) / (n - 1)
    var_data = max(0.0, float(np.sum((r_best + dbar) ** 2)) - var_model / n)
    if var_model > 0:
        ratio = var_data / var_model
        return sd_one * math.sqrt(ratio), ratio
    return None, None


def public_check(mc: Optional[dict], plist) -> Optional[dict]:
    """The check in the coefficients' own units (what FitResult.model_check holds)."""
    if mc is None:
        return None
    u, d, se = mc["u_best"], mc["shift_unit"], mc["shift_unit_se"]
    return {"seeds": mc["seeds"], "relative_l1": mc["relative_l1"], "relative_l1_noise": mc["relative_l1_noise"],
            "metric": mc["metric"],
            "shift": {p.key: p.to_value(ui) - p.to_value(ui - di) for p, ui, di in zip(plist, u, d)},
            "shift_se": {p.key: abs(p.slope(ui)) * float(si) for p, ui, si in zip(plist, u, se)},
            "ca_equivalent": {p.key: p.to_value(ui - di) for p, ui, di in zip(plist, u, d)},
            "shift_unit": [float(x) for x in d], "shift_unit_se": [float(x) for x in se]}


def auto_choice(res_c, plist, tolerance: Optional[float]) -> Tuple[bool, str]:
    """model="auto": (keep the continuum's fit ``res_c``, why). Its measured difference from the CA must be
    within ``tolerance`` or, by default, within the tolerance implied by the data's noise: the difference at
    which the continuum would move a coefficient by one standard error of its fit."""
    mc = res_c.model_check
    if mc is None:
        return False, "the CA check of the continuum's answer was refused by the engine"
    eps = mc["relative_l1"]
    # the standard error from the data's scatter: the larger of the curvature and data terms, as in the total
    pp = res_c.uncertainty_parts
    curv = np.array([max(pp["curvature"][p.key], pp.get("data", pp["curvature"])[p.key])
                     / abs(p.slope(p.to_unit(res_c.values[p.key]))) for p in plist])
    # the shift counted at its upper 2-se bound, as advise counts the CA's error at mean + 2 sd
    worst = (np.abs(mc["shift_unit"]) + 2 * np.array(mc["shift_unit_se"])) / np.maximum(curv, 1e-300)
    implied = eps / float(np.max(worst)) if np.max(worst) > 0 else float("inf")
    if tolerance is not None:
        tol, source = float(tolerance), "the requested tolerance"
    else:
        tol, source = implied, ("the tolerance implied by the data's noise (the difference at which the "
                                "continuum would move a coefficient by one standard error of its fit)")
    ok = eps <= tol
    return ok, (f"the continuum's measured difference from the CA at its fitted values, relative L1 of the row "
                f"means {eps:.2%} ({len(mc['seeds'])} CA runs), is {'within' if ok else 'above'} {source}, "
                f"{tol:.2%}")
