"""Mixing: each size class diffuses with the same D, in backward Euler steps.

Pure numpy/scipy: nothing here touches the compiled engine.
"""

from __future__ import annotations

import numpy as np
from scipy.linalg import solve_banded


def _diffuse(phi, lam):
    """Backward Euler step of phi_t = D phi_zz (lam = D dt/dz^2), no flux through the walls.

    (I - lam L) phi_new = phi: L's columns sum to zero, so each class keeps its volume, and
    L 1 = 0, so each row's total stays 1; the matrix is an M-matrix, so phi stays >= 0.
    """
    nz = phi.shape[0]
    if nz == 1 or lam == 0:
        return phi
    ab = np.zeros((3, nz))
    ab[0, 1:] = -lam
    ab[2, :-1] = -lam
    ab[1, :] = 1.0 + 2.0 * lam
    ab[1, 0] = ab[1, -1] = 1.0 + lam
    return solve_banded((1, 1), ab, phi)


class MixingSteps:
    """Advances phi by mixing alone over a span: one backward Euler step (unconditionally stable)."""

    def __init__(self, D: float, dz: float):
        self.D, self.dz = D, dz

    def advance(self, phi: np.ndarray, span: float) -> np.ndarray:
        return _diffuse(phi, self.D * span / (self.dz * self.dz))
