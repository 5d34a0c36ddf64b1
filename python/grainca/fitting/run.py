"""The fit with one model (the CA or the continuum), from the checked problem to its FitResult."""

from __future__ import annotations

import time as _time
from typing import Optional

import numpy as np

from .. import _core
from ..scene import _plain, validate_scene
from . import uncertainty as unc
from .choice import continuum_check, public_check
from .models import CAModel
from .objective import Objective
from .optimisers import one_fit
from .problem import Problem
from .result import FitResult
from .warm import adopt_check_runs, stop_rule


def fit_model(problem: Problem, model, model_reason: str, ca: Optional[CAModel] = None,
              warm_start=None) -> FitResult:
    """Fit ``model`` to the problem: scan and local fit, the re-fits with fresh seeds (CA), the estimate
    and its uncertainty terms (and, for the continuum, its check against the CA, run with ``ca``, which
    keeps its runs for the CA fit that may follow). ``warm_start``: the CA's start from the continuum's
    fit (warm.continuum_start), with no scan, one pass and the early stop; the check's runs kept by
    ``model`` are adopted into the fit's cache."""
    pb = problem
    objective = Objective(model, pb.base, pb.plist, pb.obs, pb.weights, pb.use_mean, pb.use_grading, pb.seeds)
    is_ca = objective.is_ca
    h = pb.jacobian_step if pb.jacobian_step is not None else (0.05 if is_ca else 0.01)
    adopted = adopt_check_runs(objective, model) if is_ca else 0
    if is_ca and warm_start is not None:
        # two passes still: the continuum's start can lie along the k_s-D valley, where one pass froze short
        # (docs/fitting.md), and every re-fit starts from this fit's answer
        u_main, message = one_fit(objective, warm_start, pb.scan, pb.budget, h, warm=True, stop=stop_rule(objective),
                                  passes=2)
    else:
        u_main, message = one_fit(objective, pb.x0, pb.scan, pb.budget, h, stop=stop_rule(objective) if is_ca else None)
    est = unc.bootstrap(objective, u_main, pb.x0, pb.bootstrap, pb.scan, pb.budget, h)
    cost = float(est.r @ est.r) + objective.c0
    curv = unc.curvature(objective, est, h)
    se_u = {"curvature": unc.curvature_term(objective, curv, est, h)}
    noise_ratio = None
    if len(est.fits) > 2:
        se_u["seeds"], data_se, noise_ratio = unc.seed_terms(objective, est)
        if data_se is not None:
            se_u["data"] = data_se
    model_check = None
    if not is_ca and pb.check_seeds:
        model_check = _checked(objective, est, curv, pb, se_u, ca)
    total_u = unc.total(se_u, is_ca)
    plist, u_best = pb.plist, est.u
    values = {p.key: p.to_value(u) for p, u in zip(plist, u_best)}
    parts = {name: {p.key: abs(p.slope(u)) * float(s) for p, u, s in zip(plist, u_best, v)}
             for name, v in se_u.items()}
    uncertainty = {p.key: abs(p.slope(u)) * float(s) for p, u, s in zip(plist, u_best, total_u)}
    interval = unc.interval(plist, u_best, total_u, len(est.fits), "seeds" in se_u)
    method = unc.method(se_u, is_ca, len(est.fits), noise_ratio, model_check)
    if not is_ca and "model" not in se_u and "data" not in se_u:
        objective.notes.append("the uncertainty omits the continuum's difference from the CA (check_seeds = 0): "
                               "on CA-made data it can be several times the reported standard error "
                               "(docs/fitting.md)")
    _closing_notes(objective, u_best)
    fitted = validate_scene(objective.scene_at(u_best))
    return FitResult(
        values=values, uncertainty=uncertainty, interval=interval, uncertainty_parts=parts,
        uncertainty_method=method, model=model.name, model_reason=model_reason, scene=fitted,
        scene_text=_core.scene_text(_plain(fitted)), cost=cost, history=objective.history, observation=pb.obs,
        prediction=est.prediction, prediction_seed_sets=est.prediction_seed_sets, seeds=list(pb.seeds),
        bootstrap_fits=est.re_fits, n_evaluations=len(objective.history), model_check=public_check(model_check, plist),
        wall_time=_time.perf_counter() - pb.t_start, message=message, notes=objective.notes,
        log_scale={p.key: p.log for p in plist}, bounds={p.key: (p.lo, p.hi) for p in plist},
        model_runs={"reused": objective.reused, "adopted": adopted})


def _checked(objective: Objective, est, curv, pb: Problem, se_u: dict, ca: Optional[CAModel]):
    """The continuum's check against the CA at its estimate, entered in ``se_u`` as its model (and data) term;
    None, with a note, if the engine refuses a run."""
    ca = ca or CAModel(pb.obs, pb.use_mean, pb.use_grading, pb.threads, pb.workers)
    try:
        mc = continuum_check(ca, objective, est, curv, pb.check_seeds)
    except ValueError as e:
        objective.notes.append(f"the CA check of the continuum's answer was refused by the engine: {e}")
        return None
    # The continuum is deterministic, so its curvature term sees only the data's scatter about it; the
    # difference between the continuum and the CA (what the data are compared with when they are a CA run
    # or a system the CA models) moves the estimate by the shift measured here, which is not noise and does
    # not shrink with more data: it enters in quadrature with its own se.
    se_u["model"] = np.sqrt(mc["shift_unit"] ** 2 + mc["shift_unit_se"] ** 2)
    if mc["data_unit"] is not None:
        se_u["data"] = mc["data_unit"]
    return mc


def _closing_notes(objective: Objective, u_best) -> None:
    """Notes of coefficients on a bound and of trials the engine refused."""
    for p, u in zip(objective.plist, u_best):
        if u <= 1e-6 or u >= 1 - 1e-6:
            objective.notes.append(f"{p.key} ended on its {'lower' if u <= 0.5 else 'upper'} bound "
                                   f"({p.to_value(u):g}): widen the bounds")
    refused = objective.refusals()
    if refused:
        objective.notes.append(f"{len(refused)} trial(s) were refused by the engine and scored as a large cost "
                               f"(first: {refused[0]['refused']})")
