"""grainca.fit in fewer model runs (issue 27): the runs counted, the cache's reuse, the warm starts from the
continuum and the early stop (grainca/fitting/warm.py, docs/fitting.md)."""

from __future__ import annotations

import math
import threading

import numpy as np
import pytest

import grainca
from grainca.fitting import models, warm
from test_fit import SEG, TIMES, synthetic

PARAMS = {"segregation.k_s": (0.2, 5.0), "mixing.D": (1e-3, 0.2)}
START = {"segregation.k_s": 2.5, "mixing.D": 0.005}

# The CA runs grainca 0.2.0 (main f3ab5a5, before issue 27) made for the two calls below: measured with that
# code (a fixed-seed fit is deterministic: these are its n_evaluations, plus the continuum check's 8 runs for
# "auto"). Every one of its fits began with a scan of 1 + 16 runs and ran two passes on its own runs.
OLD_RUNS_CA = 475
OLD_RUNS_AUTO = 475 + 8


@pytest.fixture
def engine_runs(monkeypatch):
    """Every engine run of the CA model (models.record: one per seed), counted from outside the fitter."""
    count = [0]
    real = models.record
    lock = threading.Lock()    # the runs may be in worker threads (fitting/parallel.py)

    def record(*a, **k):
        with lock:
            count[0] += 1
        return real(*a, **k)

    monkeypatch.setattr(models, "record", record)
    return count


def _recovered(res, se_fraction=0.25):
    # as test_fit's recovery tests: the truth within 3 reported se (0.3 % to fail per coefficient if the se is
    # calibrated), and the se small enough for that to mean something
    for key, truth in (("segregation.k_s", 1.0), ("mixing.D", 0.05)):
        v, se = res.values[key], res.uncertainty[key]
        assert 0 < se < se_fraction * truth and abs(v - truth) <= 3 * se, (key, v, se)


def test_the_fitter_counts_its_runs_and_reuses_them_across_the_fits(engine_runs):
    # The re-fits start at their own linearised step from the first fit's answer (no scan, one pass), every
    # pass reads the runs of its seeds already made, and the first fit's run at its answer is made once for
    # every re-fit: fewer runs than the old code's, most of all in the re-fits, whose cold starts repeated
    # the first fit's scan.
    obs = synthetic(SEG, seed=101, nx=400, times=TIMES[::2])
    res = grainca.fit(SEG, obs, PARAMS, model="ca", start=START, bootstrap=2)
    runs = res.model_runs
    assert runs["ca"] == engine_runs[0], "the counter the result exposes is every engine run"
    assert runs["continuum"] == 0 and runs["adopted"] == 0
    assert runs["reused"] > 0, "the first fit's run at its answer serves every re-fit"
    assert res.n_evaluations == runs["ca"], "history holds every run, and only runs"
    assert runs["ca"] < OLD_RUNS_CA
    _recovered(res)


def test_auto_starts_the_ca_from_the_continuum_and_adopts_the_checks_runs(engine_runs):
    # "auto" fits the continuum, checks it with 8 CA runs at its estimate (seeds 1..8: the fit's and its
    # re-fits' among them), finds it too far from the CA here (test_fit) and fits the CA: from the check's
    # CA-equivalent estimate, with no scan, one pass, and the check's runs in its cache.
    obs = synthetic(SEG, seed=101, nx=400, times=TIMES[::2])
    res = grainca.fit(SEG, obs, PARAMS, start=START, bootstrap=2)
    assert res.model == "ca" and res.model_check is not None
    runs = res.model_runs
    assert runs["ca"] == engine_runs[0] and runs["continuum"] > 0
    assert runs["adopted"] == 8
    # the CA fit's own runs and the check's 8 are every engine run
    assert runs["ca"] == res.n_evaluations + 8
    # no scan: the CA fit's history has none (the old code's began with 1 + 16 scan runs per fit)
    assert not any(h["kind"] == "scan" for h in res.history)
    assert runs["ca"] < OLD_RUNS_AUTO
    _recovered(res)


def test_the_early_stop_moves_the_answer_by_less_than_its_standard_error(monkeypatch):
    # The same fit with the early stop and without it (STOP_FRACTION = 0: no step is ever that small), same
    # seeds. The stop ends a pass when the step is below 0.25 of the curvature se, which is at most the total
    # se the fit reports; what the pass would still have done is at most about that step per fit, and the
    # estimate is the mean over the fits. So the two answers must agree to within one reported se in the
    # fitting coordinate (ln here: both keys are log-scaled), four times the design's bound, while the early
    # stop must save runs (or it was not tested). Row means at three heights only: a weakly determined fit
    # (se of 8-12 % in k_s), where the stop fires; with all 20 rows the curvature se is below the steps the
    # noise leaves at the smallest radius and the pass ends on its radius floor, as before.
    full_obs = synthetic(SEG, seed=101, nx=400, times=TIMES[::2])
    z = np.array([0.1, 0.5, 0.9])
    obs = {"time": full_obs["time"], "z": z,
           "mean_size": np.array([np.interp(z, full_obs["z"], row) for row in full_obs["mean_size"]])}
    kw = dict(model="ca", start=START, bootstrap=2)
    early = grainca.fit(SEG, obs, PARAMS, **kw)
    assert "early-stop" in early.message
    monkeypatch.setattr(warm, "STOP_FRACTION", 0.0)
    full = grainca.fit(SEG, obs, PARAMS, **kw)
    assert early.model_runs["ca"] < full.model_runs["ca"]
    for key, truth in (("segregation.k_s", 1.0), ("mixing.D", 0.05)):
        se_ln = full.uncertainty[key] / full.values[key]
        assert abs(math.log(early.values[key]) - math.log(full.values[key])) <= se_ln, (
            key, early.values[key], full.values[key], full.uncertainty[key])
        # and the truth within 3 of the early fit's own reported se (0.3 % to fail if calibrated)
        assert abs(early.values[key] - truth) <= 3 * early.uncertainty[key], (key, early.values[key])
