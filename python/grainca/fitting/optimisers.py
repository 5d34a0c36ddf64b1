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


def one_fit(objective: Objective, x0, scan: int, budget: int, h: float, run_seeds: Optional[Sequence[int]] = None):
    """Scan, then the local method; the fit with one set of seeds: (u, message)."""
    kind = "objective" if run_seeds is None else "bootstrap"
    r0, _, refused0 = objective.evaluate(np.array(x0), kind, run_seeds)
    if refused0 is not None:
        raise ValueError(f"the model refuses the starting point {values_at(objective.plist, x0)}: {refused0}")
    # A space-filling scan (Latin hypercube, fixed seed) picks the start: the CA's cost is flat and
    # noisy far from the optimum, where a local method given a poor start stops early.
    u_start, c_start = np.array(x0, dtype=float), float(r0 @ r0)
    if scan > 0:
        from scipy.stats import qmc

        for u in qmc.LatinHypercube(d=len(objective.plist), seed=0).random(scan):
            r, _, refused = objective.evaluate(u, "scan" if run_seeds is None else "bootstrap", run_seeds)
            if refused is None and float(r @ r) < c_start:
                u_start, c_start = u, float(r @ r)
    if objective.is_ca:
        return regression_passes(objective, u_start, budget, run_seeds)
    return trust_region(objective, u_start, budget, h, run_seeds)


def regression_passes(objective: Objective, u0, budget: int, run_seeds=None):
    """The CA's local fit: two passes of the regression Gauss-Newton, the second from the first's end.

    The second restarts with the full radius and its own runs. One pass from a start along the
    k_s-D valley froze short of the minimum on the side it came from (the radius shrinks every
    iteration while the steps along the weakly curved valley are shortened by the noise floor of
    the curvature): measured on the segregation + mixing case of docs/fitting.md from the scan's
    start, D 16 % low with twice the linearised spread; the restart's +- radius points bracket the
    minimum, and both went away (docs/fitting.md)."""
    kind = "objective" if run_seeds is None else "bootstrap"
    u1, msg = u0, ""
    for _ in range(_PASSES):
        u1, msg = regression_gauss_newton(lambda u: objective.evaluate(u, kind, run_seeds), u1, budget)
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


def regression_gauss_newton(evaluate, u0, budget: int, radius: float = 0.2, smallest: float = 0.01):
    """Minimise |r(u)|^2 on the unit cube for a noisy residual vector r (the CA's).

    Each iteration evaluates the centre and the 2p points centre +- radius along each
    axis, fits r ~ a + J (u - centre) by least squares to every point evaluated within
    the radius (so the noise of single runs averages out), and moves the centre to
    the minimiser of the expected cost in the box of that radius (``local_quadratic``).
    The radius shrinks every iteration, by 0.8, or by 0.95 when the step reached its
    edge. The answer is the last centre,
    the model's minimiser, not the best single evaluation (which favours lucky noise).
    Returns (centre, message).
    """
    u = np.clip(np.asarray(u0, dtype=float), 0.0, 1.0)
    p = u.size
    pts: Dict[tuple, Optional[np.ndarray]] = {}
    message = "evaluation budget used"
    for _ in range(100):
        if len(pts) + 2 * p + 1 > budget:
            break
        _evaluated(pts, evaluate, u)
        for i in range(p):
            for sgn in (1.0, -1.0):
                v = u.copy()
                v[i] += sgn * radius
                if 0.0 <= v[i] <= 1.0:
                    _evaluated(pts, evaluate, v)
                else:   # at a bound: the mirrored point keeps two points on the axis
                    v[i] = u[i] - 2 * sgn * radius
                    if 0.0 <= v[i] <= 1.0:
                        _evaluated(pts, evaluate, v)
        d, n = _box_step(pts, u, radius)
        if d is None:
            message = "too few admissible evaluations near the centre (the engine refused the others)"
            break
        u = np.clip(u + d, 0.0, 1.0)
        # The radius shrinks every iteration (faster when the step stays inside it): with a noisy cost a
        # ratio test cannot tell a good step from a lucky one, and a radius kept open lets noise-driven
        # steps random-walk the centre.
        radius *= 0.95 if np.max(np.abs(d)) >= 0.99 * radius else 0.8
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
