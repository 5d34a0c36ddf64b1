"""The engine against a plain Python implementation of docs/model.md fed the same
draws: every cell, every step, exactly (np.array_equal on float64)."""

import os
import re

import numpy as np
import pytest

import grainca
import reference
from conftest import REPO, scene

POLY = {"kind": "powerlaw", "alpha": -2.0}
BI = {"kind": "bidisperse", "small": 0.5, "large": 1.0, "fraction_small": 0.5}

CASES = {
    "comminution": scene(lattice={"nz": 3, "nx": 13, "seed": 4}, comminution={"k_b": 5.0, "beta": 0.3}),
    "comminution-n2-inclined-literal": scene(lattice={"nz": 4, "nx": 11, "seed": 9}, shear={"profile": "inclined"},
                                             comminution={"k_b": 20.0, "beta": 0.4, "neighbourhood": 2},
                                             rates={"conversion": "literal"}, time={"dt": 0.04, "end": 1.0}),
    "segregation-row": scene(lattice={"nz": 9, "nx": 10, "seed": 2}, initial=BI, segregation={"k_s": 1.0},
                             time={"dt": 0.02, "end": 1.0}),
    # seed 4: with seed 3 the event layout happens to swap nothing in 12 steps on 8 x 7
    "segregation-row-literal-poly": scene(lattice={"nz": 8, "nx": 7, "seed": 4}, initial=POLY,
                                          segregation={"k_s": 0.5}, rates={"conversion": "literal"},
                                          time={"dt": 0.01, "end": 1.0}),
    "segregation-x": scene(lattice={"nz": 7, "nx": 9, "seed": 5}, initial=POLY,
                           segregation={"k_s": 1.0, "mean": "x-neighbours"}, time={"dt": 0.01, "end": 1.0}),
    "segregation-z-custom-shear": scene(lattice={"nz": 6, "nx": 5, "seed": 6}, initial=POLY,
                                        shear={"profile": [1.0, 0.5, -0.2, 0.0, 2.0, 1.0]},
                                        segregation={"k_s": 3.0, "mean": "z-neighbours"}, time={"dt": 0.01, "end": 1.0}),
    "mixing": scene(lattice={"nz": 7, "nx": 6, "seed": 7}, initial=BI, mixing={"D": 0.01}),
    "mixing-wide": scene(lattice={"nz": 5, "nx": 133, "seed": 7}, initial=POLY, mixing={"D": 0.02}),
    "mixing-sparse": scene(lattice={"nz": 6, "nx": 300, "seed": 7}, initial=POLY, mixing={"D": 0.02},
                           time={"dt": 0.01, "end": 1.0}),
    # lam = 0.9: the literal dense path (lam = 1 is refused)
    "mixing-literal-dense": scene(lattice={"nz": 8, "nx": 9, "seed": 7}, initial=POLY, mixing={"D": 1.40625},
                                  rates={"conversion": "literal"}),
    "comminution-open-dense": scene(lattice={"nz": 4, "nx": 70, "seed": 3}, comminution={"k_b": 5.0, "beta": 0.3},
                                    mixing={"D": 0.01}),
    "all-three": scene(lattice={"nz": 8, "nx": 12, "seed": 8}, comminution={"k_b": 3.0, "beta": 0.3},
                       segregation={"k_s": 1.0}, mixing={"D": 0.005}, time={"dt": 0.01, "end": 1.0}),
    # Segregation too fast for dt: steps split into k > 1 sub-steps (SUBSTEPPED asserts it).
    "substeps-row": scene(lattice={"nz": 9, "nx": 70, "seed": 2}, initial=POLY, segregation={"k_s": 3.0},
                          time={"dt": 0.02, "end": 1.0}),
    "substeps-row-literal-cmax": scene(lattice={"nz": 8, "nx": 7, "seed": 3}, initial=BI,
                                       segregation={"k_s": 2.0, "c_max": 0.05}, rates={"conversion": "literal"},
                                       time={"dt": 0.01, "end": 1.0}),
    "substeps-z": scene(lattice={"nz": 6, "nx": 5, "seed": 6}, initial=POLY,
                        shear={"profile": [1.0, 0.5, -0.2, 0.0, 2.0, 1.0]},
                        segregation={"k_s": 30.0, "mean": "z-neighbours", "c_max": 0.1}, time={"dt": 0.01, "end": 1.0}),
    "substeps-all-three": scene(lattice={"nz": 8, "nx": 12, "seed": 8}, comminution={"k_b": 3.0, "beta": 0.3},
                                segregation={"k_s": 4.0}, mixing={"D": 0.005}, time={"dt": 0.02, "end": 1.0}),
    # The event layout (segregation.draws = "auto") with small bounds, where pair-rows are
    # drawn by events, and with bounds on both sides of 1/16 in one run (EVENTS asserts it).
    "events-row-poly": scene(lattice={"nz": 8, "nx": 300, "seed": 11}, initial=POLY, segregation={"k_s": 1.0},
                             time={"dt": 0.003, "end": 0.999}),
    "events-row-literal-shear": scene(lattice={"nz": 7, "nx": 200, "seed": 12}, initial=BI,
                                      shear={"profile": [1.0, 0.2, 0.0, -1.0, 2.0, 0.5, 1.0]},
                                      segregation={"k_s": 1.0}, rates={"conversion": "literal"},
                                      time={"dt": 0.005, "end": 1.0}),
    "events-mixed-bounds-all-three": scene(lattice={"nz": 10, "nx": 150, "seed": 13}, initial=POLY,
                                           shear={"profile": [0.1, 0.1, 0.1, 0.1, 0.1, 3.0, 3.0, 3.0, 3.0, 3.0]},
                                           comminution={"k_b": 3.0, "beta": 0.3}, segregation={"k_s": 1.0},
                                           mixing={"D": 0.001}, time={"dt": 0.005, "end": 1.0}),
    "events-substeps": scene(lattice={"nz": 9, "nx": 70, "seed": 2}, initial=POLY, segregation={"k_s": 3.0, "c_max": 0.02},
                             time={"dt": 0.004, "end": 1.0}),
    # The dense layout (grainca <= 0.2.0, what a stored scene without segregation.draws means).
    "dense-segregation-row": scene(lattice={"nz": 9, "nx": 10, "seed": 2}, initial=BI,
                                   segregation={"k_s": 1.0, "draws": "dense"}, time={"dt": 0.02, "end": 1.0}),
    "dense-segregation-row-literal-poly": scene(lattice={"nz": 8, "nx": 7, "seed": 3}, initial=POLY,
                                                segregation={"k_s": 0.5, "draws": "dense"}, rates={"conversion": "literal"},
                                                time={"dt": 0.01, "end": 1.0}),
    "dense-all-three": scene(lattice={"nz": 8, "nx": 12, "seed": 8}, comminution={"k_b": 3.0, "beta": 0.3},
                             segregation={"k_s": 1.0, "draws": "dense"}, mixing={"D": 0.005}, time={"dt": 0.01, "end": 1.0}),
    "dense-substeps-row": scene(lattice={"nz": 9, "nx": 70, "seed": 2}, initial=POLY,
                                segregation={"k_s": 3.0, "draws": "dense"}, time={"dt": 0.02, "end": 1.0}),
}
# The cases above take a new scene's rates.draw_bits = 16 (a half-word per dense decision, 16
# more bits on a tie); these take 32 (a word per decision, grainca <= 0.2.0 and every stored
# scene without the key), through each dense path: the event layout's word-per-pair
# pair-rows, the dense layout with row means, the generic path, mixing's dense form.
BITS32 = {"events-mixed-bounds-all-three", "segregation-row", "dense-segregation-row-literal-poly", "dense-substeps-row",
          "segregation-x", "substeps-z", "mixing-wide", "mixing-literal-dense"}
for _name in sorted(BITS32):
    CASES[_name + "-bits32"] = {**CASES[_name], "rates": {**CASES[_name].get("rates", {}), "draw_bits": 32}}
EVENTS = {name for name in CASES if name.startswith("events")}
MIXED = {"events-mixed-bounds-all-three"}

# Lattices below this many cells run on one thread whatever is asked (Simulation::set_threads),
# so the small cases above run on one; these are as large as that and run on two, which
# split each rule's rows and blocks between them. The reference takes about a second a
# step at this size, so they run 3 steps.


def _parallel_min_cells() -> int:
    with open(os.path.join(REPO, "cpp", "include", "grainca", "parallel.hpp")) as f:
        return 2 ** int(re.search(r"parallel_min_cells = 1 << (\d+);", f.read()).group(1))


PARALLEL_MIN_CELLS = _parallel_min_cells()
WIDE = {"nz": 16, "nx": PARALLEL_MIN_CELLS // 16}
THREADED = {
    "threaded-all-three": scene(lattice={**WIDE, "seed": 8}, comminution={"k_b": 3.0, "beta": 0.3},
                                segregation={"k_s": 1.0}, mixing={"D": 0.005}, time={"dt": 0.002, "end": 1.0}),
    "threaded-substeps-z-literal": scene(lattice={**WIDE, "seed": 6}, initial=POLY,
                                         segregation={"k_s": 5.0, "mean": "z-neighbours", "c_max": 0.1},
                                         mixing={"D": 0.02}, rates={"conversion": "literal"},
                                         time={"dt": 0.002, "end": 1.0}),
    "threaded-x-neighbours-n2": scene(lattice={**WIDE, "seed": 9}, shear={"profile": "inclined"},
                                      comminution={"k_b": 20.0, "beta": 0.4, "neighbourhood": 2},
                                      segregation={"k_s": 1.0, "mean": "x-neighbours"}, time={"dt": 0.002, "end": 1.0}),
}
# New scenes take per-band sub-steps (segregation.substep_k = "band"); each sub-stepped case
# also runs lattice-wide ("lattice", grainca <= 0.2.0 and every stored scene without the key).
for _cases in (CASES, THREADED):
    for _name in sorted(n for n in _cases if "substeps" in n):
        _cases[_name + "-lattice"] = {**_cases[_name], "segregation": {**_cases[_name]["segregation"],
                                                                       "substep_k": "lattice"}}
SUBSTEPPED = {name for name in {**CASES, **THREADED} if "substeps" in name}
# Ties of the 16-bit layout come at 2^-16 a decision, so they need many: 3 steps of this
# case take about 1.8e5 dense mixing decisions and 0.9e5 dense segregation decisions (about
# 2.8 and 1.4 ties expected); at seed 1 segregation meets 1 and mixing 2 (the test checks >= 1).
THREADED["threaded-ties"] = scene(lattice={**WIDE, "seed": 1}, initial=POLY,
                                  segregation={"k_s": 1.0, "draws": "dense"}, mixing={"D": 0.1},
                                  time={"dt": 0.002, "end": 1.0})
TIED = {"threaded-ties"}


@pytest.mark.parametrize("name", sorted(CASES) + sorted(THREADED))
def test_engine_matches_reference_cell_for_cell(name):
    threaded = name in THREADED
    sc = (THREADED if threaded else CASES)[name]
    sim = grainca.Simulation(sc, threads=2 if threaded else 1)
    assert (sim.lattice.size >= PARALLEL_MIN_CELLS) == threaded, name
    canonical = sim.scene
    s = sim.lattice.copy()
    changed = False
    split = 0
    reference.LAYOUT_USED.update(events=0, words=0)
    reference.TIES.update(segregation=0, mixing=0)
    seg_on = canonical.get("segregation", {}).get("k_s", 0) > 0 and s.shape[0] > 1   # as reference.step
    per_band = seg_on and canonical["segregation"]["substep_k"] == "band"
    uneven = 0  # steps whose pairs of rows took different k
    for n in range(3 if threaded else 12):
        assert sim.step(), "no case here reaches an absorbing state"
        k = reference.step(s, canonical, n)
        assert np.array_equal(sim.lattice, s), f"{name}: step {n} differs from the reference"
        # reference.step says 1 without segregation, where the engine counts no sub-step
        got = sim.last_step_counts["segregation_substeps"]
        assert got == (k if seg_on else 0), f"{name}: step {n} took {got} sub-steps, the reference {k}"
        if seg_on:
            kp = list(sim.segregation_pair_substeps)
            assert kp == reference.PAIR_K, f"{name}: step {n}: pair-row sub-steps {kp}, the reference {reference.PAIR_K}"
            skipped = sim.last_step_counts["segregation_pair_substeps_skipped"]
            assert skipped == sum(k - x for x in kp), f"{name}: step {n} skipped {skipped} pair-row sub-steps"
            uneven += len(set(kp)) > 1
        split += k > 1
        changed |= not np.array_equal(s, grainca.Simulation(sc).lattice)
    assert changed, f"{name}: nothing happened, so the comparison proves nothing"
    used = reference.LAYOUT_USED
    if name in EVENTS:
        assert used["events"] > 0, f"{name}: no pair-row was drawn by events"
    if name in MIXED:
        assert used["words"] > 0, f"{name}: no pair-row took the word-per-pair draws"
    if name.startswith("dense"):
        assert used["events"] == used["words"] == 0, f"{name}: the dense layout went through the event layout"
    if name in TIED:
        assert reference.TIES["segregation"] > 0 and reference.TIES["mixing"] > 0, \
            f"{name}: no tie ({reference.TIES}), so the low halves went untested"
    if canonical["rates"]["draw_bits"] == 32:
        assert reference.TIES == {"segregation": 0, "mixing": 0}, f"{name}: the 32-bit layout met a tie"
    if name in SUBSTEPPED:
        assert split > 0, f"{name}: no step was split, so it does not test sub-steps"
        if per_band:
            assert uneven > 0, f"{name}: every pair of rows took the same k, so it does not test per-band sub-steps"
    elif name not in EVENTS:  # the event cases may split: they are about the draws
        assert split == 0, f"{name}: a step was split; the unsplit cases keep today's bits"
