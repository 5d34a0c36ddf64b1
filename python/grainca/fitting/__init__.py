"""Fitting a scene's coefficients to measured row means and gradings (docs/fitting.md).

    result = grainca.fit("scene.toml", "measured.h5", {"segregation.k_s": (0.2, 5), "mixing.D": (1e-4, 0.05)})
    result.values, result.uncertainty, result.model, result.scene, result.figure("fit.png")
    python -m grainca fit scene.toml measured.h5 --param segregation.k_s=0.2:5 --param mixing.D=1e-4:0.05 -o out

The mismatch is a weighted least squares of two blocks, each a mean over its points:

    cost = w_m * mean_{t,z} ((sbar_model - sbar_obs) / <sbar_obs>)^2  +  w_g * mean_{t,z,s} (F_model - F_obs)^2

``<sbar_obs>`` is the mean of all observed row means (so the first block is a relative
error and both are dimensionless); ``F`` is the cumulative volume grading at the
observed sizes. Model values at observed heights are interpolated linearly between
row centres (clamped in the half rows at the walls), at observed times linearly
between the two engine steps around them. Per-point weights may replace ``w``.

The model is the CA (``grainca.Simulation``, in-process, with fixed seeds) or the
continuum solver ``grainca.continuum.solve`` where it accepts the scene. ``model="auto"``
chooses as ``grainca.advise`` does, the cheaper model whose measured error is within the
tolerance: it fits the continuum, runs the CA at the continuum's fitted values
(``check_seeds`` seeds) and keeps the continuum only if their difference is within the
requested tolerance or, by default, moves no coefficient by more than the standard error
the data's scatter leaves on it; else it fits the CA.

Optimiser. The continuum is deterministic and smooth: scipy's bounded trust-region
least squares (``least_squares``, trf) in a unit cube per coefficient (logarithmic
for a positive range of a decade or more), Jacobian by forward differences. The CA's
cost is not smooth even with fixed seeds: a rule drawn in its event form (swap or
break probability below 1/32: geometric gaps) gives a fresh realisation for any
change of its coefficient, and elsewhere a few flipped decisions cascade. So for the
CA: a Latin-hypercube scan picks the start, then a regression Gauss-Newton in a
shrinking box: the residual vector is fitted linearly to every run within the box,
the fit's noise is removed from its curvature (regression dilution would shorten
every step), and the centre moves to the minimiser of the expected cost. It runs
twice, the second pass from the first's end with the full box again (one pass froze
short of the minimum along the k_s-D valley: docs/fitting.md, why D came back low).
Fewer runs (``warm``): after the continuum (``"auto"``) the CA starts at the continuum's
CA-equivalent answer with no scan, and adopts the check's runs; the re-fits
start at their own linearised step from the first fit's answer; every pass reads every
run of its seeds in its box; and a pass stops when its step is below 0.25 of the standard
error its regression gives. ``FitResult.model_runs`` counts the runs.

Uncertainty (standard errors, see docs/fitting.md):
- ``curvature``: the Gauss-Newton sandwich ``A^-1 J^T V J A^-1`` (``A = J^T J``,
  ``V`` the residual variance of each block at the estimate, residuals taken as
  independent): how well the data, with their scatter about the model, fix the
  coefficients. The only term for the deterministic continuum.
- ``seeds`` (CA only): the CA fit is repeated with ``bootstrap`` fresh sets of
  seeds; the estimate is the mean of the fits and this term the standard error of
  that mean (their standard deviation / sqrt(fits)): the error the CA's own noise,
  correlated in z and t, leaves on it.
- ``data`` (CA only): the data's scatter moves every fit alike, so averaging fits
  does not remove it. With the data's scatter taken to be correlated like the CA's
  noise, its effect is a single fit's spread over seeds times
  ``sqrt(var_data / var_model)``, both variances measured at the estimate from the
  seed sets' residuals.
- ``model`` (continuum only): the shift of the estimate that the continuum's difference
  from the CA at the fitted values causes, ``(J^T J)^-1 J^T delta`` (one Gauss-Newton step
  of the CA from the continuum's answer), with its standard error over the check's runs;
  and its ``data`` term: one CA realisation's effect times ``sqrt(var_data / var_model)``.
The total is ``seeds`` (CA) or ``model`` (continuum) in quadrature with the larger of
``curvature`` and ``data`` (two estimates of the data's effect under different assumptions).
A CA direction not resolved above the noise gets a curvature term that reaches the bounds.

The package, one module per piece, in the order a fit uses them: ``observation``
(reading and checking the data), ``parameters`` (the coefficients and their unit
coordinates), ``problem`` (the checked arguments), ``sampling`` (the one rule by which
the CA is read at given times and heights, shared by ``observe``), ``models`` (the CA
and the continuum), ``reduction`` (the CA residuals' exact reduction), ``objective``
(the residuals, the cache of runs, the history and the notes), ``optimisers``,
``warm`` (the warm starts, the adopted runs and the early stop), ``uncertainty`` (the
terms above, the weak-direction profile among them), ``choice``
(the continuum's check and ``model="auto"``), ``run`` (the fit with one model) and
``result`` (``FitResult``).
"""

from __future__ import annotations

import time as _time
from typing import Mapping, Optional, Sequence, Tuple, Union

from ..scene import SceneLike
from . import problem as checks
from .choice import auto_choice, continuum_refusal
from .models import CAModel, ContinuumModel
from .observation import Observation, as_observation
from .parallel import check_workers
from .parameters import parse_params, start_point
from .result import FitResult
from .run import fit_model
from .sampling import observe
from .warm import continuum_start

__all__ = ["fit", "FitResult", "Observation", "as_observation", "observe"]


def fit(scene: SceneLike, observed, params: Mapping[str, Tuple[float, float]], *, model: str = "auto",
        seeds: Union[None, int, Sequence[int]] = None, weights=None, use: Optional[Sequence[str]] = None,
        bootstrap: int = 4, log_scale: Optional[Mapping[str, bool]] = None, start: Optional[Mapping] = None,
        jacobian_step: Optional[float] = None, scan: Optional[int] = None, max_evaluations: Optional[int] = None,
        threads: Optional[int] = 1, tolerance: Optional[float] = None, check_seeds: int = 8,
        workers: Optional[int] = None) -> FitResult:
    """Fit a scene's coefficients to observations.

    scene
        The base scene (path or dict); the coefficients not fitted, the lattice, the
        time step and the initial condition are taken from it.
    observed
        A grainca output file (read with ``grainca.open``), an ``.npz`` file, an xarray
        Dataset or a dict with ``time``, ``z`` and ``mean_size(time, z)``, and/or a
        grading: ``cdf(grading_time, grading_z, size)`` (cumulative fractions) or
        ``grading`` (cells per bin, the file's layout) with ``size`` (the bins' upper
        sizes); ``grading_time`` and ``grading_z`` default to ``time`` and ``z``.
    params
        ``{dotted scene key: (lo, hi)}``, e.g. ``{"segregation.k_s": (0.2, 5)}``.
    model
        ``"auto"``, ``"ca"`` or ``"continuum"``. ``"auto"`` chooses as ``grainca.advise``
        does, the cheaper model whose measured error is within the tolerance: it fits the
        continuum (where ``grainca.continuum.solve`` accepts the scene), measures the
        continuum's difference from the CA at the fitted values (``check_seeds`` CA runs),
        and keeps the continuum only if that difference is within ``tolerance`` or, by
        default, moves no coefficient by more than its standard error from the data's
        scatter; otherwise it fits the CA.
    tolerance
        For ``"auto"``: the relative L1 error of the row-mean size (advise's metric)
        the continuum must meet against the CA. Default: the tolerance implied by the
        data's noise (see above).
    check_seeds
        CA runs of the continuum's check (default 8; ``"auto"`` needs >= 2). For a
        continuum fit the shift the check measures enters the uncertainty as its
        ``model`` term; 0 omits the check (and the term) for ``model="continuum"``.
    seeds
        The CA's seeds (the model is the mean over them); default the scene's seed.
    weights
        ``{"mean_size": w, "grading": w}``, each a number or an array of the
        observations' shape (per-point weights). Default 1 and 1.
    use
        Which observations to fit: ``"mean_size"``, ``"grading"``. Default: the
        row means if given, and the gradings if given and comminution is on.
    bootstrap
        CA only: sets of fresh seeds for the seed term of the uncertainty (0: none).
    log_scale
        ``{key: bool}`` to force the scale of a coefficient; default logarithmic for
        ``lo > 0`` and ``hi / lo >= 10``.
    start
        ``{key: value}`` starting values; default the base scene's value where it lies
        inside the bounds, else the middle of the range (in the fitting coordinate).
    scan
        Points of the space-filling scan that picks the starting point of the local
        least squares (default 8 per coefficient; 0: start at ``start``).
    max_evaluations
        Budget of model runs of each local optimisation (default 30 per coefficient + 30; for the
        CA, of each of its two passes).
    jacobian_step
        In the unit coordinate: the continuum's forward-difference step (default
        0.01); for the CA (default 0.05) the axial points around the estimate, and
        half the radius of the regression, from which the curvature term is read.
    threads
        OpenMP threads of each CA run (default 1; the result does not depend on it).
    workers
        CA runs made at once, each on its own thread: the bootstrap's re-fits and the
        continuum check's runs, which do not depend on each other (default: the CPUs this
        process may use; ``workers * threads`` threads at most). The result, its history and
        its notes do not depend on it; only ``model_runs`` may count a few more CA runs
        where the engine refuses one of the check's (the others had started beside it).

    Bad input (unknown keys, bounds outside a key's admissible range, NaNs, sizes
    <= 0, times past the scene's end, ...) raises ``ValueError`` before any model run.
    """
    t_start = _time.perf_counter()
    # every argument checked, in this order, before any model runs
    base = checks.base_scene(scene)
    obs = as_observation(observed)
    checks.check_model_and_times(model, obs, base)
    plist = parse_params(base, params, log_scale or {})
    use_mean, use_grading = checks.blocks_used(obs, use, base, plist)
    w = checks.block_weights(weights, obs, use_mean, use_grading)
    seeds = checks.seed_list(seeds, base)
    checks.check_options(model, scan, bootstrap, tolerance, check_seeds)
    problem = checks.Problem(
        base=base, obs=obs, plist=plist, weights=w, use_mean=use_mean, use_grading=use_grading, seeds=seeds,
        check_seeds=checks.check_seed_list(seeds, check_seeds), x0=start_point(plist, base, start),
        bootstrap=int(bootstrap), scan=8 * len(plist) if scan is None else int(scan),
        budget=checks.budget(max_evaluations, plist), jacobian_step=checks.check_jacobian_step(jacobian_step),
        threads=threads, t_start=t_start, workers=check_workers(workers))
    checks.check_reachable_bounds(base, plist, threads)   # the first engine run: a Simulation at the top k_s
    reason = continuum_refusal(problem, model)            # a trial solve, where the continuum may be used
    ca = CAModel(obs, use_mean, use_grading, threads, problem.workers)   # one CA for the check and the fit: its runs are shared
    if model == "ca" or reason:
        return _counted(fit_model(problem, ca, "asked for" if model == "ca" else f"since {reason}"), ca)
    from .. import continuum

    cont = ContinuumModel(obs, use_mean, use_grading, continuum.solve)
    res_c = fit_model(problem, cont, "asked for" if model == "continuum" else "", ca=ca)
    if model == "continuum":
        return _counted(res_c, ca, cont)
    # model="auto": keep the cheaper continuum if its measured difference from the CA is within the tolerance
    ok, why = auto_choice(res_c, plist, tolerance)
    if ok:
        res_c.model_reason = f"since {why}"
        return _counted(res_c, ca, cont)
    # else the CA, from the continuum's CA-equivalent answer, with the check's runs (warm.py)
    res = fit_model(problem, ca, f"since {why}", warm_start=continuum_start(res_c.model_check, res_c.values, plist))
    res.model_check = res_c.model_check
    if res_c.model_check is not None:
        res.notes.append("the continuum's fit (not used): " + ", ".join(
            f"{k} = {v:.4g} +- {res_c.uncertainty[k]:.2g}" for k, v in res_c.values.items()))
    return _counted(res, ca, cont, res_c)


def _counted(res: FitResult, ca: CAModel, cont: Optional[ContinuumModel] = None,
             before: Optional[FitResult] = None) -> FitResult:
    """``res`` with the model runs of the whole call (the continuum's fit and check before a CA fit among
    them)."""
    reused = res.model_runs.get("reused", 0) + (before.model_runs.get("reused", 0) if before else 0)
    res.model_runs = {"ca": ca.runs, "continuum": cont.runs if cont is not None else 0, "reused": reused,
                      "adopted": res.model_runs.get("adopted", 0)}
    return res
