"""The exact reduction of a CA fit's residuals: as many numbers as the CA values they are read from.

A block of observations that outnumbers, along time or height, the CA values it is
interpolated from (``sampling``'s rule: each observation a linear combination of two
values) carries no more information than those values: its residual vector is replaced
by its coordinates in an orthonormal basis of their span, with the same sums of squares
and inner products, so the same fit, in memory proportional to the model, not the data.
"""

from __future__ import annotations

from typing import Optional

import numpy as np


class Axis:
    """Observations along one axis (time, height) as linear interpolations of the model's
    values there: o_a = (1 - f_a) g[i0_a] + f_a g[i1_a], i.e. o = A g. With more
    observations than values, and the values fixed by them (A^T A = U^T U, banded
    Cholesky, well conditioned), ``reduce`` gives the part of x in A's span in orthonormal
    coordinates, U^-T A^T x: as many numbers as values, the same inner products with
    anything in the span."""

    def __init__(self, i0, i1, f, n: int):
        from scipy import sparse
        from scipy.linalg import LinAlgError, cholesky_banded

        self.U = None
        m = len(i0)
        self.A = sparse.csr_matrix((np.concatenate([1 - f, f]), (np.concatenate([np.arange(m)] * 2),
                                                                  np.concatenate([i0, i1]))), shape=(m, n))
        if m <= n or np.any(np.abs(np.asarray(i1) - np.asarray(i0)) > 1):
            return
        H = (self.A.T @ self.A).tocsr()
        ab = np.zeros((2, n))            # upper banded form: superdiagonal, diagonal
        ab[1] = H.diagonal()
        ab[0, 1:] = H.diagonal(1)
        try:
            U = cholesky_banded(ab)
        except LinAlgError:
            return                       # values the observations do not fix: keep every observation
        if U[1].min() <= 1e-6 * U[1].max():
            return
        self.U = U

    def reduce(self, x: np.ndarray) -> np.ndarray:
        """x (along axis 0) reduced, if this axis reduces; else x."""
        from scipy.linalg import solve_banded

        if self.U is None:
            return x
        b = self.A.T @ x.reshape(x.shape[0], -1)
        lower = np.zeros_like(self.U)    # U^T in lower banded form: diagonal, subdiagonal
        lower[0], lower[1, :-1] = self.U[1], self.U[0, 1:]
        return solve_banded((1, 0), lower, b).reshape((-1,) + x.shape[1:])


class Reduction:
    """A CA block's residual vector r = w (p - d), p = (A_t x A_z) g linear in the CA's values
    g, replaced by Q^T r for an orthonormal basis Q of that span (each axis its Axis):
    |r|^2 = |Q^T r|^2 + c0, with c0 = w^2 (|d|^2 - |Q^T d|^2) the same for every model
    evaluation, and every regression and curvature of the fit, which see the residuals only
    through their differences, slopes and sums of squares, the same. A constant weight only
    (per-point weights are not separable along the axes)."""

    def __init__(self, axes, data: np.ndarray, weight: float):
        self.axes, self.weight = axes, weight
        self.data = self._reduce(data)
        self.c0 = weight ** 2 * max(0.0, float(np.sum(data ** 2)) - float(np.sum(self.data ** 2)))
        self.size = self.data.size       # components kept
        self.count = data.size           # observations they stand for

    @classmethod
    def of(cls, axes, data: np.ndarray, wt: np.ndarray) -> Optional["Reduction"]:
        if all(a.U is None for a in axes) or np.ptp(wt) != 0:
            return None
        return cls(axes, data, float(wt[0]))

    def _reduce(self, x: np.ndarray) -> np.ndarray:
        x = self.axes[0].reduce(x)                                    # time: axis 0
        return np.moveaxis(self.axes[1].reduce(np.moveaxis(x, 1, 0)), 0, 1)   # height: axis 1

    def residual(self, prediction: np.ndarray) -> np.ndarray:
        return (self._reduce(prediction) - self.data).ravel() * self.weight

