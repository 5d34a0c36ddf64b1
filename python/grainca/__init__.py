"""grainca: a cellular automaton for comminution, segregation and remixing in granular flows.

The engine is C++ (``grainca._core``); this package owns the names, the keyword
arguments and the documentation.
"""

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
