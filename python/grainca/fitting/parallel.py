"""Independent CA work of a fit on several cores, with the answer of one.

A CA fit on one core leaves the others idle: a run of a fit's model is small (a 40 x 1000
lattice is below the size where the engine's own threads pay, docs/performance.md), but
much of a fit is made of runs that do not depend on each other: the bootstrap's re-fits
(each with its own seed set, from the first fit's answer) and the continuum check's one run
per seed. :func:`ordered_map` runs such tasks on ``workers`` threads (the engine releases
the GIL while it steps) and returns their results in the order of the tasks, and each task
writes only to what is its own (an ``Objective.fork``), joined afterwards in that order, so
that the fit's every number, its history and its notes are those of one worker, whatever
``workers`` is (tests/python/test_fitting_workers.py).

Ctrl-C reaches the main thread only: it sets the model's ``stop`` event, which every run in a
worker polls (``sampling.record``'s progress callback, about five times a second) and ends
with ``KeyboardInterrupt``; the pool is left when every worker has stopped, and the
interrupt raised again.
"""

from __future__ import annotations

import os
import threading
from concurrent.futures import ThreadPoolExecutor
from typing import Callable, List, Optional, Sequence, TypeVar

T = TypeVar("T")
R = TypeVar("R")


def default_workers() -> int:
    """The CPUs this process may use."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except (AttributeError, OSError):
        return max(1, os.cpu_count() or 1)


def check_workers(workers) -> int:
    """``workers`` as a count (None: :func:`default_workers`); ValueError naming a bad one."""
    if workers is None:
        return default_workers()
    if isinstance(workers, bool) or not isinstance(workers, int) or not 1 <= workers <= 4096:
        raise ValueError(f"workers must be a whole number from 1 to 4096 (got {workers!r})")
    return workers


def ordered_map(fn: Callable[[T], R], items: Sequence[T], workers: int, stop: Optional[threading.Event]) -> List[R]:
    """[fn(x) for x in items], on up to ``workers`` threads, in the order of ``items``. An
    exception of a task is raised for the first such task in order, after every task has ended."""
    items = list(items)
    if workers <= 1 or len(items) <= 1:
        return [fn(x) for x in items]
    pool = ThreadPoolExecutor(max_workers=min(workers, len(items)), thread_name_prefix="grainca-fit")
    futures = [pool.submit(fn, x) for x in items]
    try:
        return [f.result() for f in futures]
    except BaseException:
        # Ctrl-C in the main thread (or a task's error): the runs in progress stop at their next poll
        if stop is not None:
            stop.set()
        for f in futures:
            f.cancel()
        raise
    finally:
        pool.shutdown(wait=True)
