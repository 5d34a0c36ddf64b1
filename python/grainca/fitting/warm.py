"""Fewer CA runs for the same fit (issue 27): warm starts, runs reused, and the early stop.

A CA fit is five fits of the same problem with independent seed sets (the first and the
bootstrap's re-fits), each once a scan and two passes of the regression Gauss-Newton from the
same cold start, and most of its runs were spent finding again what was known already:

- **The continuum's answer.** Where the continuum takes the scene (``choice.continuum_refusal``:
  row means, or gradings of a two-size mixture; no ``[cycles]``, neighbour means or array starts),
  ``model="auto"`` has fitted it and measured, with ``check_seeds`` CA runs at its estimate u_C, the
  shift to the CA's own estimate (``choice.continuum_check``). The CA's first fit starts at that
  CA-equivalent estimate, u_C - shift (:func:`continuum_start`), with no scan (it is there to find
  the valley from afar) but still two passes: the start can lie along the k_s-D valley, where one
  pass froze short, and every re-fit starts from this fit's answer, so a shortfall here would be
  shared by all five fits, which the seeds term cannot see (measured: one pass left D 21 % low on
  the segregation + mixing case, against 15 % with the old cold fits). The check's runs are the CA's at u_C with the fit's seed sets
  (``problem.check_seed_list``: the fit's seeds, then the next ones up, which are the bootstrap's),
  so they enter the CA fit's cache (:func:`adopt_check_runs`) and its regressions.
- **The first fit's answer, for the re-fits.** A re-fit with fresh seeds differs from the first fit
  by the model's noise only: it starts at its own linearised step from the first fit's answer,
  ``u_1 - A^-1 (b + J^T (r_k - r_1))`` (the first fit's noise-corrected quadratic there, and the
  difference of the two seed sets' residuals at u_1; :func:`refit_start`), with no scan and one pass
  at the full radius (so that it can move as far as a cold fit's last pass, and is not held to the
  first fit's answer: its spread over seeds is the ``seeds`` term).
- **Runs in the box.** Every pass regresses on every run of its seed set within its box (the scan's,
  an earlier pass's, the check's), not only on its own (``optimisers.regression_passes``).
- **The early stop** (:func:`stop_rule`): a pass ends when its step stays inside its box and moves
  no coefficient by more than ``STOP_FRACTION`` of its standard error, read from the pass's own
  regression as the curvature term (the data's scatter through the sandwich), where that regression
  resolves the curvature in every direction (not on a plateau, where every step is short). That term is one of
  those the reported total combines (the total is at least it), so the fit stops only when what is
  left to move is below a quarter of what the result says it does not know: even if every one of
  the five fits stopped short by that much in the same direction, a 95 % interval (+- 2.78 se over
  five fits) would hold the answer of fits run to the end with 94-95 % probability (a normal centred
  0.25 se off: P(|Z + 0.25| < 1.96) = 0.943), and an independent shortfall per fit adds at most
  0.25^2 / 5 = 1.3 % to the variance of their mean.
"""

from __future__ import annotations

from typing import Optional, Sequence

import numpy as np

from .objective import Objective
from .optimisers import local_quadratic, local_regression, sandwich

STOP_FRACTION = 0.25     #: a pass stops when its step is below this fraction of every coefficient's se


def continuum_start(model_check: Optional[dict], values: dict, plist) -> Optional[np.ndarray]:
    """The CA fit's start from the continuum's fit (a FitResult's ``values`` and ``model_check``): the
    check's CA-equivalent estimate u_C - shift in the unit cube, or u_C without a check; None if the
    continuum has no answer."""
    if values is None:
        return None
    u_c = np.array([p.to_unit(values[p.key]) for p in plist])
    if model_check is not None:
        u_c = u_c - np.asarray(model_check["shift_unit"], dtype=float)
    return np.clip(u_c, 0.0, 1.0)


def adopt_check_runs(objective: Objective, ca) -> int:
    """Enter the continuum check's CA runs (kept by the CAModel ``ca`` with their scenes) in the CA
    objective's cache, each under its point and seed; returns how many."""
    n = 0
    for scene, seed, m, g in ca.kept:
        table_values = [scene[p.key.split(".")[0]][p.key.split(".")[1]] for p in objective.plist]
        u = np.array([p.to_unit(v) for p, v in zip(objective.plist, table_values)])
        objective.adopt(u, [seed], m, g)
        n += 1
    ca.kept = []
    return n


def stop_rule(objective: Objective):
    """The early stop of a CA pass: ``stop(regression, step)`` is True when every coefficient's step is
    below STOP_FRACTION of its curvature standard error at the pass's centre (the sandwich of the
    regression the step came from: its intercept as the residuals there, its slopes as J)."""
    p = len(objective.plist)

    def stop(regression, d) -> bool:
        a, J, M, noise, n = regression
        if a is None or n < 2 * p + 2:       # too few runs in the box to read a standard error from
            return False
        _, A_raw, _, _, cov, m_top = sandwich(objective, a, J, M, noise)
        # Only where the box resolves the curvature in every direction above the regression's noise (the
        # test curvature_term applies): on a plateau the floored curvature makes every step short and every
        # standard error long, and stopping there would stop far from the minimum.
        if float(np.min(np.linalg.eigvalsh(0.5 * (A_raw + A_raw.T)))) <= float(np.sum(noise)) * m_top:
            return False
        se = np.sqrt(np.clip(np.diag(cov), 0.0, None))
        return bool(np.all(np.abs(d) <= STOP_FRACTION * se))

    return stop


def refit_start(objective: Objective, u_main, run_seeds: Sequence[int], h: float, radius: float = 0.2):
    """A re-fit's start: its own linearised step from the first fit's answer ``u_main``,
    -A^-1 (b + J^T (r_k - r_1)), with A, b the first fit's noise-corrected quadratic over its runs within
    2h of u_main, and r_k - r_1 the difference of the two seed sets' residuals at u_main (the first fit's
    run there is shared by every re-fit; the re-fit's is its first). Clipped to the radius of its pass;
    u_main itself where there is no quadratic or a run is refused."""
    u_main = np.asarray(u_main, dtype=float)
    A, b, _ = local_quadratic(objective.runs(), u_main, 2 * h)
    if A is None:
        return u_main
    _, J, _, _, _ = local_regression(objective.runs(), u_main, 2 * h)
    r1, _, ref1 = objective.evaluate(u_main, "objective")
    rk, _, refk = objective.evaluate(u_main, "bootstrap", run_seeds)
    if ref1 is not None or refk is not None:
        return u_main
    d = -np.linalg.pinv(A) @ (b + J.T @ (rk - r1))
    return np.clip(u_main + np.clip(d, -radius, radius), 0.0, 1.0)
