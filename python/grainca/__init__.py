"""grainca: a cellular automaton for comminution, segregation and remixing in granular flows.

The engine is C++ (``grainca._core``); this package owns the names, the keyword
arguments and the documentation.
"""

import sys as _sys


def _command_line() -> bool:
    """Is this ``python -m grainca...`` (a command of ours) being started?"""
    orig = getattr(_sys, "orig_argv", None)   # Python >= 3.10: the interpreter's own arguments
    if orig is not None:
        return any(a == "-m" and b.split(".")[0] == "grainca" for a, b in zip(orig, orig[1:]))
    return _sys.argv[:1] == ["-m"]            # runpy's mark while it imports the package of -m


if _command_line():
    # Ctrl-C while the command's imports run (numpy, scipy, matplotlib: a second or more)
    # ends it with one line and Python's exit code for SIGINT (130), not a traceback. Set
    # before any import, since runpy imports this package before the command's own code.
    def _interrupt_in_one_line(kind, value, tb, _previous=_sys.excepthook):
        if issubclass(kind, KeyboardInterrupt):
            print("grainca: interrupted", file=_sys.stderr)
        else:
            _previous(kind, value, tb)

    _sys.excepthook = _interrupt_in_one_line


from ._core import __version__, have_openmp
from .scene import load_scene, validate_scene
from .simulation import Simulation
from .io import Output, open
from .advise import advise
from .sweep import SweepWarning, sweep
from .runs import resume, run
from .fitting import FitResult, fit, observe

__all__ = ["Simulation", "Output", "open", "run", "resume", "advise", "sweep", "SweepWarning", "fit", "FitResult", "observe", "load_scene", "validate_scene",
           "__version__", "have_openmp"]
