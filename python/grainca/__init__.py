"""grainca: a cellular automaton for comminution, segregation and remixing in granular flows.

The engine is C++ (``grainca._core``); this package owns the names, the keyword
arguments and the documentation. The subpackages (``grainca.continuum``,
``grainca.analysis``, ``grainca.figures``, ...) are imported on first use, so
``import grainca`` then ``grainca.continuum.solve(...)`` works without importing them
all up front.
"""

import importlib
import os as _os
import sys
import sys as _sys
import types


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


#: GOMP_SPINCOUNT unless the user chose OpenMP's wait policy: libgomp reads it when it
#: is loaded, so it is set before grainca._core loads it (grainca._core.wait_spin_count
#: is the engine's value, and a test keeps the two equal; docs/performance.md, Threads).
#: The executables a run starts inherit it. Where libgomp was loaded before grainca
#: (another package that uses it), the process keeps the spin it already has.
_WAIT_SPIN_COUNT = "10000"
if not (_os.environ.get("OMP_WAIT_POLICY") or _os.environ.get("GOMP_SPINCOUNT")):
    _os.environ["GOMP_SPINCOUNT"] = _WAIT_SPIN_COUNT

from ._core import __version__, have_openmp
from .scene import load_scene, validate_scene
from .simulation import Simulation
from .io import Output, open
from .sweep import SweepWarning, sweep
from .runs import resume, run
from .fitting import FitResult, fit, observe

__all__ = ["Simulation", "Output", "open", "run", "resume", "advise", "sweep", "SweepWarning", "fit", "FitResult", "observe", "load_scene", "validate_scene",
           "__version__", "have_openmp"]

#: The modules reachable as attributes of the package, imported when first asked for (PEP 562).
SUBMODULES = ("advise", "analysis", "continuum", "executable", "figures", "fit_cli", "fitting", "io", "reproduce",
              "runs", "scene", "simulation", "sweep")


def __getattr__(name):
    if name == "advise":
        # grainca.advise is the function. It is bound on first use, not at import: then
        # `python -m grainca.advise` runs that module without it being imported twice
        # (runpy's RuntimeWarning).
        from .advise import advise

        globals()["advise"] = advise
        return advise
    if name in SUBMODULES:
        return importlib.import_module(f".{name}", __name__)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__():
    return sorted(set(globals()) | set(SUBMODULES))


class _Package(types.ModuleType):
    # Importing a submodule binds it as an attribute of its package: for grainca.advise
    # and grainca.sweep the attribute is the function of that name, which stays.
    def __setattr__(self, name, value):
        if name in ("advise", "sweep") and isinstance(value, types.ModuleType):
            return
        super().__setattr__(name, value)


sys.modules[__name__].__class__ = _Package
