"""Helpers for the tests of the grainca executable (not a test module)."""

from __future__ import annotations

import contextlib
import json
import os
import signal
import subprocess
import threading
import time
from pathlib import Path
from typing import Optional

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


# Three rules, records, checkpoints and a snapshot; a fraction of a second (the
# reliability tests' scene: damage, races and fallbacks are tried on it).
RECORDED = """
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


# One row (N_z = 1), closed comminution: the alpha figure and every one-row figure.
ONE_ROW = """
[lattice]
nz = 1
nx = 4000
seed = 2
[time]
dt = 0.05
end = 3.0
[initial]
kind = "powerlaw"
alpha = -2
[comminution]
beta = 0.3
[output]
every = 0.25
"""


# Three stations of 6 x 24 cells, segregation and mixing (no comminution: sizes never
# change, so volume balances bin by bin), a bidisperse inflow, records, checkpoints and
# two snapshots: 60 steps, milliseconds. u_i dt / dx = z_i 0.01 / 0.25 <= 0.04.
FLOW = """
description = "flow test"
[lattice]
nz = 6
nx = 24
seed = 5
[time]
dt = 0.01
end = 0.6
[initial]
kind = "powerlaw"
alpha = -2
[segregation]
k_s = 0.5
[mixing]
D = 0.002
[flow]
stations = 3
dx = 0.25
[flow.inflow]
kind = "bidisperse"
small = 0.2
large = 1.0
fraction_small = 0.5
[output]
every = 0.05
checkpoint_every = 0.2
snapshots = [0.0, 0.3]
"""


# OpenMP threads that spin while they wait make a busy shared machine crawl; the
# results do not depend on it.
ENV = dict(os.environ, OMP_WAIT_POLICY="PASSIVE")


# A guard against a hung program, never a wait: every wait below ends on an event the
# program produces (a line, a file), and this only turns a hang into a failure. Ten
# times the slowest such wait seen on the loaded 2-core test machine.
HANG = 600.0


def run(*args, timeout=HANG, **kw) -> subprocess.CompletedProcess:
    return subprocess.run([exe(), *map(str, args)], capture_output=True, text=True, timeout=timeout,
                          stdin=subprocess.DEVNULL, env=ENV, **kw)


def hold_env(step: int, output: Optional[str] = None, notify: Optional[Path] = None, env=None) -> dict:
    """The environment of a run that holds at `step` (GRAINCA_HOLD_AT_STEP, docs/output.md):
    it stops stepping there until SIGUSR1 (carry on) or SIGINT/SIGTERM (checkpoint, exit 3),
    so a test acts on a run that is certainly in the middle, on a machine of any speed.
    `output`: only the run of that output file name holds; `notify`: the file the hold's
    JSON record is written to when it begins (for front ends that read the executable's stderr)."""
    e = dict(ENV if env is None else env, GRAINCA_HOLD_AT_STEP=str(step))
    if output is not None:
        e["GRAINCA_HOLD_OUTPUT"] = output
    if notify is not None:
        e["GRAINCA_HOLD_NOTIFY"] = str(notify)
    return e


def start(*args, hold_at: Optional[int] = None, json: bool = False, env=None) -> subprocess.Popen:
    """The executable started with `args`; `hold_at`: it holds at that step (hold_env);
    `json`: its progress and events as JSON records on stderr (read them with wait_event).
    Use it in a `with running(...)` block, or close it on every path."""
    e = ENV if env is None else env
    if hold_at is not None:
        e = hold_env(hold_at, env=e)
    argv = [exe(), *map(str, args)] + (["--progress-format", "json"] if json else [])
    return subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE, stdin=subprocess.DEVNULL,
                            text=True, env=e)


@contextlib.contextmanager
def running(*args, popen: Optional[subprocess.Popen] = None, **kw):
    """A started process (start(*args, **kw), or `popen`) that is killed if still running
    and whose pipes are closed when the block ends, on every path: a failed assertion
    leaks nothing into a later test."""
    proc = popen if popen is not None else start(*args, **kw)
    try:
        yield proc
    finally:
        close(proc)


def close(proc: subprocess.Popen) -> None:
    if proc.poll() is None:
        proc.kill()
    for f in (proc.stdin, proc.stdout, proc.stderr):
        if f is not None:
            f.close()
    proc.wait()


def wait_event(proc: subprocess.Popen, event: str, step: Optional[int] = None) -> dict:
    """Reads the run's JSON records (start(..., json=True)) until the first `event`
    ("checkpoint", "snapshot", "hold") at `step` (any if None), and returns it. Fails,
    with what the program said, if it ends first."""
    seen = []
    guard = threading.Timer(HANG, proc.kill)
    guard.start()
    try:
        for line in iter(proc.stderr.readline, ""):
            seen.append(line)
            if line.startswith("{"):
                rec = json.loads(line)
                if rec.get("event") == event and (step is None or rec["step"] == step):
                    return rec
    finally:
        guard.cancel()
    pytest.fail(f"the program ended (exit {proc.wait()}) before its {event} event: " + "".join(seen[-20:]))


def wait_for(path: Path, proc: subprocess.Popen, timeout=HANG) -> bool:
    """Waits until the program makes `path` (True) or ends (False). For a run that
    holds (hold_env) or a file made before anything can end, never for a race."""
    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout:
        if path.exists():
            return True
        if proc.poll() is not None:
            return False
        time.sleep(0.01)
    proc.kill()
    pytest.fail(f"{path} did not appear within {timeout} s: the program hangs")


def kill9(proc: subprocess.Popen) -> None:
    proc.send_signal(signal.SIGKILL)
    proc.communicate(timeout=HANG)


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


def datasets(path) -> dict:
    """Every dataset of an HDF5 file by name: its dtype, shape and bytes (strings as their repr)."""
    import h5py

    out = {}
    with h5py.File(path, "r") as f:
        def visit(name, obj):
            if isinstance(obj, h5py.Dataset):
                a = obj[...]
                out[name] = (a.dtype.str, a.shape, a.tobytes() if a.dtype.kind != "O" else repr(a.tolist()))
        f.visititems(visit)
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
