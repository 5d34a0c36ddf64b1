"""Files written by grainca 0.1.0 (tests/fixtures/v0.1.0) stay readable and resumable."""

import shutil
from pathlib import Path

import h5py
import numpy as np
import pytest

import grainca
from _grainca_cli import run

FIXTURES = Path(__file__).resolve().parents[1] / "fixtures" / "v0.1.0"
# What a resume must reproduce: the run's data, not its bytes (a newer writer may add
# attributes or filters).
SERIES = ("time", "step", "cycle", "mean_size", "grading", "size", "z", "lattice",
          "snapshot_time", "snapshot_step", "snapshots", "crushes", "segregation_swaps", "mixing_swaps")


def _data(path):
    with h5py.File(path, "r") as f:
        return {k: f[k][...] for k in SERIES}


def test_finished_file_opens():
    out = grainca.open(FIXTURES / "coupled.h5")
    assert out.lattice.shape == (16, 64)
    assert out.mean_size.shape[1] == 16 and len(out.time) == out.mean_size.shape[0]
    assert np.all(np.isfinite(out.mean_size)) and np.all(out.mean_size > 0)
    r = run("info", FIXTURES / "coupled.h5")
    assert r.returncode == 0, r.stderr
    assert "complete" in r.stdout


def test_interrupted_run_resumes_to_the_finished_data(tmp_path):
    # copyfile: the test's own writable copy, whatever the checkout's modes (a read-only one)
    shutil.copytree(FIXTURES / "interrupted.h5.run", tmp_path / "old.h5.run", copy_function=shutil.copyfile)
    r = run("info", tmp_path / "old.h5")
    assert r.returncode == 0, r.stderr
    r = run("resume", tmp_path / "old.h5", "-q")
    assert r.returncode == 0, r.stderr
    got, want = _data(tmp_path / "old.h5"), _data(FIXTURES / "coupled.h5")
    for k in SERIES:
        assert got[k].dtype == want[k].dtype and got[k].shape == want[k].shape, k
        assert got[k].tobytes() == want[k].tobytes(), k
    # The resumed part took one segregation sub-step per step (c stays below c_max), and
    # the part read from the 0.1.0 checkpoint counts as such.
    out = grainca.open(tmp_path / "old.h5")
    assert out.segregation_substeps == out.steps
    np.testing.assert_array_equal(out.counters["segregation_substeps"], out.step)


def test_old_files_count_one_sub_step_per_step():
    # 0.1.0 never split a step: its files have no sub-step counter, and one per step stands in.
    with h5py.File(FIXTURES / "coupled.h5", "r") as f:
        assert "segregation_substeps" not in f and "segregation_substeps" not in f.attrs
    out = grainca.open(FIXTURES / "coupled.h5")
    assert out.segregation_substeps == out.steps > 0
    np.testing.assert_array_equal(out.counters["segregation_substeps"], out.step)
    r = run("info", FIXTURES / "coupled.h5")
    assert f"segregation sub-steps {out.steps} (1 per step)" in r.stdout
    # the 0.1.0 scene lacks the keys added since; their defaults stand in
    assert "c_max" not in out.scene_text and out.scene["segregation"]["c_max"] == 0.2


def test_a_stored_scene_is_compared_as_a_structure(tmp_path):
    # A key that 0.1.0 wrote may not be missing (the scene is not canonical); one added
    # since may (segregation.c_max); numbers compare as values, not as text.
    for change, ok in [(("neighbourhood = 1\n", ""), False), (("k_s = 1.0\n", "k_s = 1.0\nc_max = 0.2\n"), True),
                       (("k_s = 1.0\n", "k_s = 1.00\n"), True), (("k_s = 1.0\n", "k_s = 1.0\nbogus = 1\n"), False)]:
        p = tmp_path / "c.h5"
        shutil.copyfile(FIXTURES / "coupled.h5", p)
        with h5py.File(p, "r+") as f:
            text = f.attrs["scene"]
            text = text.decode() if isinstance(text, bytes) else text
            assert change[0] in text
            f.attrs.create("scene", text.replace(change[0], change[1]), dtype=h5py.string_dtype("utf-8"))
        r = run("info", p)
        if ok:
            assert r.returncode == 0, r.stderr
        else:
            assert r.returncode == 2 and "scene" in r.stderr, r.stderr


def test_finished_file_runs_further(tmp_path):
    shutil.copyfile(FIXTURES / "coupled.h5", tmp_path / "c.h5")
    r = run("resume", tmp_path / "c.h5", "--end", "4.5", "-q")
    assert r.returncode == 0, r.stderr
    out = grainca.open(tmp_path / "c.h5")
    assert out.time[-1] == pytest.approx(4.5)


def test_checkpoint_of_old_run_loads_in_python():
    sim = grainca.Simulation.from_checkpoint(FIXTURES / "interrupted.h5.run" / "checkpoint.h5")
    assert sim.steps == 2800
