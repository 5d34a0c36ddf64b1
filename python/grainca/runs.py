"""Runs of a scene to an output file from Python: ``grainca.run`` and ``grainca.resume``.

They drive the ``grainca`` executable (``grainca.executable.find_executable``) as a
subprocess, so a run started from Python is the program ``grainca run`` is: the same
writer, the same file, bit for bit, with its checkpoints, its run directory and
``grainca resume`` (docs/output.md). The executable reports its progress as JSON lines
(``--progress-format json``), drawn here as the front ends' one bar (_progress.py).

Ctrl-C (SIGINT) while a run goes is passed on to the executable, which writes a
checkpoint and stops (its exit code 3); then ``KeyboardInterrupt`` is raised, as for
any interrupted Python call, and ``grainca.resume(path)`` (or ``grainca resume
PATH``) carries on from the checkpoint. SIGTERM and SIGHUP (a batch system's stop, a
closed terminal) are passed on as SIGTERM, which the executable also stops on; once
it has, Python exits 3 as the executable does (``SystemExit(3)``), or calls the handler
the program had installed for the signal. The executable runs in a session of its own,
so that only Python hears a terminal's signals and passes each on once, when the
executable catches it (it is never killed before it can checkpoint, nor left running
with its lock after Python has gone).
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import tempfile
import threading
from typing import List, Mapping, Optional, Union

from . import _core
from ._progress import ExecutableProgress
from .executable import find_executable
from .scene import SceneLike, _plain

__all__ = ["run", "resume"]

PathLike = Union[str, "os.PathLike[str]"]

# The executable's exit codes (docs/output.md).
EXIT_DONE, EXIT_FAILED, EXIT_BAD_INPUT, EXIT_INTERRUPTED = 0, 1, 2, 3


def run(scene: SceneLike, out: PathLike, threads: Optional[int] = None, progress: Optional[bool] = None,
        force: bool = False, checkpoint_interval: Optional[float] = None):
    """Run ``scene`` (a TOML file, or a dict of the same structure) to its end and
    write the output file ``out`` (``.h5``), exactly as ``grainca run SCENE -o OUT``.

    While it runs the state is in ``out + ".run/"``, checkpointed every ``[output]
    checkpoint_every`` of model time, every ``checkpoint_interval`` seconds of wall
    time (default 600) and on Ctrl-C. ``threads``: OpenMP threads (default: all;
    the file does not depend on it). ``progress``: a tqdm bar on stderr (``None``:
    only on a terminal). ``force`` replaces an existing ``out`` and discards an
    unfinished run of it.

    Returns the finished file, opened (``grainca.open(out)``). Raises
    ``ValueError`` for bad input (the scene, an ``out`` that exists; nothing is
    written), ``RuntimeError`` if the run failed while running (the last
    checkpoint stands), and ``KeyboardInterrupt`` after Ctrl-C, once the
    checkpoint is written: ``grainca.resume(out)`` continues.
    """
    out = os.fspath(out)
    tmp = None
    if isinstance(scene, (str, os.PathLike)):
        path = os.fspath(scene)
    elif isinstance(scene, Mapping):
        # The executable reads scene files: the canonical text of the dict (it is
        # validated here, with the same messages) in a file of our own.
        text = _core.scene_text(_plain(scene))
        fd, tmp = tempfile.mkstemp(prefix="grainca-scene-", suffix=".toml")
        with os.fdopen(fd, "w", encoding="utf-8") as f:
            f.write(text)
        path = tmp
    else:
        raise TypeError(f"scene must be a path or a dict, not {type(scene).__name__}")
    try:
        cmd = ["run", path, "-o", out] + (["--force"] if force else [])
        return _drive(cmd + _options(threads, checkpoint_interval), out, progress)
    finally:
        if tmp:
            os.remove(tmp)


def resume(out: PathLike, end: Optional[float] = None, threads: Optional[int] = None,
           progress: Optional[bool] = None, checkpoint_interval: Optional[float] = None):
    """Continue the run of ``out`` from its last checkpoint (``out + ".run/"``), or
    run a finished ``out`` on to model time ``end``, exactly as ``grainca resume``:
    the result is bit-identical to a run that was never interrupted. Arguments,
    return value and errors as for :func:`run`."""
    out = os.fspath(out)
    cmd = ["resume", out] + (["--end", repr(float(end))] if end is not None else [])
    return _drive(cmd + _options(threads, checkpoint_interval), out, progress)


def _options(threads, checkpoint_interval) -> List[str]:
    opts = []
    if threads is not None:
        if isinstance(threads, bool) or not isinstance(threads, int) or threads < 1:
            raise ValueError(f"threads must be a positive integer (got {threads!r})")
        opts += ["--threads", str(threads)]
    if checkpoint_interval is not None:
        opts += ["--checkpoint-interval", repr(float(checkpoint_interval))]
    return opts


# The signals that stop a run, and what the executable is sent for each: it checkpoints
# and exits 3 on SIGINT and SIGTERM (cpp/app/run_to_end.hpp), and SIGHUP would kill it.
_PASSED_ON = {signal.SIGINT: signal.SIGINT, signal.SIGTERM: signal.SIGTERM}
if hasattr(signal, "SIGHUP"):
    _PASSED_ON[signal.SIGHUP] = signal.SIGTERM


def _catches(pid: int, sig: int) -> bool:
    """Has process ``pid`` installed its handler for ``sig`` (Linux: SigCgt in
    /proc/PID/status)? Elsewhere False: its first progress line says so instead."""
    try:
        with open(f"/proc/{pid}/status", encoding="ascii") as f:
            for line in f:
                if line.startswith("SigCgt:"):
                    return bool(int(line.split()[1], 16) & (1 << (sig - 1)))
    except (OSError, ValueError):
        pass
    return False


class _PassOn:
    """While the executable runs (in the main thread): SIGINT, SIGTERM and SIGHUP to
    Python are passed on to it, each once it catches the signal (a signal before its
    handler is installed would kill it without a checkpoint), and Python waits for its
    checkpoint and exit. ``received`` is the first signal, ``previous`` the handlers
    they replaced (restored when the run is over)."""

    def __init__(self):
        self.proc: Optional[subprocess.Popen] = None
        self.received: Optional[int] = None
        self.frame = None
        self.pending: List[int] = []
        self.ready = False
        self.previous = {}

    @property
    def active(self) -> bool:
        return bool(self.previous)

    def __enter__(self):
        if threading.current_thread() is threading.main_thread():
            for sig in _PASSED_ON:
                handler = signal.getsignal(sig)
                if handler in (signal.SIG_IGN, None):
                    continue   # ignored: the executable inherits SIG_IGN and ignores it too
                self.previous[sig] = handler
                signal.signal(sig, self._on_signal)
        return self

    def __exit__(self, *exc):
        for sig, handler in self.previous.items():
            signal.signal(sig, handler)

    def _on_signal(self, signum, frame):
        if self.received is None:
            self.received, self.frame = signum, frame
        self.pending.append(_PASSED_ON[signum])
        self.pass_on()

    def started(self, proc: subprocess.Popen) -> None:
        self.proc = proc
        self.pass_on()

    def spoke(self) -> None:
        """The executable printed a line: its handlers are installed (the first thing it does)."""
        self.ready = True
        self.pass_on()

    def pass_on(self) -> None:
        proc = self.proc
        if proc is None or not self.pending or proc.returncode is not None:
            return
        if not self.ready:
            self.ready = all(_catches(proc.pid, s) for s in set(_PASSED_ON.values()))
        if self.ready:
            for sig in self.pending:
                proc.send_signal(sig)
            self.pending.clear()

    def stopped(self, out: str):
        """The executable stopped on a signal passed on to it (exit 3). Then the program's
        own handler of it runs, and if it returns KeyboardInterrupt is raised (the run did
        not finish); without one, SIGINT is KeyboardInterrupt, and SIGTERM or SIGHUP ends
        Python with exit 3 and one line, as the executable."""
        sig, handler = self.received, self.previous.get(self.received)
        name = signal.Signals(sig).name
        msg = f"{out}: interrupted by {name}; a checkpoint was written: grainca.resume({out!r}) continues"
        if callable(handler) and handler is not signal.default_int_handler:
            handler(sig, self.frame)
            raise KeyboardInterrupt(msg)
        if sig == signal.SIGINT:
            raise KeyboardInterrupt(msg)
        print(f"grainca: {msg}", file=sys.stderr)
        raise SystemExit(EXIT_INTERRUPTED)


def _drive(args: List[str], out: str, progress: Optional[bool]):
    from . import io

    exe = find_executable()
    bar, messages = ExecutableProgress(out, progress), []
    with _PassOn() as signals:
        # Its own session when we pass the signals on: a terminal's Ctrl-C or hang-up then
        # reaches only us, and reaches the executable once, from us, when it can checkpoint.
        with subprocess.Popen([exe, *args, "--progress-format", "json"], stdin=subprocess.DEVNULL,
                              stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True, bufsize=1,
                              start_new_session=signals.active) as proc:
            signals.started(proc)
            try:
                while True:
                    try:
                        line = proc.stderr.readline()
                    except KeyboardInterrupt:
                        # Not the main thread, or a handler of our own that raised: Ctrl-C
                        # still means a checkpoint and a stop, not a run left unseen.
                        if proc.poll() is None:
                            proc.send_signal(signal.SIGINT)
                        continue
                    if not line:
                        break
                    signals.spoke()
                    if line.startswith("{"):
                        try:
                            record = json.loads(line)
                            if "event" not in record:  # a checkpoint, a snapshot, a hold: nothing to draw
                                bar.update(record)
                            continue
                        except (ValueError, KeyError):
                            pass
                    messages.append(line.rstrip("\n"))
                code = _wait(proc)
            finally:
                bar.close()
                if proc.poll() is None:  # an exception of our own: do not leave it running unseen
                    proc.send_signal(signal.SIGINT)
                    _wait(proc)
        if code == EXIT_INTERRUPTED and signals.received is not None:
            signals.stopped(out)
    if signals.received is not None:
        # The run ended before the signal reached it (finished, or refused its input):
        # the signal is Python's again, as if it had come just after this call.
        signal.raise_signal(signals.received)
    last = messages[-1] if messages else ""
    if code == EXIT_DONE:
        for m in messages:  # warnings, "already complete"
            print(m, file=sys.stderr)
        return io.open(out)
    if code == EXIT_INTERRUPTED:
        raise KeyboardInterrupt(f"{out}: interrupted; a checkpoint was written: grainca.resume({out!r}) continues")
    msg = last[len("grainca: error: "):] if last.startswith("grainca: error: ") else (last or f"exit code {code}")
    if code == EXIT_BAD_INPUT:
        raise ValueError(msg)
    if code < 0:
        msg = f"the grainca executable was killed by signal {-code}"
    raise RuntimeError(f"{out}: {msg} (the last checkpoint stands: grainca.resume({out!r}) continues)")


def _wait(proc: subprocess.Popen) -> int:
    """Waits for the executable; a second Ctrl-C meanwhile is passed on, not lost."""
    while True:
        try:
            return proc.wait()
        except KeyboardInterrupt:
            if proc.poll() is None:
                proc.send_signal(signal.SIGINT)
