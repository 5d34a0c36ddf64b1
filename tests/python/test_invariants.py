"""Exact properties of the rules: permutations, eligibility, thread counts, rules that are off."""

import numpy as np
import pytest

import grainca
import reference
from conftest import scene

BI = {"kind": "bidisperse", "small": 0.5, "large": 1.0, "fraction_small": 0.3}


def sorted_columns(a):
    return np.sort(a, axis=0)


@pytest.mark.parametrize("mean", ["row", "x-neighbours", "z-neighbours"])
@pytest.mark.parametrize("conversion", ["calibrated", "literal"])
def test_segregation_and_mixing_permute_cells_within_each_column(mean, conversion):
    sc = scene(lattice={"nz": 40, "nx": 64, "seed": 11}, time={"dt": 0.002, "end": 0.2},
               segregation={"k_s": 1.0, "mean": mean}, mixing={"D": 0.01}, rates={"conversion": conversion})
    sim = grainca.Simulation(sc)
    before = sorted_columns(sim.lattice)
    start = sim.lattice.copy()
    sim.run()
    assert sim.steps == 100
    assert sim.segregation_swaps > 0 and sim.mixing_swaps > 0
    assert not np.array_equal(sim.lattice, start)
    # Each column's multiset of sizes, exactly (sorting makes it comparable bit for bit).
    assert np.array_equal(sorted_columns(sim.lattice), before)


def test_comminution_shrinks_only_cells_eligible_at_the_start_of_the_step_and_never_to_zero():
    sc = scene(lattice={"nz": 4, "nx": 4000, "seed": 5}, time={"dt": 0.5, "end": 10.0},
               comminution={"k_b": 1.0, "beta": 0.3, "neighbourhood": 1})
    sim = grainca.Simulation(sc)
    canonical = sim.scene
    for _ in range(6):
        old = sim.lattice.copy()
        eligible, _ = reference.comminution(old.copy(), canonical, sim.steps)
        sim.step()
        new = sim.lattice
        changed = new != old
        assert changed.any()
        assert not (changed & ~eligible).any(), "a cell that was not eligible changed"
        assert (new[changed] < old[changed]).all(), "a break must shrink the cell"
        assert (new > 0).all() and np.isfinite(new).all()
        # Some eligible cells survive a step (p = 1 - exp(-0.5) = 0.39), so breaks are random, not forced.
        assert (eligible & ~changed).any()


# Lattices below 2^16 cells run on one thread whatever is asked, so these are larger.
def test_same_seed_same_bits_for_one_and_two_threads():
    sc = scene(lattice={"nz": 64, "nx": 1101, "seed": 21}, time={"dt": 0.002, "end": 0.1},
               comminution={"k_b": 1.0, "beta": 0.2}, segregation={"k_s": 1.0}, mixing={"D": 0.01})
    runs = []
    for threads in (1, 2):
        sim = grainca.Simulation(sc, threads=threads)
        sim.run()
        runs.append((sim.lattice.tobytes(), sim.crushes, sim.segregation_swaps, sim.mixing_swaps))
    assert sc["lattice"]["nz"] * sc["lattice"]["nx"] >= grainca._core.parallel_min_cells
    assert runs[0] == runs[1]
    assert all(x > 0 for x in runs[0][1:])


def test_same_seed_same_bits_for_cycles_with_one_and_two_threads():
    sc = scene(lattice={"nz": 2, "nx": 40001, "seed": 3}, time={"dt": 0.05}, comminution={"beta": 0.2},
               cycles={"count": 3})
    out = []
    for threads in (1, 2):
        sim = grainca.Simulation(sc, threads=threads)
        sim.run()
        assert sim.cycles_done == 3
        out.append(sim.lattice.tobytes())
    assert sc["lattice"]["nz"] * sc["lattice"]["nx"] >= grainca._core.parallel_min_cells
    assert out[0] == out[1]


def test_different_seeds_differ():
    a = grainca.Simulation(scene(mixing={"D": 0.01}, lattice={"nz": 8, "nx": 16, "seed": 1}))
    b = grainca.Simulation(scene(mixing={"D": 0.01}, lattice={"nz": 8, "nx": 16, "seed": 2}))
    a.run(), b.run()
    assert not np.array_equal(a.lattice, b.lattice)


@pytest.mark.parametrize("off", [{}, {"comminution": {"k_b": 0.0}}, {"segregation": {"k_s": 0.0}},
                                 {"mixing": {"D": 0.0}}])
def test_a_rule_that_is_off_leaves_the_lattice_untouched(off):
    sim = grainca.Simulation(scene(**off))
    start = sim.lattice.copy()
    sim.run()
    assert sim.steps == 10 and sim.time == pytest.approx(0.1)
    assert np.array_equal(sim.lattice, start)
    assert sim.crushes == sim.segregation_swaps == sim.mixing_swaps == 0


def test_an_absent_or_zero_rule_does_not_change_the_others_draws():
    with_zero = scene(segregation={"k_s": 1.0}, mixing={"D": 0.0}, comminution={"k_b": 0.0},
                      lattice={"nz": 12, "nx": 20, "seed": 4})
    without = scene(segregation={"k_s": 1.0}, lattice={"nz": 12, "nx": 20, "seed": 4})
    a, b = grainca.Simulation(with_zero), grainca.Simulation(without)
    a.run(), b.run()
    assert a.segregation_swaps > 0
    assert np.array_equal(a.lattice, b.lattice)


def test_closed_comminution_stops_at_its_absorbing_state():
    sc = scene(lattice={"nz": 1, "nx": 2000, "seed": 2}, time={"dt": 0.05, "end": 1000.0},
               comminution={"beta": 0.05})
    sim = grainca.Simulation(sc)
    sim.run()
    assert sim.absorbing() and sim.active_cells() == 0
    assert sim.time < 1000.0, "the run must stop early at the absorbing state"
    frozen = sim.lattice.copy()
    assert sim.step() is False and sim.steps == sim.steps
    assert np.array_equal(sim.lattice, frozen)


def test_pure_layers_with_own_row_means_stay_frozen():
    # The rule's known failure (docs/model.md, "Known failure: frozen layers"): a row of one size has s = sbar and no drive,
    # so small above large never moves with the paper's own-row means (literal).
    nz, nx = 20, 50
    lat = np.where(np.arange(nz)[:, None] >= nz // 2, 0.5, 1.0) * np.ones((1, nx))
    sc = scene(lattice={"nz": nz, "nx": nx, "seed": 1}, initial=None, time={"dt": 0.002, "end": 2.0},
               segregation={"k_s": 1.0}, rates={"conversion": "literal"})
    sim = grainca.Simulation(sc, lattice=lat)
    sim.run()
    assert sim.segregation_swaps == 0
    assert np.array_equal(sim.lattice, lat)


def test_pure_layers_with_the_shared_pair_mean_unjam_at_the_interface():
    # With the calibrated shared mean (sbar_lo + sbar_hi)/2 the interface pair has a
    # drive, so the inverted layers do not stay frozen: the large grains move up.
    nz, nx = 20, 50
    lat = np.where(np.arange(nz)[:, None] >= nz // 2, 0.5, 1.0) * np.ones((1, nx))
    sc = scene(lattice={"nz": nz, "nx": nx, "seed": 1}, initial=None, time={"dt": 0.002, "end": 2.0},
               segregation={"k_s": 1.0})
    sim = grainca.Simulation(sc, lattice=lat)
    sim.run()
    assert sim.segregation_swaps > 0
    top_mean = sim.lattice[nz // 2:].mean()
    assert top_mean > 0.5, "large grains should have entered the upper half"


def test_initial_gradings():
    nz, nx = 10, 1000
    pl = grainca.Simulation(scene(lattice={"nz": nz, "nx": nx, "seed": 3},
                                  initial={"kind": "powerlaw", "alpha": 1.0, "order": "sorted"})).lattice
    expect = (np.arange(1, nx + 1) / nx) ** (1 / 2.0)
    np.testing.assert_allclose(pl[0], expect, rtol=1e-15)
    rnd = grainca.Simulation(scene(lattice={"nz": nz, "nx": nx, "seed": 3},
                                   initial={"kind": "powerlaw", "alpha": 1.0})).lattice
    assert np.array_equal(np.sort(rnd, axis=1), pl)  # the same values per row ...
    assert not np.array_equal(rnd[0], rnd[1])        # ... in an order drawn per row
    bi = grainca.Simulation(scene(lattice={"nz": 10, "nx": 30, "seed": 3}, initial=BI)).lattice
    assert ((bi == 0.5).sum(axis=0) == 3).all()       # exact proportion in every column
    lay = grainca.Simulation(scene(lattice={"nz": 10, "nx": 30, "seed": 3},
                                   initial={**BI, "kind": "layered"})).lattice
    assert (lay[:3] == 0.5).all() and (lay[3:] == 1.0).all()


def test_lattice_view_is_live_and_read_only():
    sim = grainca.Simulation(scene(mixing={"D": 0.05}, initial=BI))
    view = sim.lattice
    with pytest.raises(ValueError):
        view[0, 0] = 3.0
    before = view.copy()
    sim.run()
    assert np.array_equal(view, sim.lattice) and not np.array_equal(view, before)
    del sim
    assert view.sum() > 0  # the view keeps the simulation's memory alive


def test_user_lattice_and_row_mean():
    lat = np.linspace(0.1, 1.0, 8 * 16).reshape(8, 16)
    sim = grainca.Simulation(scene(initial=None), lattice=lat)
    assert np.array_equal(sim.lattice, lat)
    np.testing.assert_allclose(sim.row_mean(), lat.mean(axis=1), rtol=1e-14)
