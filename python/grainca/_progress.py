"""The one progress bar of the Python front ends: grainca.run and grainca.resume (so
``python -m grainca``), ``Simulation.run(progress=True)``, grainca.sweep and
``python -m grainca.reproduce`` all draw this bar, in this format, on stderr.

The executable draws its own line for people (cpp/app/progress_line.hpp); for a
program it prints the same moments as JSON lines (``--progress-format json``), and
:class:`ExecutableProgress` turns those into this bar.
"""

from __future__ import annotations

import os
import sys
from typing import Optional

__all__ = ["Bar", "ExecutableProgress"]


class Bar:
    """A bar to ``total`` (None: unknown) in ``unit``s. ``enabled``: True draws it,
    False never, None only when stderr is a terminal (not in a log, a pipe or CI)."""

    def __init__(self, total, unit: str, desc: Optional[str] = None, enabled: Optional[bool] = None,
                 initial=0):
        from tqdm import tqdm

        self._bar = tqdm(total=total, initial=initial, unit=unit, desc=desc, file=sys.stderr, dynamic_ncols=True,
                         disable=None if enabled is None else not enabled)

    @property
    def n(self):
        return self._bar.n

    def to(self, n, postfix: Optional[str] = None) -> None:
        """Set the count to ``n`` (it may start anywhere, as a resumed run does)."""
        if postfix is not None:
            self._bar.set_postfix_str(postfix, refresh=False)
        self._bar.update(n - self._bar.n)

    def describe(self, desc: str) -> None:
        """What the bar is at now, before it (a problem of a study, say)."""
        self._bar.set_description(desc)

    def write(self, message: str) -> None:
        """A line above the bar (an error of one run among many)."""
        self._bar.write(message, file=sys.stderr)

    def close(self) -> None:
        self._bar.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


class ExecutableProgress:
    """The bar of a run of the executable, fed its JSON progress lines: steps to
    time.end, or cycles with [cycles]; it starts where a resumed run is."""

    def __init__(self, out: str, enabled: Optional[bool]):
        self.out, self.enabled, self.bar, self.cycles = out, enabled, None, False

    def update(self, p: dict) -> None:
        if self.enabled is False:
            return
        if self.bar is None:
            self.cycles = p.get("cycles") is not None
            total = p["cycles"] if self.cycles else p.get("end_step")
            self.bar = Bar(total, "cycle" if self.cycles else "step", desc=os.path.basename(self.out),
                           enabled=self.enabled, initial=p["cycles_done"] if self.cycles else p["step"])
        self.bar.to(p["cycles_done"] if self.cycles else p["step"], f"t = {p['time']:.4g}")

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()
