"""grainca.fit on several cores (fitting/parallel.py): the bootstrap's re-fits and the continuum
check's runs at once, with every number of the answer that of one worker, and Ctrl-C still
stopping a fit whose runs are in worker threads."""

from __future__ import annotations

import os
import signal
import threading

import numpy as np
import pytest

import grainca
from grainca.fitting import models, parallel
from grainca.fitting.sampling import record
from test_fit import SEG, TIMES, synthetic

PARAMS = {"segregation.k_s": (0.2, 5.0), "mixing.D": (1e-3, 0.2)}


def _fields(res):
    return {k: getattr(res, k) for k in ("values", "uncertainty", "interval", "uncertainty_parts", "uncertainty_method",
                                         "model", "history", "notes", "bootstrap_fits", "n_evaluations",
                                         "model_runs", "model_check", "scene_text", "cost")}


def _same(a, b, path="result"):
    # exact equality, through the arrays and dicts a FitResult holds
    if isinstance(a, dict):
        assert isinstance(b, dict) and a.keys() == b.keys(), path
        for k in a:
            _same(a[k], b[k], f"{path}[{k!r}]")
    elif isinstance(a, (list, tuple)):
        assert isinstance(b, (list, tuple)) and len(a) == len(b), path
        for i, (x, y) in enumerate(zip(a, b)):
            _same(x, y, f"{path}[{i}]")
    elif isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
        assert np.array_equal(np.asarray(a), np.asarray(b)), path
    else:
        assert a == b or (a != a and b != b), (path, a, b)   # NaN equals NaN here


def test_a_fit_on_two_workers_is_the_fit_on_one_and_its_runs_overlap(monkeypatch):
    # "auto" fits the continuum, checks it with 8 CA runs (on the workers) and, the tolerance being out
    # of reach, fits the CA with two re-fits (on the workers). Every number, the history of every run in
    # order and the notes must be those of the one-worker fit. The first two runs made in worker threads
    # meet at a barrier: with runs one after the other it would never fill (its timeout only guards
    # against a hang: a run starts as soon as its task is submitted, on any machine).
    obs = synthetic(SEG, seed=101, nx=400, times=TIMES[::2])
    one = grainca.fit(SEG, obs, PARAMS, model="auto", bootstrap=2, workers=1, tolerance=1e-9)
    assert one.model == "ca" and len(one.bootstrap_fits) == 2

    meet = threading.Barrier(2, timeout=600)
    lock = threading.Lock()
    seen = {"threads": set(), "met": 0}
    real = models.record

    def spied(*a, **k):
        name = threading.current_thread().name
        if name.startswith("grainca-fit"):
            with lock:
                seen["threads"].add(name)
                first_two = seen["met"] < 2
                seen["met"] += 1
            if first_two:
                meet.wait()
        return real(*a, **k)

    monkeypatch.setattr(models, "record", spied)
    two = grainca.fit(SEG, obs, PARAMS, model="auto", bootstrap=2, workers=2, tolerance=1e-9)
    assert len(seen["threads"]) == 2 and seen["met"] > 2
    _same(_fields(one), _fields(two))


def test_workers_are_checked_before_any_run():
    obs = synthetic(SEG, seed=101, nx=200, times=TIMES[::4])
    for bad in (0, -1, 2.5, True, "2"):
        with pytest.raises(ValueError, match=r"workers must be a whole number from 1 to 4096 \(got "):
            grainca.fit(SEG, obs, PARAMS, model="ca", workers=bad)
    assert parallel.check_workers(None) == parallel.default_workers() >= 1


def _long_sim():
    sc = {"lattice": {"nz": 20, "nx": 2000, "seed": 3}, "time": {"dt": 0.001, "end": 1e6},
          "initial": {"kind": "bidisperse", "small": 0.5, "large": 1.0, "fraction_small": 0.5},
          "segregation": {"k_s": 1.0}, "mixing": {"D": 0.01}}
    return grainca.Simulation(sc, threads=1)


def test_a_run_in_a_worker_ends_when_the_fit_is_stopped():
    # A worker's run does not see Ctrl-C (only the main thread does); it polls the stop event.
    sim, stop, started = _long_sim(), threading.Event(), threading.Event()
    real_run = sim.run

    def run(*a, progress=None, **k):
        def poll(n, t):
            started.set()
            return progress(n, t)
        return real_run(*a, progress=poll, **k)

    sim.run = run
    box = {}

    def work():
        try:
            record(sim, np.array([10 ** 8]), np.array([], dtype=np.int64), None, stop)
        except KeyboardInterrupt as e:
            box["stopped"] = e

    t = threading.Thread(target=work)
    t.start()
    started.wait()
    stop.set()
    t.join()
    assert "stopped" in box and 0 < sim.steps < 10 ** 8
    with pytest.raises(KeyboardInterrupt):      # a stopped fit starts no new run
        record(_long_sim(), np.array([10]), np.array([], dtype=np.int64), None, stop)


def test_ctrl_c_during_the_workers_runs_stops_every_run_and_is_raised():
    # SIGINT to this process while the main thread waits on the workers' long runs: the interrupt is
    # raised in the main thread, the stop event set, and the runs end long before their end.
    stop = threading.Event()
    sims = [_long_sim(), _long_sim()]
    polled = threading.Semaphore(0)

    def task(i):
        sim = sims[i]
        real_run = sim.run

        def run(*a, progress=None, **k):
            def poll(n, t):
                polled.release()
                return progress(n, t)
            return real_run(*a, progress=poll, **k)

        sim.run = run
        if i == 0:
            polled.acquire()          # both runs under way (each has polled once)
            polled.acquire()
            os.kill(os.getpid(), signal.SIGINT)
        return record(sim, np.array([10 ** 8]), np.array([], dtype=np.int64), None, stop)

    old = signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        with pytest.raises(KeyboardInterrupt):
            parallel.ordered_map(task, [0, 1], 2, stop)
    finally:
        signal.signal(signal.SIGINT, old)
    assert stop.is_set()
    # the run that was under way stopped part-way; the signalling task's own run stopped at once or soon
    assert 0 < sims[1].steps < 10 ** 8 and sims[0].steps < 10 ** 8
