"""Helpers for the tests of the grainca executable (not a test module)."""

from __future__ import annotations

import os
import signal
import subprocess
import time
from pathlib import Path

import numpy as np
import pytest

from grainca.executable import find_executable


def find_exe() -> str:
    """The grainca executable, found as the package finds it (grainca.executable)."""
    try:
        return find_executable()
    except FileNotFoundError as e:
        pytest.fail(str(e))


EXE = None


def exe() -> str:
    global EXE
    if EXE is None:
        EXE = find_exe()
    return EXE


# All three rules and two snapshots on 10 x 64 cells, 100 steps: milliseconds.
SMALL = """
[lattice]
nz = 10
nx = 64
seed = 3
[time]
dt = 0.02
end = 2.0
[initial]
kind = "powerlaw"
alpha = -2
[comminution]
beta = 0.3
[segregation]
k_s = 0.2
[mixing]
D = 0.002
[output]
every = 0.1
snapshots = [0.0, 1.0]
"""


# All three rules, snapshots and checkpoints on 24 x 1500 cells: about a second on one
# core, long enough to be interrupted mid-run.
LONG = """
[lattice]
nz = 24
nx = 1500
seed = 5
[time]
dt = 0.01
end = 6.0
[initial]
kind = "powerlaw"
alpha = -2
[comminution]
k_b = 1
beta = 0.3
[segregation]
k_s = 0.05
[mixing]
D = 0.002
[output]
every = 0.2
checkpoint_every = 0.25
snapshots = [1.0, 3.0, 5.5]
"""


# OpenMP threads that spin while they wait make a busy shared machine crawl; the
# results do not depend on it.
ENV = dict(os.environ, OMP_WAIT_POLICY="PASSIVE")


def run(*args, timeout=120, **kw) -> subprocess.CompletedProcess:
    return subprocess.run([exe(), *map(str, args)], capture_output=True, text=True, timeout=timeout,
                          stdin=subprocess.DEVNULL, env=ENV, **kw)


def start(*args) -> subprocess.Popen:
    return subprocess.Popen([exe(), *map(str, args)], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            stdin=subprocess.DEVNULL, text=True, env=ENV)


def wait_for(path: Path, proc: subprocess.Popen, timeout=30.0) -> bool:
    """Waits until `path` exists (True) or the process ends (False)."""
    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout:
        if path.exists():
            return True
        if proc.poll() is not None:
            return False
        time.sleep(0.01)
    proc.kill()
    pytest.fail(f"{path} did not appear within {timeout} s")


def kill9(proc: subprocess.Popen) -> None:
    proc.send_signal(signal.SIGKILL)
    proc.communicate(timeout=30)


def one_error_line(stderr: str) -> str:
    """Asserts the executable's bad-input report: exactly one line, 'grainca: error: ...'."""
    lines = stderr.splitlines()
    assert len(lines) == 1, stderr
    assert lines[0].startswith("grainca: error: "), stderr
    return lines[0][len("grainca: error: "):]


def read_all(path) -> dict:
    """Everything a run file holds that must be reproducible, as numpy arrays."""
    import h5py

    out = {}
    with h5py.File(path, "r") as f:
        for k in ("time", "step", "cycle", "mean_size", "grading", "size", "z", "x", "lattice",
                  "snapshot_time", "snapshot_step", "snapshots", "crushes", "segregation_swaps", "mixing_swaps"):
            out[k] = f[k][...]
        for k in ("scene", "seed", "steps", "cycles_done", "crushes", "segregation_swaps", "mixing_swaps",
                  "status", "record_every_steps"):
            out["@" + k] = f.attrs[k]
    return out


def assert_identical(a, b) -> None:
    x, y = read_all(a), read_all(b)
    assert x.keys() == y.keys()
    for k in x:
        u, v = x[k], y[k]
        if isinstance(u, np.ndarray):
            assert u.dtype == v.dtype and u.shape == v.shape, k
            # Bit for bit (NaN-free data: snapshots of a finished file are all written).
            assert u.tobytes() == v.tobytes(), k
        else:
            assert u == v, k
    # And the files themselves: the same write sequence, no timestamps.
    assert Path(a).read_bytes() == Path(b).read_bytes()


def tree(d: Path) -> dict:
    """Names and contents of every file under d, to show that nothing changed."""
    return {str(p.relative_to(d)): p.read_bytes() for p in sorted(d.rglob("*")) if p.is_file()}
