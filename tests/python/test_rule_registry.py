"""The rule registry (cpp/include/grainca/rule.hpp) as Python sees it: one list of rules
and counters from grainca._core, and everything that names a counter takes it from
there: the Simulation's properties, the executable's file (attribute and series, with
the registry's long_name), grainca.open, and the executable's `info`."""

import h5py
import numpy as np
import pytest

import grainca
from grainca import _core, io

from _grainca_cli import SMALL, run


def test_the_registry_lists_the_shipped_rules_in_step_order_and_their_counters():
    assert _core.rules == ("comminution", "segregation", "mixing", "flow")
    names = [c["name"] for c in _core.counters]
    # per-event counters first, then the per-step ones (the file order of earlier versions)
    assert names == ["crushes", "segregation_swaps", "mixing_swaps", "advected", "segregation_substeps",
                     "segregation_pair_substeps_skipped"]
    assert [c["rule"] for c in _core.counters] == ["comminution", "segregation", "mixing", "flow", "segregation",
                                                   "segregation"]
    assert [c["per_step"] for c in _core.counters] == [False, False, False, False, True, True]
    # advection's counter is in a file only when its scene has [flow] (so files without it keep their bits)
    assert [c["only_with_table"] for c in _core.counters] == [False, False, False, True, False, False]
    # every stream id once; the rules' streams are in the dict
    assert len(set(_core.streams.values())) == len(_core.streams)
    assert {"comminution_break", "segregation_substep", "mixing_events"} <= set(_core.streams)


def _bimixture(nz, **rules):
    sc = {"lattice": {"nz": nz, "nx": 16, "seed": 1}, "time": {"dt": 0.01, "end": 0.2},
          "initial": {"kind": "bidisperse", "small": 0.5, "large": 1.0, "fraction_small": 0.5}}
    sc.update(rules)
    return sc


ALL_ON = {"comminution": {"k_b": 1.0, "beta": 0.2}, "segregation": {"k_s": 1.0}, "mixing": {"D": 0.01}}


def test_rules_on_is_each_rules_own_test_a_rule_that_cannot_change_anything_is_off(tmp_path):
    on = grainca.scene.rules_on
    assert list(on(_bimixture(4))) == list(_core.rules)        # every rule, in step order
    assert on(_bimixture(4)) == {"comminution": False, "segregation": False, "mixing": False, "flow": False}
    assert on(_bimixture(4, **ALL_ON)) == {"comminution": True, "segregation": True, "mixing": True, "flow": False}
    # one row: no face for segregation or mixing to act across (their on() needs nz > 1)
    assert on(_bimixture(1, **ALL_ON)) == {"comminution": True, "segregation": False, "mixing": False, "flow": False}
    # flow is on when some row moves
    assert on(_bimixture(4, flow={"velocity": 0.5}))["flow"] and not on(_bimixture(4, flow={"velocity": 0.0}))["flow"]
    zero = {"comminution": {"k_b": 0.0, "beta": 0.2}, "segregation": {"k_s": 0.0}, "mixing": {"D": 0.0}}
    assert not any(on(_bimixture(4, **zero)).values())
    # a path is read as a scene file is, and a bad scene is refused by name
    path = tmp_path / "s.toml"
    path.write_text(SMALL)
    assert on(str(path)) == on(grainca.load_scene(path))
    with pytest.raises(ValueError, match="k_s"):
        on(_bimixture(4, segregation={"k_s": -1.0}))


def test_a_rule_on_changes_the_lattice_and_one_off_does_not():
    # what rules_on says is what the Simulation built: its events are counted, or none are
    for nz in (1, 4):
        sc = _bimixture(nz, segregation={"k_s": 5.0}, mixing={"D": 0.05})
        sim = grainca.Simulation(sc, threads=1)
        sim.run()
        on = grainca.scene.rules_on(sc)
        assert (sim.segregation_swaps > 0) == on["segregation"] and (sim.mixing_swaps > 0) == on["mixing"], nz


def test_every_counter_is_a_property_a_file_attribute_and_series_and_in_info(tmp_path):
    scene = tmp_path / "s.toml"
    scene.write_text(SMALL)
    out = tmp_path / "o.h5"
    r = run("run", scene, "-o", out, "-q", "-t", "1")
    assert r.returncode == 0, r.stderr
    sim = grainca.Simulation(str(scene), threads=1)
    sim.run()
    f = grainca.open(out)
    info = run("info", out).stdout
    with h5py.File(out, "r") as h:
        for c in _core.counters:
            name = c["name"]
            assert getattr(sim, name) == sim.counters[name] == f.totals[name] == getattr(f, name)
            if c["only_with_table"]:  # this scene lacks its table: 0, and not in the file (nor in info)
                assert f.totals[name] == 0 and name not in h.attrs and name not in h
                assert c["words"] not in info
                continue
            assert int(h.attrs[name]) == f.totals[name]
            np.testing.assert_array_equal(h[name][...], f.counters[name])
            assert h[name].attrs["long_name"] == c["long_name"]
            assert f"{c['words']} {f.totals[name]}" in info
    assert f.totals["crushes"] > 0 and f.totals["segregation_swaps"] > 0 and f.totals["mixing_swaps"] > 0
    assert io.events(f.totals) == (f"{f.crushes} crushes, {f.segregation_swaps} segregation swaps, "
                                   f"{f.mixing_swaps} mixing swaps")


def test_last_step_counts_add_up_to_the_counters(tmp_path):
    # last_step_counts is generic: for every counter, the step-by-step increments add up
    # exactly to the total, and each step's segregation sub-steps are at least 1.
    scene = tmp_path / "s.toml"
    scene.write_text(SMALL)
    sim = grainca.Simulation(str(scene), threads=1)
    assert sim.last_step_counts == {c["name"]: 0 for c in _core.counters}   # no step yet
    total = dict.fromkeys(sim.counters, 0)
    for _ in range(20):
        assert sim.step()
        for name, v in sim.last_step_counts.items():
            total[name] += v
        assert sim.last_step_counts["segregation_substeps"] >= 1
    assert total == sim.counters
    assert total["crushes"] > 0 and total["segregation_swaps"] > 0 and total["mixing_swaps"] > 0
    # restored from a checkpoint, no step has been taken from that state yet
    out = tmp_path / "o.h5"
    assert run("run", scene, "-o", out, "-q", "-t", "1").returncode == 0
    again = grainca.Simulation.from_checkpoint(out, threads=1)
    assert set(again.last_step_counts.values()) == {0}


def test_the_format_and_snapshot_names_are_the_engines():
    assert io.FORMAT == _core.format_name == "grainca"
    assert io.FORMAT_VERSION == _core.format_version == 1
    assert _core.snapshot_file_name(7) == "snapshot_000007.h5"
    assert _core.snapshot_file_index("snapshot_000007.h5") == 7
    assert _core.snapshot_file_index("snapshot_00007.h5") is None
    assert _core.snapshot_file_index("snapshot_00000x.h5") is None
    a = {"lattice": {"nz": 4, "nx": 8}, "time": {"dt": 0.1, "end": 1.0}, "initial": {}, "mixing": {"D": 0.01}}
    b = {**a, "time": {"dt": 0.1, "end": 2.0}}
    assert io.scene_difference(a, b) is None  # time.end is not a difference
    assert io.scene_difference(a, {**a, "mixing": {"D": 0.02}}) == "mixing.D"
