"""The terms of a fit's uncertainty (standard errors in the unit coordinate; docs/fitting.md).

- ``curvature``: the Gauss-Newton sandwich ``A^-1 J^T V J A^-1`` (:func:`curvature`), with a
  CA direction that the noise hides within +- 2h read further out along it
  (:func:`profile`, the weak-direction profile);
- ``seeds`` and ``data`` (CA): the spread of the fits over fresh seed sets
  (:func:`bootstrap`) and the data's scatter relative to the CA's own (:func:`seed_terms`);
- ``model`` and ``data`` (continuum): from the continuum's check against the CA
  (``choice.continuum_check``).

:func:`total` combines them and :func:`method` says in words how.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Dict, List, Optional

import numpy as np

from .objective import Objective
from .optimisers import one_fit, pooled_regression, sandwich
from .parallel import ordered_map
from .parameters import values_at
from .warm import refit_start, stop_rule


@dataclass
class Estimate:
    """The fit's answer in the unit coordinate: the mean of its fits, its residuals and the model there."""
    u: np.ndarray
    r: np.ndarray
    prediction: Dict[str, Optional[np.ndarray]]
    fits: List[np.ndarray]                   #: each fit's answer (the first with the fit's own seeds)
    re_fits: List[dict]                      #: the re-fits with fresh seeds: {"seeds", "values"}
    prediction_seed_sets: int = 1            #: how many seed sets ``prediction`` is the mean over


@dataclass
class Curvature:
    """The Gauss-Newton quantities at the estimate: the Jacobian J and, for the CA's regression, its
    design's M and residual noise; the per-residual variance V; A = J^T J (corrected for the
    regression's noise: A_raw before the floor, A after) and the sandwich covariance."""
    J: np.ndarray
    M: np.ndarray
    noise: np.ndarray
    var: np.ndarray
    A_raw: np.ndarray
    A: np.ndarray
    A_inv: np.ndarray
    cov: np.ndarray
    m_top: float


def bootstrap(objective: Objective, u_main, x0, count: int, scan: int, budget: int, h: float) -> Estimate:
    """CA: the same fit with ``count`` fresh sets of seeds. The estimate is the mean of all the fits
    (in the fitting coordinate) and their spread / sqrt(count) its error from the CA's own noise.
    Each re-fit starts warm, at its own linearised step from the first fit's answer (warm.refit_start),
    with the early stop (warm.stop_rule)."""
    fits, re_fits = [u_main], []
    seeds = objective.seeds
    if objective.is_ca and count > 0:
        top = max(seeds)
        stop = stop_rule(objective)

        def re_fit(k):
            # each re-fit reads only the runs of its own seeds (and the first fit's, made before): it
            # runs in its own fork, beside the others on the model's workers (fitting/parallel.py)
            mine = objective.fork()
            s_k = [top + 1 + k * len(seeds) + j for j in range(len(seeds))]
            try:
                try:
                    start = refit_start(mine, u_main, s_k, h)
                    u_k, _ = one_fit(mine, start, scan, budget, h, s_k, warm=True, stop=stop)
                except ValueError:   # the engine refused the warm start: the cold fit, as the first one
                    u_k, _ = one_fit(mine, x0, scan, budget, h, s_k, stop=stop)
            except ValueError as e:
                mine.notes.append(f"the fit with seeds {s_k} was refused by the engine: {e}")
                u_k = None
            return mine, s_k, u_k

        for mine, s_k, u_k in ordered_map(re_fit, range(count), objective.model.workers, objective.model.stop):
            objective.join(mine)
            if u_k is not None:
                fits.append(u_k)
                re_fits.append({"seeds": s_k, "values": values_at(objective.plist, u_k)})
    u_best = np.mean(np.array(fits), axis=0)
    r_best, pred_best, refused_best = objective.evaluate(u_best, "objective", prediction=True)
    if refused_best is not None:
        u_best = u_main
        objective.notes.append(f"the mean of the fits was refused by the engine ({refused_best}): the fit with "
                               f"seeds {seeds} is reported instead")
        r_best, pred_best, _ = objective.evaluate(u_best, "objective", prediction=True)
    return Estimate(u_best, r_best, pred_best, fits, re_fits)


def curvature(objective: Objective, est: Estimate, h: float) -> Curvature:
    """The Gauss-Newton sandwich with per-block residual variance, at the estimate."""
    p = len(objective.plist)
    if objective.is_ca:
        # the Jacobian by regression on the points within 2 steps of the estimate (the axial points
        # +- one step, and those the optimiser left there): single differences are noise-dominated
        for i in range(p):
            for sgn in (1.0, -1.0):
                v = np.array(est.u, dtype=float)
                v[i] += sgn * h
                if 0.0 <= v[i] <= 1.0:
                    objective.evaluate(v, "jacobian")
        # every fit's runs near the estimate, each seed set its own offset and all one J (pooled_regression):
        # a warm re-fit leaves fewer runs of its own there than a cold one did
        sets = [objective.runs()] + [objective.runs(f["seeds"]) for f in est.re_fits]
        _, J, M, noise, _ = pooled_regression(sets, est.u, 2 * h)
    else:
        J = objective.jacobian(est.u, h)
        M, noise = np.zeros((p + 1, p + 1)), np.zeros(objective.n_res)
    var, A_raw, A, A_inv, cov, m_top = sandwich(objective, est.r, J, M, noise)
    return Curvature(J, M, noise, var, A_raw, A, A_inv, cov, m_top)


def curvature_term(objective: Objective, curv: Curvature, est: Estimate, h: float) -> np.ndarray:
    """The curvature term's standard errors: the sandwich, each CA direction the noise hides near the
    estimate read along its profile, and infinite for a coefficient the cost does not change with."""
    cov = curv.cov
    if objective.is_ca:
        eig, vec = np.linalg.eigh(0.5 * (curv.A_raw + curv.A_raw.T))
        for lam, v in zip(eig, vec.T):
            if lam < float(np.sum(curv.noise)) * curv.m_top:
                cov = cov + profile(objective, curv, est, v, h) ** 2 * np.outer(v, v)
    se = np.sqrt(np.clip(np.diag(cov), 0, None))
    if np.any(np.diag(curv.A) == 0):
        flat = [p.key for p, a in zip(objective.plist, np.diag(curv.A)) if a == 0]
        objective.notes.append(f"the cost does not change with {', '.join(flat)} at the estimate (over a step of "
                               f"{h:g} of the range): it is not determined by these observations")
        for i, a in enumerate(np.diag(curv.A)):
            if a == 0:
                se[i] = float("inf")
    return se


def _chord(u, v):
    """The ends (t_lo, t_hi) of the bounds' chord u + t v through the estimate."""
    ends = [((1.0 - ui) / vi if vi > 0 else -ui / vi, -ui / vi if vi > 0 else (1.0 - ui) / vi)
            for ui, vi in zip(u, v) if abs(vi) > 1e-12]
    return max(e[1] for e in ends), min(e[0] for e in ends)


def profile(objective: Objective, curv: Curvature, est: Estimate, v: np.ndarray, h: float) -> float:
    """The curvature term along a direction v on which the cost is flat to within the CA's noise over +- 2h.

    No curvature to read there: look further along v (a profile). At scales T = 4h, 8h, ... up to the
    bounds' chord through the estimate, regress the residual vector on the distance t along v over the runs
    at t = 0, +-2h, +-T/2, +-T, and take the first scale at which the slope is resolved above the noise (the
    same test); its se along v, (b^T V b) / (b^T b)^2 with b the noise-corrected slope, but at least 2h and
    at least T/2, is the curvature term along v. T/2 because out to +-T/2 the cost did not change beyond the
    noise (the scale before did not resolve it), so nothing there tells one position along v from another,
    and the slope of a regression out to +-T, steep where the cost finally rises, says nothing of where in
    that flat stretch the optimum is (without the floor the all-three case at N_z = 10 reported D = 0.001
    in 0.001..0.0052 for a truth of 0.02, its cost flat within the noise out to 0.4 of the range). If no
    scale resolves it, nothing says where along v, inside the bounds, the optimum is: the term is the distance to the farther end of the chord, and the interval of a coefficient
    along v spans its bounds. (With +- 2h alone, the all-three case of docs/fitting.md reported
    D = 0.0056 +- 0.0064 for a truth of 0.02; with the chord alone, k_b, which lies a little along that
    direction, got +- 0.9 where the gradings fix it to +- 0.1.) Adds a note saying which it was.
    """
    u_best, var = est.u, curv.var
    t_lo, t_hi = _chord(u_best, v)
    chord = max(t_hi, -t_lo, 2 * h)
    reach, scale_found = chord, None
    probes = {0.0: est.r}
    T = 4 * h
    while True:
        for t in (2 * h, -2 * h, T / 2, -T / 2, T, -T):
            t = min(max(t, t_lo), t_hi)
            if t not in probes:
                r_t, _, refused_t = objective.evaluate(np.clip(u_best + t * v, 0.0, 1.0), "profile")
                if refused_t is None:
                    probes[t] = r_t
        ts = np.array(sorted(probes))
        if ts.size >= 4:
            X = np.column_stack([np.ones(ts.size), ts])
            R = np.array([probes[t] for t in ts])
            coef, *_ = np.linalg.lstsq(X, R, rcond=None)
            M1 = np.linalg.pinv(X.T @ X)
            nse = np.sum((R - X @ coef) ** 2, axis=0) / max(1, ts.size - 2)
            b_v = coef[1]
            lam_v = float(b_v @ b_v) - float(np.sum(nse)) * M1[1, 1]
            if lam_v > float(np.sum(nse)) * M1[1, 1]:
                reach = min(chord, max(2 * h, T / 2, math.sqrt(float(np.sum(var * b_v ** 2))) / lam_v))
                scale_found = T
                break
        if T >= chord:
            break
        T = min(2 * T, chord)
    mix = ", ".join(f"{c:+.2f} {p.key}" for c, p in zip(v, objective.plist) if abs(c) >= 0.1)
    unresolved = (f"the combination ({mix}) of the fitting coordinates is not resolved above the CA's noise "
                  f"within {2 * h:g} of the estimate")
    if scale_found is None:
        objective.notes.append(f"{unresolved} nor, along it, out to the bounds: these observations do not "
                               f"determine it, and its curvature term reaches the bounds ({reach:.2g} of the "
                               f"range along it)")
    else:
        objective.notes.append(f"{unresolved}; along it the cost rises above the noise within {scale_found:.2g} "
                               f"of the range, and its curvature term is the standard error read there, but at "
                               f"least half that distance, over which the cost is flat within the noise "
                               f"({reach:.2g} of the range along it): it is weakly determined by these "
                               "observations")
    return reach


def seed_terms(objective: Objective, est: Estimate):
    """CA with more than two fits: the ``seeds`` term (the standard error of the mean of the fits) and the
    ``data`` term, with the ratio var_data / var_model behind it; the estimate's prediction becomes the
    mean over the seed sets. Returns (seeds term, data term or None, ratio or None)."""
    sd_one = np.std(np.array(est.fits), axis=0, ddof=1)        # the spread of a single fit over seeds
    seeds_se = sd_one / math.sqrt(len(est.fits))
    # The data's own scatter moves the estimate too, and the mean over fits does not average it away.
    # Taken to have the CA's correlation structure (as data made by a larger CA, or by a system the
    # CA models, do), its effect is a single fit's spread times sqrt(rho), rho = var_data / var_model:
    # at the estimate, E|r_k|^2 = var_model + var_data (+ misfit) over the seed sets k, and the
    # scatter of the r_k about their mean gives var_model.
    runs = [objective.evaluate(est.u, "bootstrap" if k else "objective", ss, prediction=True)
            for k, ss in enumerate([list(objective.seeds)] + [f["seeds"] for f in est.re_fits])]
    rs = np.array([r for r, _, refused in runs if refused is None])
    preds = [pr for _, pr, refused in runs if refused is None]
    if len(preds) > 2:
        # the figure shows the model at the estimate averaged over the seed sets (less noisy than one)
        est.prediction = {k: (np.mean([pr[k] for pr in preds], axis=0) if est.prediction[k] is not None else None)
                          for k in est.prediction}
        est.prediction_seed_sets = len(preds)
    data_se = noise_ratio = None
    if len(rs) > 2:
        var_model = float(np.sum((rs - rs.mean(axis=0)) ** 2)) / (len(rs) - 1)
        total_sq = float(np.mean(np.sum(rs ** 2, axis=1))) + objective.c0
        noise_ratio = max(0.0, total_sq - var_model) / var_model if var_model > 0 else float("inf")
        data_se = sd_one * math.sqrt(noise_ratio)
    return seeds_se, data_se, noise_ratio


def total(se_u: Dict[str, np.ndarray], is_ca: bool) -> np.ndarray:
    """The total standard error of each coordinate from the terms."""
    if "data" in se_u:
        # the curvature and data terms both estimate the data's effect (independent residuals, or the CA's
        # correlations): take the larger, with the seeds term (CA) or the model term (continuum) in quadrature
        other = se_u["seeds"] if is_ca else se_u["model"]
        return np.sqrt(other ** 2 + np.maximum(se_u["curvature"], se_u["data"]) ** 2)
    return np.sqrt(sum(v ** 2 for v in se_u.values()))


def interval(plist, u_best, total_u, n_fits: int, with_seeds: bool) -> dict:
    """A 95 % interval per key: with a seed term its scale comes from the spread of n_fits fits, so
    Student's t with n_fits - 1 degrees of freedom (2.78 for 5 fits), else 1.96."""
    from scipy.stats import t as student_t

    q = float(student_t.ppf(0.975, n_fits - 1)) if with_seeds else 1.96
    out = {}
    for p, u, s in zip(plist, u_best, total_u):
        lo = p.to_value(u - q * s) if math.isfinite(s) else p.lo
        hi = p.to_value(u + q * s) if math.isfinite(s) else p.hi
        out[p.key] = (lo, hi)
    return out


def method(se_u: Dict[str, np.ndarray], is_ca: bool, n_fits: int, noise_ratio, model_check) -> str:
    """How the total was made, in words (FitResult.uncertainty_method)."""
    curv = "curvature (Gauss-Newton sandwich, residuals independent"
    model = ("model (the shift of the estimate that the continuum's difference from the CA at the fitted values "
             f"causes, measured with {len(model_check['seeds'])} CA runs, with its standard error)"
             if model_check is not None else "")
    if "data" in se_u and not is_ca:
        return (f"{model} in quadrature with the larger of {curv}) and data (one CA realisation's effect on the "
                f"estimate times sqrt(var_data / var_model) = sqrt({model_check['noise_ratio']:.3g}): the data's "
                f"scatter taken to be correlated like the CA's noise)")
    if "data" in se_u:
        return (f"seeds (standard error of the mean of {n_fits} fits with independent seeds) in quadrature with "
                f"the larger of {curv}) and data (a single fit's spread over seeds times sqrt(var_data / "
                f"var_model) = sqrt({noise_ratio:.3g}): the data's scatter taken to be correlated like the CA's "
                f"noise)")
    if is_ca:
        return ("curvature only (Gauss-Newton sandwich, residuals independent): with fewer than 3 fits there "
                "is no seed term, and the CA's noise, correlated in z and t, is not in it (use bootstrap >= 2)")
    if "model" in se_u:
        return (f"{curv}, variance per block: the data's scatter about the deterministic continuum) in "
                f"quadrature with {model}")
    return ("curvature only (Gauss-Newton sandwich, residuals independent, variance per block): the "
            "continuum is deterministic, so the residuals are the data's scatter about it; the continuum's "
            "difference from the CA is NOT in it (check_seeds = 0)")
