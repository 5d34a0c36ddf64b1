"""Comminution on log-spaced classes, and its explicit steps.

Pure numpy: nothing here touches the compiled engine.

Class ``k`` breaks at ``b = k_b |gdot_i|`` times the probability that its two neighbours,
drawn independently from the row's grading, make it eligible (docs/continuum.md, section
10); fragments ``U s'`` with ``U`` uniform (``P(s | s') = 1/s'``). Breakage moves volume
between the classes of one row, so every row keeps its volume to rounding.
"""

from __future__ import annotations

import math

import numpy as np

from .classes import _Classes, _excl_cumsum, _excl_rcumsum


class _Comminution:
    """Breakage on log-spaced classes: death b P_elig(s) phi, fragments U s'."""

    def __init__(self, cl: _Classes, b_row, beta, quad=4, eps=1e-4):
        self.cl, self.b, self.beta = cl, b_row, beta
        e, h = cl.edges, cl.h
        K = cl.sizes.size
        # fragments of a class-k grain (its size log-uniform on [e_k, e_k+1]) land in a class
        # j < k in proportion to (e_j+1 - e_j) * mean(1/s') = dE_j c_k; the rest, 1 - e_k c_k,
        # stays in k. Class 0 is the floor: what breaks there stays there.
        self.c = (1.0 / e[:-1] - 1.0 / e[1:]) / h
        self.stay_loss = e[:-1] * self.c
        self.gain_w = np.diff(e)
        self.gain_w[0] = e[1]            # class 0 also takes the fragments below the floor
        self.stay_loss[0] = 0.0
        mu = math.log((math.exp(h) - 1.0) / h)   # ln(class mean / lower edge)
        self.terms = [self._terms(mu + math.log(2.0 * (1.0 + beta)), quad, eps, h, K)]
        self.terms.append(self._terms(mu + math.log(2.0 * (1.0 - beta)), quad, eps, h, K) if beta < 1 else None)

    @staticmethod
    def _terms(c, Q, eps, h, K):
        """Gather pattern for G_m = P(x + y <= v_m), ln v_m = u_m + c, on the uniform log grid.

        G(v) = int f(x) F(v - x) dx; with x = v e^a, F(v - x) = F at ln v + ln(1 - e^a), a fixed
        offset from u_m for each sub-point of class m + d: the same pattern for every m.
        Classes with x < eps v are lumped with F(v - x) ~ F(v).
        """
        d_lo = int(math.floor((math.log(eps) + c) / h))
        d_hi = int(math.ceil(c / h)) + 1
        ds, ns, ws = [], [], []
        for d in range(d_lo, d_hi + 1):
            for q in range(Q):
                a = d * h + (q + 0.5) * h / Q - c
                if a >= -1e-12:
                    continue
                tau = (c + math.log(-math.expm1(a))) / h
                n = math.floor(tau)
                ds.append(d), ns.append(n), ws.append(tau - n)
        # sub-points of one class that read F at the same class merge: sum their weights
        pairs = {}
        for d, n, w in zip(ds, ns, ws):
            cnt, wsum = pairs.get((d, n), (0, 0.0))
            pairs[(d, n)] = (cnt + 1, wsum + w)
        tau_c = c / h
        return dict(pairs=[(d, n, cnt / Q, wsum / Q) for (d, n), (cnt, wsum) in sorted(pairs.items())],
                    d_lo=d_lo, n_c=math.floor(tau_c), w_c=tau_c - math.floor(tau_c))

    @staticmethod
    def _G(phi, T):
        """G_m for every row and class: a sum over the merged (d, n) pairs of products of
        shifted copies of phi and of its cumulative sum (slices of padded arrays, no gathers)."""
        nz, K = phi.shape
        offs = [abs(d) for d, _, _, _ in T["pairs"]] + [abs(n) for _, n, _, _ in T["pairs"]]
        pad = 2 + max(offs + [abs(T["d_lo"]), abs(T["n_c"])])
        ph = np.zeros((nz, K + 2 * pad))
        ph[:, pad:pad + K] = phi
        Fc = np.zeros((nz, K + 2 * pad))
        Fc[:, pad:pad + K] = _excl_cumsum(phi)
        Fc[:, pad + K:] = 1.0
        G = np.zeros((nz, K))
        for d, n, cnt, wsum in T["pairs"]:
            G += ph[:, pad + d:pad + d + K] * (cnt * Fc[:, pad + n:pad + n + K] + wsum * ph[:, pad + n:pad + n + K])
        n_c, w_c, d_lo = T["n_c"], T["w_c"], T["d_lo"]
        Fv = Fc[:, pad + n_c:pad + n_c + K] + w_c * ph[:, pad + n_c:pad + n_c + K]
        return G + Fc[:, pad + d_lo:pad + d_lo + K] * Fv

    def eligible(self, phi):
        """P(|s_k - (x + y)/2| <= beta s_k) with x, y independent draws from the row's grading.

        Only the classes from the lowest one holding volume up are computed: below it there is
        nothing to break, and G there needs no mass from below.
        """
        occupied = np.flatnonzero(phi.max(axis=0) > 0)
        out = np.zeros_like(phi)
        if occupied.size == 0:
            return out
        k0 = int(occupied[0])
        sub = phi[:, k0:]
        up = self._G(sub, self.terms[0])
        lo = self._G(sub, self.terms[1]) if self.terms[1] is not None else 0.0
        out[:, k0:] = np.clip(up - lo, 0.0, 1.0)
        return out

    def rhs(self, phi):
        death = self.b[:, None] * self.eligible(phi) * phi
        d = self.gain_w[None, :] * _excl_rcumsum(self.c[None, :] * death) - self.stay_loss[None, :] * death
        return d


class ComminutionSteps:
    """Advances phi by comminution alone over a span, in explicit SSP-RK2 sub-steps of at most
    ``cfl / max(b)``."""

    def __init__(self, breakage: _Comminution, cfl: float):
        self.breakage, self.cfl = breakage, cfl

    def advance(self, phi: np.ndarray, span: float) -> np.ndarray:
        com = self.breakage
        t_left = span
        while t_left > 1e-15 * max(1.0, span):
            h = t_left
            rate = float(np.max(com.b))
            if rate > 0:
                h = min(h, self.cfl / rate)
            d1 = com.rhs(phi)
            p1 = phi + h * d1
            p2 = 0.5 * (phi + p1 + h * com.rhs(p1))
            phi = np.maximum(p2, 0.0)
            t_left -= h
        return phi
