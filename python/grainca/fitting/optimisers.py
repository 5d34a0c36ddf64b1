"""The optimisers: one fit of an :class:`~.objective.Objective` from its start, with one set of seeds.

The continuum is deterministic and smooth: scipy's bounded trust-region least squares
(``least_squares``, trf) in the unit cube, Jacobian by forward differences. The CA's cost
is not smooth even with fixed seeds (a rule drawn in its event form gives a fresh
realisation for any change of its coefficient, and elsewhere a few flipped decisions
cascade), so for the CA a regression Gauss-Newton in a shrinking box
(:func:`regression_gauss_newton`), run twice. Either starts from the best point of a
Latin-hypercube scan (:func:`one_fit`).
"""

from __future__ import annotations

from typing import Dict, Optional, Sequence

import numpy as np

from .objective import Objective
from .parameters import values_at

_PASSES = 2            # regression Gauss-Newton passes of a CA fit (docs/fitting.md: why D came back low; 4 did not reach the all-three N_z = 20 optimum either)


def one_fit(objective: Objective, x0, scan: int, budget: int, h: float, run_seeds: Optional[Sequence[int]] = None,
            warm: bool = False, stop=None, passes: Optional[int] = None):
    """Scan, then the local method; the fit with one set of seeds: (u, message).

    ``warm``: x0 is already near the answer (the continuum's fit, or for a re-fit its own linearised
    step from the first fit's answer: ``warm.py``): no scan, and ``passes`` (default one) passes of the
    CA's local method, each shrinking faster once the minimum lies well inside its box. ``stop``: the
    CA's early stop (``warm.stop_rule``)."""
    kind = "objective" if run_seeds is None else "bootstrap"
    r0, _, refused0 = objective.evaluate(np.array(x0), kind, run_seeds)
    if refused0 is not None:
        raise ValueError(f"the model refuses the starting point {values_at(objective.plist, x0)}: {refused0}")
    # A space-filling scan (Latin hypercube, fixed seed) picks the start: the CA's cost is flat and
    # noisy far from the optimum, where a local method given a poor start stops early.
    u_start, c_start = np.array(x0, dtype=float), float(r0 @ r0)
    if scan > 0 and not warm:
        from scipy.stats import qmc

        for u in qmc.LatinHypercube(d=len(objective.plist), seed=0).random(scan):
            r, _, refused = objective.evaluate(u, "scan" if run_seeds is None else "bootstrap", run_seeds)
            if refused is None and float(r @ r) < c_start:
                u_start, c_start = u, float(r @ r)
    if objective.is_ca:
        return regression_passes(objective, u_start, budget, run_seeds, stop=stop, warm_start=warm,
                                 passes=passes or (1 if warm else _PASSES))
    return trust_region(objective, u_start, budget, h, run_seeds)


def regression_passes(objective: Objective, u0, budget: int, run_seeds=None, passes: int = _PASSES, stop=None,
                      warm_start: bool = False):
    """The CA's local fit: ``passes`` passes of the regression Gauss-Newton, each from the previous one's end.

    The second restarts with the full radius. One pass from a start along the
    k_s-D valley froze short of the minimum on the side it came from (the radius shrinks every
    iteration while the steps along the weakly curved valley are shortened by the noise floor of
    the curvature): measured on the segregation + mixing case of docs/fitting.md from the scan's
    start, D 16 % low with twice the linearised spread; the restart's +- radius points bracket the
    minimum, and both went away (docs/fitting.md). Every pass regresses on every run of its seeds in
    its box (the cache: the scan's, an earlier pass's, the continuum check's), not only its own; a pass
    that starts near the answer (every pass but a cold start's first) shrinks its box faster once the
    minimum lies well inside it (``settle``)."""
    kind = "objective" if run_seeds is None else "bootstrap"
    u1, msg = u0, ""
    for k in range(passes):
        u1, msg = regression_gauss_newton(lambda u: objective.evaluate(u, kind, run_seeds), u1, budget,
                                          pts=objective.runs(run_seeds), settle=k > 0 or warm_start, stop=stop)
    return u1, msg


def trust_region(objective: Objective, u0, budget: int, h: float, run_seeds=None):
    """The continuum's local fit: bounded trust-region least squares, forward-difference Jacobian."""
    from scipy.optimize import least_squares

    kind = "objective" if run_seeds is None else "bootstrap"
    sol = least_squares(lambda u: objective.evaluate(u, kind, run_seeds)[0], np.array(u0, dtype=float),
                        jac=lambda u: objective.jacobian(u, h, run_seeds), bounds=(0.0, 1.0), method="trf",
                        x_scale=1.0, xtol=1e-3, ftol=1e-4, gtol=1e-8, max_nfev=budget)
    return sol.x, str(sol.message)


def _evaluated(pts: Dict[tuple, Optional[np.ndarray]], evaluate, v):
    """The residuals at v (clipped to the cube), run once and kept in pts (None: refused)."""
    v = np.clip(v, 0.0, 1.0)
    key = tuple(np.round(v, 12))
    if key not in pts:
        r, _, refused = evaluate(v)
        pts[key] = None if refused is not None else r
    return pts[key]


def _box_step(pts, centre, rad):
    """The minimiser of the expected cost (``local_quadratic``) in the box of radius rad, and the
    number of points it was read from (the step is None with too few)."""
    from scipy.optimize import minimize

    A, b, n = local_quadratic(pts, centre, rad)
    if A is None:
        return None, n
    lo = np.maximum(-rad, -centre)
    hi = np.minimum(rad, 1.0 - centre)
    res = minimize(lambda d: 0.5 * d @ A @ d + b @ d, np.zeros(centre.size), jac=lambda d: A @ d + b,
                   method="L-BFGS-B", bounds=list(zip(lo, hi)))
    return res.x, n


def regression_gauss_newton(evaluate, u0, budget: int, radius: float = 0.2, smallest: float = 0.01,
                            pts: Optional[Dict[tuple, Optional[np.ndarray]]] = None, settle: bool = False, stop=None):
    """Minimise |r(u)|^2 on the unit cube for a noisy residual vector r (the CA's).

    Each iteration evaluates the centre and the 2p points centre +- radius along each
    axis, fits r ~ a + J (u - centre) by least squares to every point evaluated within
    the radius (so the noise of single runs averages out), and moves the centre to
    the minimiser of the expected cost in the box of that radius (``local_quadratic``).
    The radius shrinks every iteration, by 0.8, or by 0.95 when the step reached its
    edge, or with ``settle`` by 0.5 when the step stayed within a quarter of it (the box is
    then wider than the minimum needs). The answer is the last centre,
    the model's minimiser, not the best single evaluation (which favours lucky noise).
    ``pts``: runs already made with these seeds ({point: residuals or None}), read by the regression
    as its own (and the new runs are added to it). ``stop(regression, step)``: True ends the pass
    early (``warm.stop_rule``: the step below a fraction of the standard error). ``budget`` counts
    the new runs. Returns (centre, message).
    """
    u = np.clip(np.asarray(u0, dtype=float), 0.0, 1.0)
    p = u.size
    pts = {} if pts is None else pts
    made = [0]

    def run(v):
        made[0] += 1
        return evaluate(v)

    message = "evaluation budget used"
    for _ in range(100):
        if made[0] + 2 * p + 1 > budget:
            break
        _evaluated(pts, run, u)
        for i in range(p):
            for sgn in (1.0, -1.0):
                v = u.copy()
                v[i] += sgn * radius
                if 0.0 <= v[i] <= 1.0:
                    _evaluated(pts, run, v)
                else:   # at a bound: the mirrored point keeps two points on the axis
                    v[i] = u[i] - 2 * sgn * radius
                    if 0.0 <= v[i] <= 1.0:
                        _evaluated(pts, run, v)
        d, n = _box_step(pts, u, radius)
        if d is None:
            message = "too few admissible evaluations near the centre (the engine refused the others)"
            break
        centre = u
        u = np.clip(u + d, 0.0, 1.0)
        # The radius shrinks every iteration (faster when the step stays inside it): with a noisy cost a
        # ratio test cannot tell a good step from a lucky one, and a radius kept open lets noise-driven
        # steps random-walk the centre.
        edge = np.max(np.abs(d)) >= 0.99 * radius
        if stop is not None and not edge and stop(local_regression(pts, centre, radius), d):
            message = "the step fell below the early-stop fraction of the standard error"
            break
        radius *= 0.95 if edge else (0.5 if settle and np.max(np.abs(d)) < 0.25 * radius else 0.8)
        if radius < smallest:
            message = f"the trust radius fell below {smallest} of the range"
            break
    return u, message


def local_regression(pts, centre, rad):
    """Fit r ~ a + J (u - centre) to the evaluated points within rad of centre (max norm).

    Returns (a, J, M, noise, n): M = (X^T X)^-1 of the design and noise = the variance
    of each residual component about the fit (the diagonal of Sigma), from its residuals.
    """
    near = [(np.array(k), r) for k, r in pts.items() if r is not None
            and np.max(np.abs(np.array(k) - centre)) <= rad * (1 + 1e-9)]
    p = centre.size
    if len(near) < p + 1:
        return None, None, None, None, len(near)
    X = np.array([np.concatenate([[1.0], k - centre]) for k, _ in near])
    R = np.array([r for _, r in near])
    coef, *_ = np.linalg.lstsq(X, R, rcond=None)
    M = np.linalg.pinv(X.T @ X)
    dof = len(near) - p - 1
    noise = np.sum((R - X @ coef) ** 2, axis=0) / dof if dof > 0 else np.zeros(R.shape[1])
    return coef[0], coef[1:].T, M, noise, len(near)


def pooled_regression(sets, centre, rad):
    """``local_regression`` over the runs of several seed sets at once (``sets``: one {point: residuals}
    per set), each set its own intercept and all one J: with common random numbers a seed set's noise is
    nearly the same offset at nearby points, and the slope is the model's, so every fit's runs near the
    centre fix J, not only the first fit's. Returns (a of the first set, J, M, noise, n) with M the
    (1 + p)-square block of (X^T X)^-1 for that intercept and the slopes."""
    p = centre.size
    rows, R = [], []
    for k, pts in enumerate(sets):
        for key, r in pts.items():
            if r is not None and np.max(np.abs(np.array(key) - centre)) <= rad * (1 + 1e-9):
                dummy = np.zeros(len(sets))
                dummy[k] = 1.0
                rows.append(np.concatenate([dummy, np.array(key) - centre]))
                R.append(r)
    used = sorted({int(np.argmax(x[:len(sets)])) for x in rows})
    if len(rows) < len(used) + p + 1 or 0 not in used:
        return None, None, None, None, len(rows)
    X = np.array(rows)[:, used + list(range(len(sets), len(sets) + p))]
    R = np.array(R)
    coef, *_ = np.linalg.lstsq(X, R, rcond=None)
    M_all = np.linalg.pinv(X.T @ X)
    keep = [0] + list(range(len(used), len(used) + p))
    dof = len(rows) - len(used) - p
    noise = np.sum((R - X @ coef) ** 2, axis=0) / dof if dof > 0 else np.zeros(R.shape[1])
    return coef[0], coef[len(used):].T, M_all[np.ix_(keep, keep)], noise, len(rows)


def local_quadratic(pts, centre, rad):
    """The expected cost |a + J d|^2 / 2 as (A, b) of d^T A d / 2 + b^T d, corrected for noise.

    With a and J fitted by regression to noisy residuals, E[J^T J] = J_true^T J_true +
    tr(Sigma) M_ss and E[J^T a] = J_true^T a_true + tr(Sigma) M_s0 (the coefficients'
    covariance is M times Sigma): the noise inflates the curvature and would shorten
    every step (regression dilution). Both terms are removed, and A is kept positive.
    """
    a, J, M, noise, n = local_regression(pts, centre, rad)
    if a is None:
        return None, None, n
    tr = float(np.sum(noise))
    noise_level = tr * float(np.max(np.linalg.eigvalsh(M[1:, 1:])))
    return positive(J.T @ J - tr * M[1:, 1:], noise_level), J.T @ a - tr * M[1:, 0], n


def positive(A, noise_level=0.0):
    """A symmetric matrix with its eigenvalues raised to a floor: the size of the noise term that
    was removed (a curvature below it is not resolved at the regression's scale, and is taken to be
    that size), and at least 1e-9 of the largest."""
    w, V = np.linalg.eigh(0.5 * (A + A.T))
    floor = max(noise_level, 1e-9 * max(float(np.max(np.abs(w))), 1e-300))
    return (V * np.maximum(w, floor)) @ V.T


def sandwich(objective: Objective, r: np.ndarray, J: np.ndarray, M: np.ndarray, noise: np.ndarray):
    """The Gauss-Newton sandwich at residuals r with Jacobian J (for the CA a regression's, with its
    design's M and residual noise; zeros for the continuum): the per-residual variance V of each block,
    A = J^T J corrected for the regression's noise (before the floor and after), A^-1, the covariance
    A^-1 J^T V J A^-1 and the largest eigenvalue of M's slope block. Returns (V, A_raw, A, A_inv, cov, m_top)."""
    p = J.shape[1]
    dof = max(1, objective.n_obs - p)
    var = np.zeros(objective.n_res)
    for i, (name, data, _) in enumerate(objective.blocks):
        sel = objective.block_of == i
        c0_i = objective.reduced[name].c0 if name in objective.reduced else 0.0
        var[sel] = (np.sum(r[sel] ** 2) + c0_i) / data.size * objective.n_obs / dof
    # the regression's noise inflates J^T J and J^T V J by tr(Sigma) M and tr(V Sigma) M (see local_quadratic)
    m_top = float(np.max(np.linalg.eigvalsh(M[1:, 1:]))) if objective.is_ca else 0.0
    A_raw = J.T @ J - float(np.sum(noise)) * M[1:, 1:]
    A = positive(A_raw, float(np.sum(noise)) * m_top)
    A_inv = np.linalg.pinv(A)
    B = positive((J.T * var) @ J - float(np.sum(var * noise)) * M[1:, 1:], float(np.sum(var * noise)) * m_top)
    return var, A_raw, A, A_inv, A_inv @ B @ A_inv, m_top
