"""What a full disk, a damaged byte, a second writer or a hostile scene does
(docs/output.md, "Reliability"): never a lost or silently changed run, never a
crash or a hang. Each test here failed on b99dc05 (grainca 0.1.0 before issue 11).
"""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
import time
import zlib
from pathlib import Path

import numpy as np
import pytest

import grainca
from _grainca_cli import ENV, exe, one_error_line, run, start, wait_for

h5py = pytest.importorskip("h5py")

# Three rules, records, checkpoints and a snapshot; a fraction of a second.
SCENE = """
[lattice]
nz = 16
nx = 400
seed = 4
[time]
dt = 0.01
end = 1.5
[initial]
kind = "powerlaw"
alpha = -2
[comminution]
beta = 0.3
[segregation]
k_s = 0.05
[mixing]
D = 0.002
[output]
every = 0.1
checkpoint_every = 0.3
snapshots = [0.5]
"""

DATA = ("time", "step", "cycle", "mean_size", "grading", "size", "z", "x", "lattice", "snapshot_time",
        "snapshot_step", "snapshots", "crushes", "segregation_swaps", "mixing_swaps")


def data(path):
    with h5py.File(path, "r") as f:
        return {k: f[k][...] for k in DATA}


def assert_same_data(path, ref):
    got = data(path)
    for k in DATA:
        assert got[k].dtype == ref[k].dtype and got[k].tobytes() == ref[k].tobytes(), k


@pytest.fixture
def reference(tmp_path):
    (tmp_path / "s.toml").write_text(SCENE)
    r = run("run", tmp_path / "s.toml", "-o", tmp_path / "ref.h5", "-q")
    assert r.returncode == 0, r.stderr
    return tmp_path / "s.toml", tmp_path / "ref.h5", data(tmp_path / "ref.h5")


# ---- a full disk ------------------------------------------------------------------

@pytest.fixture
def small_disk(tmp_path):
    """mount(size) mounts a tmpfs of `size` KiB on one directory (root only)."""
    mnt = tmp_path / "disk"
    mnt.mkdir()
    mounted = []

    def mount(kib):
        if mounted:
            subprocess.run(["umount", str(mnt)], check=True)
            mounted.clear()
        r = subprocess.run(["mount", "-t", "tmpfs", "-o", f"size={kib}k", "tmpfs", str(mnt)],
                           capture_output=True, text=True)
        if r.returncode != 0:
            pytest.skip(f"cannot mount a small tmpfs to fill up (needs root): {r.stderr.strip()}")
        mounted.append(True)
        return mnt

    if os.geteuid() != 0 or shutil.which("mount") is None:
        pytest.skip("filling a disk needs a small tmpfs, and mounting one needs root")
    yield mount
    if mounted:
        subprocess.run(["umount", str(mnt)], check=True)


def test_a_full_disk_never_loses_a_run(reference, small_disk, tmp_path):
    """At every size from too small for the run directory to just too small for
    the output: exit 1 (never 0 with a bad file, never a signal), no OUT.h5 or
    OUT.h5.part, every checkpoint and snapshot in the run directory readable; and
    once there is space, resume gives the uninterrupted run's data bit for bit."""
    scene, ref_path, ref = reference
    full = ref_path.stat().st_size
    sizes = sorted({8, 12, 16, 24, 32, 48, 64, 96, 128, 160, 200, 256, 320, 400}
                   | {int(full / 1024 * f) for f in (0.5, 0.8, 1.0, 1.2, 1.6, 2.4, 3.5)})
    outcomes = {}
    for kib in sizes:
        disk = small_disk(kib)
        out = disk / "o.h5"
        r = run("run", scene, "-o", out, "-q")
        outcomes[kib] = r.returncode
        assert r.returncode in (0, 1), f"{kib} KiB: exit {r.returncode}: {r.stderr}"
        assert not (disk / "o.h5.part").exists(), kib
        if r.returncode == 0:
            assert_same_data(out, ref)
            assert not (disk / "o.h5.run").exists()
            continue
        assert "No space left on device" in r.stderr, r.stderr
        assert one_error_line(r.stderr) and not out.exists(), kib
        rundir = disk / "o.h5.run"
        if rundir.exists():
            for p in rundir.iterdir():
                assert not p.name.endswith(".tmp"), f"{kib} KiB: {p.name} left behind"
                if p.suffix == ".h5":
                    with h5py.File(p, "r") as f:  # whole, checksums and all
                        for k in f:
                            f[k][...]
            info = run("info", out)
            assert info.returncode == 0, f"{kib} KiB: {info.stderr}"
        # Space again: the run directory moved to a roomy disk, and resumed (or run
        # again, if not even the run directory could be made).
        room = tmp_path / f"room{kib}"
        room.mkdir()
        if rundir.exists():
            shutil.copytree(rundir, room / "o.h5.run")
            r = run("resume", room / "o.h5", "-q")
        else:
            r = run("run", scene, "-o", room / "o.h5", "-q")
        assert r.returncode == 0, f"{kib} KiB: {r.stderr}"
        assert_same_data(room / "o.h5", ref)
    print("exit codes by KiB:", outcomes)
    assert 1 in outcomes.values() and 0 in outcomes.values(), outcomes
