"""Segregation: the pairwise exchange across every face between two rows, and its explicit steps.

Pure numpy: nothing here touches the compiled engine.

Across the face between rows ``lo`` and ``hi = lo + 1`` a grain of class ``a`` below one of
class ``b < a`` swaps with rate ``R(a, b) = A(a) + B(b)`` (docs/continuum.md, section 9):

- ``form="ca"``: the CA's own rule (docs/model.md),
  ``A(a) = (k_s |gdot_lo| / dz) max(a/m_lo - 1, 0)``, ``B(b) = (k_s |gdot_hi| / dz) max(1 - b/m_hi, 0)``,
  with the pair's shared mean ``m_lo = m_hi = (sbar_lo + sbar_hi)/2`` (calibrated) or own-row means (literal);
- ``form="paper"``: ``A(a) = k_s |gdot| a / (m dz)``, ``B(b) = -k_s |gdot| b / (m dz)``, the only
  pairwise rate whose mean field is the paper's flux ``phi (s/sbar - 1)`` for every grading.

Since the rate is a sum of a term in ``a`` and a term in ``b``, the exchange of all pairs
costs cumulative sums over the classes: O(N_z K) per step. Every exchange moves as much
volume up a face as down it, so every row keeps its volume to rounding.
"""

from __future__ import annotations

import numpy as np

from .classes import _excl_cumsum, _excl_rcumsum

#: volume fraction above which a class sets the explicit segregation step (smaller ones are capped)
SIGNIFICANT = 1e-9


class _Segregation:
    """The pairwise exchange across every face; rhs(phi) -> (dphi/dt, loss rate per cell)."""

    def __init__(self, sizes, g, g_face, k_s, dz, form, own_means, literal_dt, dz_ratio):
        self.s, self.g, self.gf, self.k_s, self.dz = sizes, g, g_face, k_s, dz
        self.form, self.own = form, own_means
        self.literal_dt = literal_dt     # None, or the scene's dt for the literal conversion
        self.dz_ratio = dz_ratio         # continuum dz / scene dz (the CA's c lives on the scene's rows)
        K = sizes.size
        self.below = np.tril(np.ones((K, K), dtype=bool), -1)   # [a, b]: b < a
        self._views = {}

    def above(self, k0):
        """The same exchange restricted to classes k0 and up: exact when no row holds anything
        below k0 (an exchange only moves what is there), and cheaper while comminution has
        not yet reached the lower classes."""
        if k0 == 0:
            return self
        if k0 not in self._views:
            v = _Segregation(self.s[k0:], self.g, self.gf, self.k_s, self.dz, self.form, self.own,
                             self.literal_dt, self.dz_ratio)
            self._views[k0] = v
        return self._views[k0]

    def rates(self, phi):
        m = phi @ self.s
        s = self.s
        if self.form == "paper":
            coef = self.k_s * self.gf / (self.dz * 0.5 * (m[:-1] + m[1:]))
            A = coef[:, None] * s[None, :]
            return A, -A
        if self.own:
            ml, mh = m[:-1], m[1:]
        else:
            ml = mh = 0.5 * (m[:-1] + m[1:])
        A = (self.k_s * self.g[:-1] / self.dz)[:, None] * np.maximum(s[None, :] / ml[:, None] - 1.0, 0.0)
        B = (self.k_s * self.g[1:] / self.dz)[:, None] * np.maximum(1.0 - s[None, :] / mh[:, None], 0.0)
        return A, B

    def rhs(self, phi, h=None):
        """(dphi/dt, loss rate per cell). With a sub-step ``h``, no class leaves a row at more
        than 1/(2h) through one face (see ``_cap``)."""
        return self.assemble(self.coefficients(phi), h)

    def loss(self, co):
        P, Q, up, down = co
        loss = np.zeros((P.shape[0] + 1, P.shape[1]))
        loss[:-1] += up
        loss[1:] += down
        return loss

    def coefficients(self, phi):
        """(P, Q, up, down): the rates per unit volume at which each class leaves through each face."""
        P, Q = phi[:-1], phi[1:]
        A, B = self.rates(phi)
        if self.literal_dt is None:
            up = A * _excl_cumsum(Q) + _excl_cumsum(B * Q)            # per unit P_a: partners b < a above
            down = _excl_rcumsum(A * P) + B * _excl_rcumsum(P)       # per unit Q_b: partners a > b below
        else:
            # literal conversion: the brick-wall's effective rate 2p/((2 - p) dt) with p = c = R dt
            # is not a sum of a term in a and one in b: all pairs, O(K^2) per face
            R = np.where(self.below[None], A[:, :, None] + B[:, None, :], 0.0)
            c = R * self.dz_ratio * self.literal_dt
            if np.any(c > 1.0):
                raise ValueError("a segregation pair probability exceeds 1 with the literal conversion: reduce "
                                 "time.dt (the engine refuses the same scene)")
            R = R * 2.0 / (2.0 - c)
            up = np.einsum("fab,fb->fa", R, Q)
            down = np.einsum("fab,fa->fb", R, P)
        return P, Q, up, down

    def assemble(self, co, h=None):
        P, Q, up, down = co
        U, D = P * up, Q * down
        if h is not None:
            U, D, up, down = self._cap(P, Q, up, down, 0.5 / h)
        d = np.zeros((P.shape[0] + 1, P.shape[1]))
        d[:-1] += D - U
        d[1:] += U - D
        return d, self.loss((P, Q, up, down))

    @staticmethod
    def _cap(P, Q, up, down, cap):
        """Limit each class's rate through a face to ``cap`` and rebalance the face.

        The step is chosen for the classes that hold volume (solve: phi > 1e-9); a class
        with almost none can have a far larger rate (one coarse grain's worth of volume in a
        row of fines, whose mean is tiny). Capping its rate keeps it >= 0 without a step
        made for it; scaling the other direction's fluxes of that face by one common factor
        then keeps the volume moved up equal to the volume moved down, so every row keeps
        its volume exactly. Without a capped class nothing changes.
        """
        if not (np.any(up > cap) or np.any(down > cap)):
            return P * up, Q * down, up, down
        up_c, down_c = np.minimum(up, cap), np.minimum(down, cap)
        U, D = P * up_c, Q * down_c
        tu, td = U.sum(axis=1), D.sum(axis=1)
        T = np.minimum(tu, td)
        fu = np.divide(T, tu, out=np.zeros_like(T), where=tu > 0)
        fd = np.divide(T, td, out=np.zeros_like(T), where=td > 0)
        return U * fu[:, None], D * fd[:, None], up_c * fu[:, None], down_c * fd[:, None]


class SegregationSteps:
    """Advances phi by segregation alone over a span, in explicit SSP-RK2 sub-steps.

    Each sub-step is the fraction ``cfl`` of the largest explicit step of the classes that
    hold volume, halved until both Euler stages stay >= 0 (to rounding). ``substeps`` and
    ``retries`` count over every span; more than ``max_steps`` sub-steps is a ValueError.
    """

    def __init__(self, exchange: _Segregation, cfl: float, max_steps: int):
        self.exchange, self.cfl, self.max_steps = exchange, cfl, max_steps
        self.substeps = 0
        self.retries = 0

    def advance(self, phi_all: np.ndarray, span: float) -> np.ndarray:
        # nothing below the lowest occupied class can move: exchange the classes from it up
        occupied = np.flatnonzero(phi_all.max(axis=0) > 0)
        k0 = int(occupied[0]) if occupied.size else 0
        ex = self.exchange.above(k0)
        phi = phi_all[:, k0:]
        t_left = span
        while t_left > 1e-15 * max(1.0, span):
            co = ex.coefficients(phi)
            # the step is set by the classes that hold volume; the rest are capped (_cap)
            rate = float(np.max(np.where(phi > SIGNIFICANT, ex.loss(co), 0.0)))
            h = t_left if rate <= 0 else min(t_left, self.cfl / rate)
            phi, h = self._substep(ex, co, phi, h)
            t_left -= h
            self.substeps += 1
            if self.substeps > self.max_steps or not h > 0:
                raise ValueError(f"segregation: more than {self.max_steps:.0e} explicit sub-steps (k_s |gdot| / dz = "
                                 f"{rate:.3g} at cfl = {self.cfl:g}); the scene's rates are too large for the continuum")
        out = phi_all.copy()
        out[:, k0:] = phi
        return out

    def _substep(self, ex: _Segregation, co, phi: np.ndarray, h: float):
        """One SSP-RK2 (Heun) step from phi, a convex mix of Euler steps: h halved until both
        stages are >= 0 to rounding. Returns (phi after it, the h taken)."""
        while True:
            d1, _ = ex.assemble(co, h)
            p1 = phi + h * d1
            d2, _ = ex.rhs(p1, h) if np.all(p1 >= -1e-13) else (None, None)
            if d2 is not None:
                p2 = 0.5 * (phi + p1 + h * d2)
                if np.all(p2 >= -1e-13):
                    return np.maximum(p2, 0.0), h
            h *= 0.5
            self.retries += 1
