"""Continuum models of the segregation, mixing and comminution rules (docs/continuum.md).

Two kinds of thing, which share no code with the CA:

- exact references and finite-volume schemes for a bimixture of smalls and larges
  (``bidisperse_exact``, ``bidisperse_shocks``, ``bidisperse_inverted_exact``,
  ``bidisperse_steady``, ``mixing_exact``, ``finite_volume``): pure numpy/scipy;
- the paper's equivalent continuum model for any scene it can express
  (``solve``, ``expressible``, ``ContinuumResult``).

The modules, each importing only those above it (no circle: the output never imports
the solver):

    flux.py           the bimixture's flux f(phi) and the checks of its arguments
    exact.py          the exact references                       (numpy/scipy)
    schemes.py        finite volumes: Godunov, Lax-Wendroff, MUSCL; l1_error (numpy)
    classes.py        size classes and the scene's start on them  (numpy)
    segregation.py    the pairwise exchange across faces, its explicit sub-steps
    comminution.py    breakage on log classes, its explicit sub-steps
    mixing.py         backward Euler diffusion of every class
    scope.py          expressible: what the continuum cannot express     (_core, via grainca.scene)
    output.py         a result written in the engine's output layout     (_core, h5py)
    result.py         ContinuumResult: cdf, grading, to_xarray, write    (_core for the scene text)
    solver.py         solve: the arguments, the grid, the model, the splitting loop (_core, via grainca.scene)

The compiled engine (``_core``) is touched only where marked: validating a scene, asking
which of its rules are on (``grainca.scene.rules_on``, the engine's own test), and writing
the scene's canonical text.
"""

from .classes import engine_size_edges
from .exact import (Shocks, bidisperse_exact, bidisperse_inverted_exact, bidisperse_mean_size, bidisperse_shocks,
                    bidisperse_steady, mixing_exact)
from .schemes import STABILITY_LIMITS, finite_volume, l1_error
from .flux import segregation_flux
from .result import ContinuumResult
from .scope import expressible
from .solver import FORMS, solve

__all__ = [
    "segregation_flux",
    "bidisperse_exact",
    "bidisperse_mean_size",
    "bidisperse_shocks",
    "bidisperse_inverted_exact",
    "bidisperse_steady",
    "mixing_exact",
    "finite_volume",
    "l1_error",
    "Shocks",
    "STABILITY_LIMITS",
    "solve",
    "ContinuumResult",
    "FORMS",
    "expressible",
    "engine_size_edges",
]
