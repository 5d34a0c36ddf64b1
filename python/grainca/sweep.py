"""Sweeps of scenes from Python (docs/sweeps.md): ``grainca.sweep(SWEEP, OUT, executor=...)``.

The executable does the sweep's logic: ``grainca sweep SWEEP -o OUT --plan`` expands
the sweep file, writes each member's scene to ``OUT/<name>.toml`` and says which
members are complete. Each member that is left is one task for any
``concurrent.futures.Executor`` (by default local threads, each waiting on its
member's process; ``dask.distributed``'s ``client.get_executor()``,
``mpi4py.futures.MPIPoolExecutor``): a module-level function that runs ``grainca
run`` (or ``grainca resume``, for an unfinished run) as its own process, so a task
needs nothing but the executable and the shared directory. The default needs no
process pool, hence no ``if __name__ == "__main__":`` guard: it works the same in a
script, a notebook and the REPL. Then ``grainca sweep SWEEP -o OUT --index-only`` writes
``OUT/index.h5``. Members run this way give the same bytes as the executable's
own sweep, or as a plain ``grainca run`` of the member's scene.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import threading
import warnings
from concurrent.futures import Executor, ThreadPoolExecutor, as_completed
from dataclasses import dataclass, field
from typing import Any, Dict, List, Optional, Tuple, Union

from .executable import find_executable

__all__ = ["sweep", "run_member", "Member", "SweepResult", "SweepWarning"]

PathLike = Union[str, "os.PathLike[str]"]


class SweepWarning(UserWarning):
    """A member of a sweep did not complete; the others ran (its ``error`` says why)."""


@dataclass(frozen=True)
class Member:
    name: str                  #: m0000, m0001, ... in the sweep's expansion order
    params: Dict[str, Any]     #: the swept keys' values, {"segregation.k_s": 0.5, ...}
    status: str                #: "complete", "failed" (ran and failed) or "not run" (see error)
    error: str                 #: why it is not complete ("" if it is)
    path: str                  #: its output, OUT/<name>.h5
    scene: str                 #: its scene file, OUT/<name>.toml

    def describe(self) -> str:
        """``segregation.k_s = 0.5, lattice.seed = 2``: what sets this member apart."""
        return ", ".join(f"{k} = {json.dumps(v)}" for k, v in self.params.items())


@dataclass
class SweepResult:
    members: List[Member]      #: every member, in order
    index: str                 #: OUT/index.h5
    ran: List[str] = field(default_factory=list)  #: the members this call ran (or tried to)

    @property
    def failed(self) -> List[Member]:
        """The members that are not complete."""
        return [m for m in self.members if m.status != "complete"]

    def to_xarray(self):
        """The index as an ``xarray.Dataset`` (loaded), one dimension per swept key
        (or ``member``, in zip mode). Needs xarray and h5netcdf."""
        import xarray as xr

        from .io import check_sweep_index

        with xr.open_dataset(check_sweep_index(self.index), engine="h5netcdf") as ds:
            return ds.load()


def run_member(exe: str, directory: str, name: str, threads: int = 1) -> Tuple[str, int, str]:
    """Runs one member as its own process: ``grainca run DIR/<name>.toml -o
    DIR/<name>.h5``, or ``grainca resume DIR/<name>.h5`` if its run directory
    ``DIR/<name>.h5.run/`` holds an unfinished run. A task for any executor.

    Returns ``(name, returncode, last line of stderr)``.
    """
    p = subprocess.run(_member_command(exe, directory, name, threads), stdin=subprocess.DEVNULL,
                       stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    lines = p.stderr.strip().splitlines()
    return name, p.returncode, lines[-1] if lines else ""


def _member_command(exe: str, directory: str, name: str, threads: int) -> List[str]:
    if not (os.path.isfile(exe) and os.access(exe, os.X_OK)):
        exe = find_executable()  # a worker on another machine: its own installation
    output = os.path.join(directory, name + ".h5")
    if os.path.isdir(output + ".run"):
        cmd = [exe, "resume", output]
    else:
        cmd = [exe, "run", os.path.join(directory, name + ".toml"), "-o", output]
    return cmd + ["--quiet", "--threads", str(int(threads))]


class _Processes:
    """The members' processes that the default executor's threads wait on, so that
    Ctrl-C reaches them (from a notebook only this process gets the signal)."""

    def __init__(self):
        self._lock = threading.Lock()
        self._running = set()
        self.stopping = False

    def run_member(self, exe: str, directory: str, name: str, threads: int) -> Tuple[str, int, str]:
        with self._lock:
            if self.stopping:
                return name, 3, "grainca: interrupted before it started"
            p = subprocess.Popen(_member_command(exe, directory, name, threads), stdin=subprocess.DEVNULL,
                                 stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
            self._running.add(p)
        try:
            _, err = p.communicate()
        finally:
            with self._lock:
                self._running.discard(p)
        lines = err.strip().splitlines()
        return name, p.returncode, lines[-1] if lines else ""

    def interrupt(self) -> None:
        """SIGINT to every running member: each writes a checkpoint and stops (exit 3)."""
        with self._lock:
            self.stopping = True
            for p in self._running:
                if p.poll() is None:
                    p.send_signal(signal.SIGINT)


def _message(returncode: int, last_line: str) -> str:
    """The reason a member's process gave, as one line."""
    if returncode < 0:
        return f"killed by signal {-returncode}"
    for prefix in ("grainca: error: ", "grainca: "):
        if last_line.startswith(prefix):
            return last_line[len(prefix):]
    return last_line or f"exit code {returncode}"


def _grainca(exe: str, *args: str) -> subprocess.CompletedProcess:
    p = subprocess.run([exe, *args], stdin=subprocess.DEVNULL, capture_output=True, text=True)
    if p.returncode != 0:
        msg = _message(p.returncode, (p.stderr.strip().splitlines() or [""])[-1])
        if p.returncode == 2:
            raise ValueError(msg)
        raise RuntimeError(f"grainca {args[0]} {' '.join(args[1:])}: {msg}")
    return p


def _write_error(path: str, message: Optional[str]) -> None:
    """OUT/<name>.error: the member's last failure, which the index reports
    (written aside, then renamed, like the executable's; removed when it completes)."""
    if message is None:
        if os.path.exists(path):
            os.remove(path)
        return
    tmp = path + ".tmp"
    with open(tmp, "w", encoding="utf-8") as f:
        f.write(message.replace("\n", " ") + "\n")
    os.replace(tmp, path)


def sweep(sweep: PathLike, out: PathLike, executor: Optional[Executor] = None,
          threads: Optional[int] = None, progress: Optional[bool] = None) -> SweepResult:
    """Run a sweep of scenes (docs/sweeps.md) into the directory ``out``.

    ``sweep`` is a sweep file. Every member that is not complete yet runs as one
    task on ``executor`` (any ``concurrent.futures.Executor``; by default
    ``os.cpu_count()`` local threads, each waiting on one member's ``grainca run``
    process: no process pool, so no ``__main__`` guard is needed), each with
    ``threads`` OpenMP threads (default 1). Complete members are skipped, and a
    member whose run was interrupted is resumed, so calling this again finishes
    what is missing. ``progress``: a tqdm bar of the members done (``None``: only
    on a terminal). Ctrl-C stops it: with the default executor the running members
    write a checkpoint and stop, and ``KeyboardInterrupt`` is raised; call again
    to continue.

    A member that fails does not stop the others: it is reported with a
    ``SweepWarning`` once all have run, and in the result (``.failed``). A bad sweep
    file raises ``ValueError`` with the executable's message, and nothing runs.
    Returns a ``SweepResult``: the members, the index path and ``.to_xarray()``.
    """
    exe = find_executable()
    sweep = os.fspath(sweep)
    out = os.path.abspath(os.fspath(out))  # the tasks may run in another directory
    threads = 1 if threads is None else int(threads)
    if threads < 1:
        raise ValueError(f"threads must be >= 1 (got {threads})")

    plan = [json.loads(line) for line in _grainca(exe, "sweep", sweep, "-o", out, "--plan").stdout.splitlines()]
    todo = [p["name"] for p in plan if not p["complete"] and "error" not in p]
    outcome: Dict[str, Optional[str]] = {}   # name -> None (complete) or the reason it failed
    for name in todo:   # tried again now: an earlier failure no longer holds
        _write_error(os.path.join(out, name + ".error"), None)
    if todo:
        if executor is None:
            # Threads, not processes: each member is a process of its own already,
            # and threads need no __main__ guard (a script, a notebook, the REPL).
            procs = _Processes()
            with ThreadPoolExecutor(max_workers=min(len(todo), os.cpu_count() or 1)) as pool:
                outcome = _run_all(pool, exe, out, todo, threads, progress, procs)
        else:
            outcome = _run_all(executor, exe, out, todo, threads, progress)
    for name, error in outcome.items():
        _write_error(os.path.join(out, name + ".error"), error)
    _grainca(exe, "sweep", sweep, "-o", out, "--index-only")

    members = []
    for p in plan:
        name = p["name"]
        if p["complete"] or (name in outcome and outcome[name] is None):
            status, error = "complete", ""
        elif "error" in p:
            status, error = "not run", p["error"]
        else:
            status, error = "failed", outcome.get(name) or "not run"
        members.append(Member(name=name, params=p["params"], status=status, error=error, path=p["output"],
                              scene=p["scene"]))
    result = SweepResult(members=members, index=os.path.join(out, "index.h5"), ran=todo)
    for m in result.failed:
        warnings.warn(f"grainca: member {m.name} ({m.describe()}): {m.error}", SweepWarning, stacklevel=2)
    return result


def _run_all(executor: Executor, exe: str, out: str, names: List[str], threads: int,
             progress: Optional[bool] = None, procs: Optional[_Processes] = None) -> Dict[str, Optional[str]]:
    from ._progress import Bar

    task = procs.run_member if procs is not None else run_member
    futures = {executor.submit(task, exe, out, name, threads): name for name in names}
    outcome: Dict[str, Optional[str]] = {}
    bar = Bar(len(names), "member", desc=os.path.basename(out), enabled=progress)
    try:
        for fut in as_completed(futures):
            name = futures[fut]
            bar.to(bar.n + 1)
            try:
                _, code, last = fut.result()
            except Exception as e:  # the task itself failed (a worker died): this member only
                outcome[name] = f"the task failed: {type(e).__name__}: {e}"
                continue
            outcome[name] = None if code == 0 else _message(code, last)
    except BaseException:
        for fut in futures:  # Ctrl-C: start nothing more; running members checkpoint on the signal
            fut.cancel()
        if procs is not None:
            procs.interrupt()  # from a terminal they have it already; from a notebook only we do
        raise
    finally:
        bar.close()
    return outcome
