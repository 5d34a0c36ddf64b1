"""The NumPy yardstick must do the same work as the engine, or the ratio to it means
nothing: exact invariants, and event drawing against dense drawing. Small and fast;
nothing here looks at a clock. Run: python -m pytest benchmarks/test_numpy_rules.py"""

import os
import sys

import numpy as np
import pytest

sys.path.insert(0, os.path.dirname(__file__))

from numpy_rules import NumpySimulation  # noqa: E402


def scene(nz=8, nx=64, dt=0.01, **rules):
    sc = {"lattice": {"nz": nz, "nx": nx, "seed": 5}, "time": {"dt": dt},
          "initial": {"kind": "powerlaw", "alpha": -2.0}}
    sc.update(rules)
    return sc


@pytest.mark.parametrize("events", [False, True])
@pytest.mark.parametrize("nz", [7, 8])
def test_segregation_and_mixing_keep_each_columns_multiset(events, nz):
    sim = NumpySimulation(scene(nz=nz, dt=0.05, segregation={"k_s": 1.0}, mixing={"D": 0.01}), events=events)
    before = np.sort(sim.s, axis=0)
    sim.run(30)
    assert sim.segregation_swaps > 0 and sim.mixing_swaps > 0
    np.testing.assert_array_equal(np.sort(sim.s, axis=0), before)


@pytest.mark.parametrize("events", [False, True])
def test_comminution_only_shrinks_eligible_cells(events):
    sim = NumpySimulation(scene(dt=0.5, comminution={"k_b": 1.0, "beta": 0.2}), events=events)
    for _ in range(5):
        old = sim.s.copy()
        sbar = 0.5 * (np.roll(old, 1, axis=1) + np.roll(old, -1, axis=1))
        eligible = np.abs(old - sbar) <= 0.2 * old
        assert sim.step()
        changed = sim.s != old
        assert changed.any()
        assert not (changed & ~eligible).any()  # synchronous: judged on the start-of-step state
        assert np.all(sim.s[changed] < old[changed]) and np.all(sim.s > 0)


def test_event_drawn_comminution_judges_candidates_on_the_start_of_step_state():
    # With other rules on, event drawing judges eligibility at the candidates only.
    sim = NumpySimulation(scene(dt=0.5, comminution={"k_b": 1.0, "beta": 0.2}, mixing={"D": 1e-4}), events=True)
    for _ in range(5):
        old = sim.s.copy()
        sbar = 0.5 * (np.roll(old, 1, axis=1) + np.roll(old, -1, axis=1))
        eligible = np.abs(old - sbar) <= 0.2 * old
        assert sim.comminute(None) > 0
        changed = sim.s != old
        assert not (changed & ~eligible).any()
        assert np.all(sim.s[changed] < old[changed]) and np.all(sim.s > 0)


def test_closed_comminution_reaches_an_absorbing_state():
    sim = NumpySimulation(scene(nz=1, nx=200, dt=0.5, comminution={"k_b": 1.0, "beta": 0.05}))
    sim.run_to_absorbing()
    assert sim.absorbing() and not sim.step()


def test_segregation_raises_large_cells():
    sim = NumpySimulation(scene(nz=10, nx=400, dt=0.01, segregation={"k_s": 1.0}))
    sim.run(50)
    m = sim.row_mean()
    assert m[-1] > m[0]


@pytest.mark.parametrize("rule", ["mixing", "segregation", "comminution", "full"])
def test_event_drawing_makes_as_many_events_as_dense_drawing(rule):
    # The same law, different bits: mean event counts agree to a few standard errors.
    tables = {"mixing": {"mixing": {"D": 0.001}},
              "segregation": {"segregation": {"k_s": 1.0}},
              "comminution": {"comminution": {"k_b": 1.0, "beta": 0.2}},
              "full": {"comminution": {"k_b": 1.0, "beta": 0.2}, "segregation": {"k_s": 1.0},
                       "mixing": {"D": 0.001}}}[rule]
    counts = {}
    for events in (False, True):
        total = 0
        for seed in range(20):
            sim = NumpySimulation(scene(nz=20, nx=500, dt=0.002, **tables), events=events, seed=seed)
            sim.run(1)
            total += sim.mixing_swaps + sim.segregation_swaps + sim.crushes
        counts[events] = total
    assert counts[False] > 100
    assert abs(counts[True] - counts[False]) < 5 * np.sqrt(counts[False])
