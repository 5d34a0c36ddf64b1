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
    shutil.copytree(FIXTURES / "interrupted.h5.run", tmp_path / "old.h5.run")
    r = run("info", tmp_path / "old.h5")
    assert r.returncode == 0, r.stderr
    r = run("resume", tmp_path / "old.h5", "-q")
    assert r.returncode == 0, r.stderr
    got, want = _data(tmp_path / "old.h5"), _data(FIXTURES / "coupled.h5")
    for k in SERIES:
        assert got[k].dtype == want[k].dtype and got[k].shape == want[k].shape, k
        assert got[k].tobytes() == want[k].tobytes(), k


def test_finished_file_runs_further(tmp_path):
    shutil.copy(FIXTURES / "coupled.h5", tmp_path / "c.h5")
    r = run("resume", tmp_path / "c.h5", "--end", "4.5", "-q")
    assert r.returncode == 0, r.stderr
    out = grainca.open(tmp_path / "c.h5")
    assert out.time[-1] == pytest.approx(4.5)


def test_checkpoint_of_old_run_loads_in_python():
    sim = grainca.Simulation.from_checkpoint(FIXTURES / "interrupted.h5.run" / "checkpoint.h5")
    assert sim.steps == 2800
