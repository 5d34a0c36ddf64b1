"""The segregation flux of a bimixture and the checks of its arguments (docs/continuum.md).

Pure numpy: the exact references (exact.py) and the finite-volume schemes
(schemes.py) share these, and nothing here touches the compiled engine.

For smalls (size ``s_small``) and larges (``s_large``), ``phi`` the small volume fraction,
``f(phi) = phi (s_small / sbar - 1)``, ``sbar = phi s_small + (1 - phi) s_large``. Writing
``a = 1 - s_small/s_large``, ``f(phi) = -a phi (1 - phi) / (1 - a phi)``: negative (smalls
sink) and convex, ``f'' = 2 a (1 - a) / (1 - a phi)^3 > 0``.
"""

from __future__ import annotations

import math
from typing import Callable, Union

import numpy as np

__all__ = ["segregation_flux"]

ShearLike = Union[str, Callable[[np.ndarray], np.ndarray]]


def _check_sizes(s_small: float, s_large: float) -> float:
    if not (s_small > 0 and s_large > 0 and math.isfinite(s_small) and math.isfinite(s_large)):
        raise ValueError(f"s_small={s_small} and s_large={s_large} must be finite and > 0")
    if not s_small < s_large:
        raise ValueError(f"s_small={s_small} must be smaller than s_large={s_large}")
    return 1.0 - s_small / s_large


def _check_phi0(phi0: float) -> None:
    if not (0.0 <= phi0 <= 1.0):
        raise ValueError(f"phi0={phi0} must lie in [0, 1]")


def _check_k_s(k_s: float) -> None:
    if not (k_s >= 0 and math.isfinite(k_s)):
        raise ValueError(f"k_s={k_s} must be finite and >= 0")


def _f(phi, a):
    """Small flux per unit k_s |shear_rate|, in terms of a = 1 - s_small/s_large."""
    return -a * phi * (1.0 - phi) / (1.0 - a * phi)


def _df(phi, a):
    return (1.0 - a) / (1.0 - a * phi) ** 2 - 1.0


def _phi_min_flux(a):
    """Where the convex f has its minimum (f' = 0): the sonic point of the Godunov flux."""
    return (1.0 - math.sqrt(1.0 - a)) / a


def segregation_flux(phi, s_small: float = 0.5, s_large: float = 1.0):
    """f(phi) = phi (s_small/sbar - 1): volume flux of smalls per unit k_s |shear_rate|."""
    phi = np.asarray(phi, dtype=float)
    sbar = phi * s_small + (1.0 - phi) * s_large
    return phi * (s_small / sbar - 1.0)


def _shear_rate(shear: ShearLike) -> Callable[[np.ndarray], np.ndarray]:
    if callable(shear):
        return lambda z: np.abs(np.asarray(shear(np.asarray(z, dtype=float)), dtype=float))
    if shear == "simple":
        return lambda z: np.ones_like(np.asarray(z, dtype=float))
    if shear == "inclined":
        # clip: faces at z = 1 must not turn a rounding error into a NaN
        return lambda z: np.sqrt(np.clip(1.0 - np.asarray(z, dtype=float), 0.0, None))
    raise ValueError(f"shear={shear!r} must be 'simple', 'inclined' or a callable shear_rate(z)")
