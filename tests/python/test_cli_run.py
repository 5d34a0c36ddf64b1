"""The grainca executable: runs, output files, kill -9 and signals, exact resume."""

from __future__ import annotations

import random
import signal
import subprocess

import numpy as np
import pytest

import grainca
import _grainca_cli as cli
from _grainca_cli import HANG, SMALL, assert_identical, exe, kill9, one_error_line, run, running, wait_event

h5py = pytest.importorskip("h5py")

LONG = 'description = "cli test: comminution, segregation and mixing"\n' + cli.LONG


# LONG with segregation too fast for dt (c up to about 10 near the end): the steps are
# split into sub-steps of at most c_max; 72000 cells, so two threads do share the loops.
SPLIT = LONG.replace("nz = 24", "nz = 48").replace("k_s = 0.05", "k_s = 1.0").replace("end = 6.0", "end = 3.0") \
    .replace("snapshots = [1.0, 3.0, 5.5]", "snapshots = [1.0, 2.5]")

CYCLES = """
[lattice]
nz = 1
nx = 400
seed = 9
[time]
dt = 0.05
[initial]
kind = "powerlaw"
alpha = -2
[comminution]
beta = 0.2
[cycles]
count = 5
"""


@pytest.fixture(scope="module")
def long_run(tmp_path_factory):
    """LONG run to its end without interruption, on one thread."""
    d = tmp_path_factory.mktemp("long")
    (d / "scene.toml").write_text(LONG)
    r = run("run", d / "scene.toml", "-o", d / "full.h5", "--threads", 1)
    assert r.returncode == 0, r.stderr
    return d


def test_help_and_version():
    r = run("--help")
    assert r.returncode == 0 and "exit codes" in r.stdout and "resume" in r.stdout
    r = run("--version")
    assert r.returncode == 0 and r.stdout.startswith(f"grainca {grainca.__version__} ")
    r = run()
    assert r.returncode == 2
    one_error_line(r.stderr)


def test_run_writes_one_complete_file(tmp_path):
    (tmp_path / "s.toml").write_text(SMALL)
    r = run("run", tmp_path / "s.toml", "-o", tmp_path / "out.h5")
    assert r.returncode == 0, r.stderr
    # No terminal, no --progress: no progress line, only the one-line summary (issue 25).
    assert len(r.stderr.splitlines()) == 1 and r.stderr.startswith(f"grainca: wrote {tmp_path / 'out.h5'}: t = "), r.stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out.h5", "s.toml"]
    with h5py.File(tmp_path / "out.h5", "r") as f:
        assert f.attrs["format"] == "grainca" and f.attrs["format_version"] == 1
        assert f.attrs["status"] == "complete"
        assert f.attrs["grainca_version"] == grainca.__version__
        assert f.attrs["seed"] == 3
        assert grainca.validate_scene(tmp_path / "s.toml") == grainca._core.parse_scene(f.attrs["scene"])
        assert f["mean_size"].shape == (21, 10)
        assert f["grading"].shape[:2] == (21, 10)
        assert f["snapshots"].shape == (2, 10, 64)
        assert f["snapshots"].compression == "gzip" and f["snapshots"].chunks is not None
        np.testing.assert_array_equal(f["snapshot_time"][...], [0.0, 1.0])
        np.testing.assert_array_equal(f["grading"][...].sum(axis=2), 64)


def test_progress_line(tmp_path):
    (tmp_path / "s.toml").write_text(SMALL)
    r = subprocess.run([exe(), "run", tmp_path / "s.toml", "-o", tmp_path / "out.h5", "--progress", "--threads", "1"],
                       capture_output=True, stdin=subprocess.DEVNULL, timeout=HANG)
    assert r.returncode == 0
    err = r.stderr.decode()
    # The progress line, ended, then the one-line summary of the run (issue 25).
    progress, summary, rest = err.split("\n")
    assert rest == ""
    assert err.startswith("\rgrainca: step ") and err.endswith("\n")
    assert summary.startswith(f"grainca: wrote {tmp_path / 'out.h5'}: t = 2 after 100 steps (")
    line = progress.split("\r")[-1]
    assert line.startswith("grainca: step 100/100  t 2") and "cell-updates/s" in line and "ETA" in line
    assert "  seg sub-steps 1/step  " in line  # SMALL's c stays below c_max: no step is split


def test_xarray_matches_python_simulation_bit_for_bit(tmp_path):
    xr = pytest.importorskip("xarray")
    pytest.importorskip("h5netcdf")
    (tmp_path / "s.toml").write_text(SMALL)
    assert run("run", tmp_path / "s.toml", "-o", tmp_path / "out.h5").returncode == 0
    ds = xr.open_dataset(tmp_path / "out.h5", engine="h5netcdf")
    try:
        assert set(ds.coords) >= {"time", "z", "x", "size", "snapshot_time"}
        assert ds.mean_size.dims == ("time", "z")
        assert ds.grading.dims == ("time", "z", "size")
        assert ds.lattice.dims == ("z", "x")
        assert ds.snapshots.dims == ("snapshot_time", "z", "x")
        assert ds.attrs["seed"] == 3
        sim = grainca.Simulation(tmp_path / "s.toml", threads=1)
        edges = ds["size"].values
        for k, (t, n) in enumerate(zip(ds.time.values, ds.step.values)):
            sim.run(steps=int(n) - sim.steps)
            assert sim.steps == n and sim.time == t
            assert ds.mean_size.values[k].tobytes() == sim.row_mean().tobytes()
            counts = np.stack([np.bincount(np.searchsorted(edges, row, side="left"), minlength=edges.size)
                               for row in sim.lattice])
            np.testing.assert_array_equal(ds.grading.values[k], counts)
            assert ds.crushes.values[k] == sim.crushes
            assert ds.mixing_swaps.values[k] == sim.mixing_swaps
            assert ds.segregation_substeps.values[k] == sim.segregation_substeps == n
            if t in ds.snapshot_time.values:
                assert ds.snapshots.sel(snapshot_time=t).values.tobytes() == sim.lattice.tobytes()
        assert ds.lattice.values.tobytes() == sim.lattice.tobytes()
    finally:
        ds.close()


def test_grainca_open_and_from_checkpoint(tmp_path):
    (tmp_path / "s.toml").write_text(SMALL)
    assert run("run", tmp_path / "s.toml", "-o", tmp_path / "out.h5").returncode == 0
    out = grainca.open(tmp_path / "out.h5")
    assert out.status == "complete" and out.steps == 100 and out.time[-1] == 2.0
    assert out.mean_size.shape == (21, 10) and out.lattice.shape == (10, 64)
    np.testing.assert_array_equal(out.cdf()[:, :, -1], 1.0)
    assert out.snapshot(1).shape == (10, 64)
    ds = out.to_xarray()
    assert ds.mean_size.values.tobytes() == out.mean_size.tobytes()
    # Continue the finished run in Python to a later time: same as one long Python run.
    sim = grainca.Simulation.from_checkpoint(tmp_path / "out.h5", threads=1)
    assert sim.steps == 100 and sim.lattice.tobytes() == out.lattice.tobytes()
    sim.run(until=3.0)
    ref = grainca.Simulation(tmp_path / "s.toml", threads=1).run(until=3.0)
    assert sim.lattice.tobytes() == ref.lattice.tobytes()
    assert (sim.crushes, sim.segregation_swaps, sim.mixing_swaps) == (ref.crushes, ref.segregation_swaps,
                                                                       ref.mixing_swaps)
    # A scene that differs from the file's is refused, naming the key.
    other = grainca.validate_scene(tmp_path / "s.toml")
    other["lattice"]["seed"] = 4
    with pytest.raises(ValueError, match="lattice.seed"):
        grainca.Simulation(other, checkpoint=tmp_path / "out.h5")


def _kill9_and_resume(tmp_path, text, out, kills=4):
    """Runs `text` to `out` on two threads, crashed with SIGKILL `kills` times, each at a
    random step (the run holds there, GRAINCA_HOLD_AT_STEP, so the kill lands on a
    machine of any speed) and resumed each time; then lets it finish. Returns the steps
    it was killed at."""
    (tmp_path / "scene.toml").write_text(text)
    sc = grainca.validate_scene(tmp_path / "scene.toml")
    end_step = round(sc["time"]["end"] / sc["time"]["dt"])
    # Any step but the first and the last: before the first checkpoint (resume then
    # starts afresh), between checkpoints (their steps are redone), or on one.
    at = sorted(random.Random(1).sample(range(1, end_step), kills))
    cmd = ["run", tmp_path / "scene.toml", "-o", out]
    for step in at:
        with running(*cmd, "--threads", 2, hold_at=step, json=True) as proc:
            wait_event(proc, "hold", step)
            kill9(proc)
        assert not out.exists()
        cmd = ["resume", out]
    r = run(*cmd, "--threads", 2)
    assert r.returncode == 0, r.stderr
    return at


@pytest.mark.process
def test_kill9_at_random_steps_then_resume_is_bit_identical(long_run, tmp_path):
    out = tmp_path / "cut.h5"
    _kill9_and_resume(tmp_path, LONG, out)
    assert not (tmp_path / "cut.h5.run").exists() and not (tmp_path / "cut.h5.part").exists()
    assert_identical(long_run / "full.h5", out)


@pytest.mark.process
@pytest.mark.parametrize("substep_k", ["band", "lattice"])
def test_sub_stepped_run_is_bit_identical_across_threads_kill9_and_resume(tmp_path, substep_k):
    split = SPLIT.replace("k_s = 1.0", f'k_s = 1.0\nsubstep_k = "{substep_k}"')
    (tmp_path / "full.toml").write_text(split)
    r = run("run", tmp_path / "full.toml", "-o", tmp_path / "full.h5", "--threads", 1)
    assert r.returncode == 0, r.stderr
    full = grainca.open(tmp_path / "full.h5")
    # Steps were split, more and more as the fines collect (the series is cumulative).
    extra = np.diff(full.counters["segregation_substeps"].astype(np.int64)) - np.diff(full.step)
    assert full.segregation_substeps > 2 * full.steps and extra[-1] > extra[0] >= 0
    # Per band most pairs of rows need fewer sub-steps than the step's largest k; lattice-wide none.
    skipped = full.segregation_pair_substeps_skipped
    assert (skipped > 0) if substep_k == "band" else (skipped == 0)
    out = tmp_path / "cut.h5"
    _kill9_and_resume(tmp_path, split, out)
    assert_identical(tmp_path / "full.h5", out)
    # The same scene in strict fixed-step mode is refused part-way, as before sub-steps.
    (tmp_path / "strict.toml").write_text(split.replace("k_s = 1.0", "k_s = 1.0\nsubsteps = \"off\""))
    r = run("run", tmp_path / "strict.toml", "-o", tmp_path / "strict.h5")
    assert r.returncode == 2 and "segregation: c = rate*dt reaches" in one_error_line(r.stderr)
    info = run("info", tmp_path / "full.h5")
    assert f"segregation sub-steps {full.segregation_substeps} (" in info.stdout
    # Python carries the finished file on, bit for bit and sub-step for sub-step.
    sim = grainca.Simulation.from_checkpoint(tmp_path / "full.h5", threads=2)
    assert sim.segregation_substeps == full.segregation_substeps
    sim.run(until=3.3)
    ref = grainca.Simulation(tmp_path / "full.toml", threads=1).run(until=3.3)
    assert sim.lattice.tobytes() == ref.lattice.tobytes()
    assert (sim.segregation_substeps, sim.segregation_swaps) == (ref.segregation_substeps, ref.segregation_swaps)


@pytest.mark.process
@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT])
def test_signal_writes_a_checkpoint_exits_3_and_resume_finishes(long_run, tmp_path, sig):
    (tmp_path / "scene.toml").write_text(LONG)
    out = tmp_path / "cut.h5"
    with running("run", tmp_path / "scene.toml", "-o", out, "--threads", 1, hold_at=150, json=True) as proc:
        wait_event(proc, "hold", 150)  # t = 1.5: mid-run
        # A second grainca on the same run is refused while the first holds it.
        r = run("resume", out)
        assert r.returncode == 2 and "being run by another grainca process" in one_error_line(r.stderr)
        proc.send_signal(sig)
        _, err = proc.communicate(timeout=HANG)
    assert proc.returncode == 3, err
    assert "checkpoint written" in err and f"grainca resume {out}" in err
    ck = grainca.open(out)  # the unfinished run's checkpoint
    assert ck.status == "checkpoint" and ck.steps == 150
    info = run("info", out)
    assert info.returncode == 0 and "unfinished run" in info.stdout and "checkpoint" in info.stdout
    r = run("resume", out, "--threads", 1)
    assert r.returncode == 0, r.stderr
    assert_identical(long_run / "full.h5", out)


def test_resume_end_extends_a_finished_file(tmp_path):
    (tmp_path / "s.toml").write_text(SMALL)
    assert run("run", tmp_path / "s.toml", "-o", tmp_path / "a.h5").returncode == 0
    r = run("resume", tmp_path / "a.h5")
    assert r.returncode == 0 and "already complete" in r.stderr
    r = run("resume", tmp_path / "a.h5", "--end", 3)
    assert r.returncode == 0, r.stderr
    out = grainca.open(tmp_path / "a.h5")
    assert out.time[-1] == 3.0 and out.scene["time"]["end"] == 3.0
    ref = grainca.Simulation(tmp_path / "s.toml", threads=1).run(until=3.0)
    assert out.lattice.tobytes() == ref.lattice.tobytes()
    r = run("resume", tmp_path / "a.h5", "--end", 1)
    assert r.returncode == 2 and "--end" in one_error_line(r.stderr)


def test_cycles_scene_one_record_per_cycle_and_exact_resume(tmp_path):
    (tmp_path / "c.toml").write_text(CYCLES)
    assert run("run", tmp_path / "c.toml", "-o", tmp_path / "full.h5").returncode == 0
    out = grainca.open(tmp_path / "full.h5")
    assert out.cycles_done == 5 and list(out.cycle) == [0, 1, 2, 3, 4, 5]
    sim = grainca.Simulation(tmp_path / "c.toml", threads=1)
    for k in range(1, 6):
        sim.run(cycles=1)
        assert out.mean_size[k].tobytes() == sim.row_mean().tobytes()
    assert out.lattice.tobytes() == sim.lattice.tobytes()


def test_output_exists_is_refused_and_untouched(tmp_path):
    (tmp_path / "s.toml").write_text(SMALL)
    (tmp_path / "out.h5").write_bytes(b"precious")
    r = run("run", tmp_path / "s.toml", "-o", tmp_path / "out.h5")
    assert r.returncode == 2 and "exists" in one_error_line(r.stderr)
    assert (tmp_path / "out.h5").read_bytes() == b"precious"
    assert not (tmp_path / "out.h5.run").exists()
    r = run("run", tmp_path / "s.toml", "-o", tmp_path / "out.h5", "--force")
    assert r.returncode == 0
    assert grainca.open(tmp_path / "out.h5").status == "complete"


@pytest.mark.process
def test_wall_clock_checkpoints_alone_make_a_run_resumable(tmp_path):
    # No [output] checkpoint_every: only --checkpoint-interval writes checkpoints.
    text = LONG.replace("checkpoint_every = 0.25\n", "")
    (tmp_path / "scene.toml").write_text(text)
    assert run("run", tmp_path / "scene.toml", "-o", tmp_path / "full.h5", "--threads", 1).returncode == 0
    out = tmp_path / "cut.h5"
    # Held at step 150, the run writes a checkpoint there once the wall clock says so
    # (a slow machine may write some before).
    with running("run", tmp_path / "scene.toml", "-o", out, "--threads", 1, "--checkpoint-interval", 0.1,
                 hold_at=150, json=True) as proc:
        wait_event(proc, "checkpoint", 150)
        kill9(proc)
    assert grainca.open(out).steps == 150
    r = run("resume", out, "--threads", 1)
    assert r.returncode == 0, r.stderr
    assert_identical(tmp_path / "full.h5", out)


def test_info_describes_a_finished_file(tmp_path):
    (tmp_path / "s.toml").write_text(SMALL)
    assert run("run", tmp_path / "s.toml", "-o", tmp_path / "out.h5", "--threads", 1).returncode == 0
    r = run("info", tmp_path / "out.h5")
    assert r.returncode == 0 and r.stderr == ""
    assert "status: complete" in r.stdout
    assert "progress: step 100, t = 2 of time.end = 2" in r.stdout
    assert "time series: 21 records from t = 0 to 2, every 5 steps" in r.stdout
    assert "snapshots: 2 at t = 0 1" in r.stdout
    scene = r.stdout.split("scene:\n", 1)[1]
    assert grainca._core.parse_scene(scene) == grainca.validate_scene(tmp_path / "s.toml")
