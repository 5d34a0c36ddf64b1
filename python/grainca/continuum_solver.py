"""The paper's equivalent continuum model, solved for any scene it can express.

    grainca.continuum.solve(scene, times, form="ca" | "paper", ...)

State: ``phi[i, k]``, the volume fraction of row ``i`` held by size class ``k``
(``sum_k phi[i, k] = 1``: a row is ``N_x`` cells of equal volume, and so is a
row of the continuum). Every mechanism is written as an exchange of volume
between two rows (segregation, mixing) or between two classes of one row
(comminution), so every row keeps its volume to rounding, whatever the step.

Segregation across the face between rows ``lo`` and ``hi = lo + 1``: a grain of
class ``a`` below one of class ``b < a`` swaps with rate ``R(a, b) = A(a) + B(b)``
(docs/continuum.md, section 9):

- ``form="ca"``: the CA's own rule (docs/model.md),
  ``A(a) = (k_s |gdot_lo| / dz) max(a/m_lo - 1, 0)``, ``B(b) = (k_s |gdot_hi| / dz) max(1 - b/m_hi, 0)``,
  with the pair's shared mean ``m_lo = m_hi = (sbar_lo + sbar_hi)/2`` (calibrated) or own-row means (literal);
- ``form="paper"``: ``A(a) = k_s |gdot| a / (m dz)``, ``B(b) = -k_s |gdot| b / (m dz)``, the only
  pairwise rate whose mean field is the paper's flux ``phi (s/sbar - 1)`` for every grading.

Since the rate is a sum of a term in ``a`` and a term in ``b``, the exchange of all
pairs costs cumulative sums over the classes: O(N_z K) per step.

Mixing: each class diffuses with ``D`` (backward Euler, one tridiagonal solve for all
classes). Comminution (log-spaced classes only): class ``k`` breaks at
``b = k_b |gdot_i|`` times the probability that its two neighbours, drawn
independently from the row's grading, make it eligible; fragments ``U s'`` with
``U`` uniform (``P(s | s') = 1/s'``).
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass, field
from typing import Any, Mapping, Optional, Sequence

import numpy as np
from scipy.linalg import solve_banded

__all__ = ["solve", "ContinuumResult", "FORMS", "engine_size_edges", "expressible"]

FORMS = ("ca", "paper")
#: the largest number of distinct initial sizes kept as exact point classes (no comminution)
MAX_POINT_CLASSES = 64
#: volume fraction above which a class sets the explicit segregation step (smaller ones are capped)
SIGNIFICANT = 1e-9
#: bounds of solve's arguments: beyond them a solve would not end in any reasonable time
#: (each splitting step or sub-step costs at least tens of microseconds)
MAX_STEPS = 10**7          #: splitting steps, and sub-steps of each rule, over the whole solve
MAX_CLASSES = 10**5        #: size classes
MAX_QUAD = 256             #: sub-points per class of the eligibility integral
MAX_NZ = 2**31             #: rows (the scene's bound on lattice.nz)


# --------------------------------------------------------------------------- #
# What the continuum can express
# --------------------------------------------------------------------------- #

def _rules(sc: Mapping[str, Any]) -> dict:
    return {"comminution": "comminution" in sc and sc["comminution"].get("k_b", 0) > 0,
            "segregation": "segregation" in sc and sc["segregation"].get("k_s", 0) > 0,
            "mixing": "mixing" in sc and sc["mixing"].get("D", 0) > 0}


def _why_not(sc: Mapping[str, Any]) -> Optional[str]:
    """None if the continuum can express the (canonical) scene, else the reason, naming the key."""
    rules = _rules(sc)
    if "cycles" in sc:
        return ("[cycles]: cycles of crushing reshuffle neighbours along x, and the continuum's internal "
                "coordinate s keeps no neighbours to reshuffle (the paper's own point)")
    kind = sc["initial"]["kind"]
    if kind == "array":
        return "initial.kind = \"array\": a lattice of individual cells has no continuum grading to start from"
    if rules["segregation"] and sc["segregation"].get("mean", "row") != "row":
        return (f"segregation.mean = {sc['segregation']['mean']!r}: a neighbour mean depends on which cell sits "
                "next to which, which the continuum does not know (only 'row' is expressible)")
    if rules["comminution"]:
        n = sc["comminution"].get("neighbourhood", 1)
        if n != 1:
            return (f"comminution.neighbourhood = {n}: the eligibility of the continuum is derived for the two "
                    "nearest neighbours (neighbourhood = 1) only")
        if kind == "powerlaw" and sc["initial"].get("order", "random") == "sorted":
            return ("initial.order = \"sorted\" with comminution: sorted neighbours are alike, and the "
                    "continuum's eligibility assumes neighbours drawn independently from the row's grading")
    return None


def expressible(scene) -> Optional[str]:
    """None if ``solve`` can run ``scene``, else the reason it cannot (a sentence naming the key)."""
    from .scene import validate_scene
    return _why_not(validate_scene(scene))


# --------------------------------------------------------------------------- #
# Size classes and the initial grading
# --------------------------------------------------------------------------- #

@dataclass(frozen=True)
class _Classes:
    sizes: np.ndarray                 # (K,) the size each class stands for, ascending
    edges: Optional[np.ndarray]       # (K + 1,) log-spaced edges, or None for exact point sizes
    h: float = 0.0                    # log width of a class (log grid)


def _log_classes(s_top: float, s_floor: float, per_decade: float) -> _Classes:
    """Log-spaced classes whose top class has mean s_top and whose bottom edge is <= s_floor.

    A class holds its volume spread uniformly in ln s over [e_k, e_k+1]; the size it
    stands for is that density's mean, the logarithmic mean (e_k+1 - e_k)/h.
    """
    h = math.log(10.0) / per_decade
    top_edge = s_top * h / (1.0 - math.exp(-h))
    K = max(2, int(math.ceil(math.log(top_edge / s_floor) / h - 1e-9)))
    edges = top_edge * np.exp(-h * (K - np.arange(K + 1)))
    edges[-1] = top_edge
    return _Classes(sizes=(edges[1:] - edges[:-1]) / h, edges=edges, h=h)


def _place(values: np.ndarray, weights: np.ndarray, cl: _Classes) -> np.ndarray:
    """Volume fractions per class of point sizes, each split between the two classes
    whose sizes bracket it so that volume and mean size are both kept exactly."""
    s = cl.sizes
    out = np.zeros(s.size)
    if cl.edges is None:
        idx = np.searchsorted(s, values)
        np.add.at(out, idx, weights)
        return out
    k = np.clip(np.searchsorted(s, values, side="right") - 1, 0, s.size - 2)
    frac = np.clip((s[k + 1] - values) / (s[k + 1] - s[k]), 0.0, 1.0)
    np.add.at(out, k, weights * frac)
    np.add.at(out, k + 1, weights * (1.0 - frac))
    return out


def _initial_values(sc: Mapping[str, Any]):
    """The engine's initial sizes as (values, weights) of one row, plus the layered split.

    powerlaw: the N_x sizes F^(1/(3 - alpha)), F = k/N_x, every row the same (initial.hpp);
    bidisperse: each column holds round(phi N_z) smalls in random order, so every row's
    expected small fraction is round(phi N_z)/N_z; layered: the same cells, smalls in the
    bottom round(phi N_z) rows.
    """
    ini = sc["initial"]
    nz, nx = sc["lattice"]["nz"], sc["lattice"]["nx"]
    if ini["kind"] == "powerlaw":
        v = (np.arange(1, nx + 1) / nx) ** (1.0 / (3.0 - ini["alpha"]))
        return v, np.full(nx, 1.0 / nx), None
    n_small = int(round(ini["fraction_small"] * nz))   # std::llround: half away from zero
    if ini["fraction_small"] * nz - math.floor(ini["fraction_small"] * nz) == 0.5:
        n_small = int(math.floor(ini["fraction_small"] * nz)) + 1
    f = n_small / nz
    v = np.array([ini["small"], ini["large"]], dtype=float)
    return v, np.array([f, 1.0 - f]), (n_small / nz if ini["kind"] == "layered" else None)


def engine_size_edges(max_size: float) -> np.ndarray:
    """The engine's grading bins (docs/output.md): 8 per decade over 12 decades below
    the power of ten at or above the largest initial size."""
    top = math.ceil(math.log10(max_size))
    return 10.0 ** (top - 12 + np.arange(97) / 8.0)


# --------------------------------------------------------------------------- #
# The result
# --------------------------------------------------------------------------- #

@dataclass
class ContinuumResult:
    """What ``solve`` returns. ``phi[t, i, k]`` is the volume fraction of row ``i`` in class ``k``."""
    t: np.ndarray                 #: (T,) the requested times
    z: np.ndarray                 #: (N_z,) row centres
    mean_size: np.ndarray         #: (T, N_z) row mean size sbar = sum_k phi s_k
    phi: np.ndarray               #: (T, N_z, K) volume fraction per size class
    sizes: np.ndarray             #: (K,) the size each class stands for
    edges: Optional[np.ndarray]   #: (K + 1,) class edges (log grid), None for exact point classes
    scene: dict                   #: the canonical scene solved
    form: str
    info: dict = field(default_factory=dict)   #: steps taken, what limited them

    def cdf(self, s) -> np.ndarray:
        """F(s): the volume fraction of each row with size <= s, ``(T, N_z, len(s))``.

        Exact for the solver's representation: point classes are steps; a log class
        holds its volume uniformly in ln s between its edges (F = 1 from the largest
        initial size up).
        """
        s = np.atleast_1d(np.asarray(s, dtype=float))
        cum = np.concatenate([np.zeros(self.phi.shape[:2] + (1,)), np.cumsum(self.phi, axis=2)], axis=2)
        if self.edges is None:
            n = np.searchsorted(self.sizes, s, side="right")
            return cum[..., n]
        u = np.log(self.edges)
        pos = (np.log(s) - u[0]) / (u[1] - u[0])
        n = np.clip(np.floor(pos).astype(int), 0, self.sizes.size - 1)
        w = np.clip(pos - n, 0.0, 1.0)
        F = cum[..., n] + w * self.phi[..., n]
        F = np.where(pos < 0, 0.0, F)
        # sizes never grow: nothing lies above the largest initial size, although the top
        # class's log-uniform density reaches a little beyond it (its mean is that size)
        return np.where((pos >= self.sizes.size) | (s >= self.sizes[-1] * (1 - 1e-12)), 1.0, F)

    def grading(self, size_edges=None) -> np.ndarray:
        """Volume fraction of each row in the bins of ``size_edges`` (default: the engine's
        bins, docs/output.md: bin 0 is (0, edge_0], bin k is (edge_k-1, edge_k]), ``(T, N_z, bins)``."""
        edges = self.size_edges() if size_edges is None else np.asarray(size_edges, dtype=float)
        F = self.cdf(edges)
        return np.diff(np.concatenate([np.zeros(F.shape[:2] + (1,)), F], axis=2), axis=2)

    def size_edges(self) -> np.ndarray:
        """The engine's grading bins for this scene's largest initial size."""
        v, _, _ = _initial_values(self.scene)
        return engine_size_edges(float(np.max(v)))

    def to_xarray(self):
        """An xarray Dataset: mean_size(time, z), phi(time, z, size_class), grading(time, z, size)."""
        import xarray as xr
        edges = self.size_edges()
        ds = xr.Dataset(
            {"mean_size": (("time", "z"), self.mean_size),
             "phi": (("time", "z", "size_class"), self.phi),
             "grading": (("time", "z", "size"), self.grading(edges))},
            coords={"time": self.t, "z": self.z, "size": edges, "size_class": self.sizes},
            attrs={"model": "continuum", "form": self.form, "scene": _scene_text(self.scene)})
        ds["grading"].attrs["meaning"] = "volume fraction of the row in each engine size bin"
        return ds

    def write(self, path) -> str:
        """Write the result in the engine's output layout (docs/output.md, docs/continuum.md)."""
        from .continuum_io import write_result
        return write_result(self, path)


def _scene_text(sc) -> str:
    from . import _core
    try:
        return _core.scene_text(sc)
    except Exception:   # pragma: no cover
        return repr(sc)


# --------------------------------------------------------------------------- #
# The mechanisms
# --------------------------------------------------------------------------- #

def _excl_cumsum(x):
    """sum over classes strictly below k, along the last axis."""
    c = np.cumsum(x, axis=-1)
    return np.concatenate([np.zeros(x.shape[:-1] + (1,)), c[..., :-1]], axis=-1)


def _excl_rcumsum(x):
    """sum over classes strictly above k, along the last axis."""
    c = np.cumsum(x[..., ::-1], axis=-1)[..., ::-1]
    return np.concatenate([c[..., 1:], np.zeros(x.shape[:-1] + (1,))], axis=-1)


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


# --------------------------------------------------------------------------- #
# solve
# --------------------------------------------------------------------------- #

def _real(name: str, v) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float, np.integer, np.floating)):
        raise ValueError(f"{name} = {v!r} must be a real number")
    return float(v)


def _whole(name: str, v, lo: int, hi: int) -> int:
    if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or not lo <= v <= hi:
        raise ValueError(f"{name} = {v!r} must be a whole number from {lo} to {hi}")
    return int(v)


def _check_classes(s_top: float, s_floor: float, per_decade: float) -> None:
    """The classes _log_classes would make from s_floor to s_top, counted before they are made."""
    decades = math.log10(s_top / s_floor)
    if decades * per_decade > MAX_CLASSES:
        raise ValueError(f"classes_per_decade = {per_decade:g} over {decades:.3g} decades makes "
                         f"{decades * per_decade:.3g} size classes, more than {MAX_CLASSES}")


def _check_memory(nbytes: float) -> None:
    from .io import _available_memory

    free = _available_memory()
    if free is not None and nbytes > free:
        raise ValueError(f"times, nz and the size classes need {nbytes / 2**30:.3g} GiB for the result, more than the "
                         f"{free / 2**30:.3g} GiB of memory available (fewer times, rows or classes_per_decade)")


def _shear(profile, z, nz_scene, nz):
    if isinstance(profile, str):
        if profile == "simple":
            return np.ones_like(z)
        return np.sqrt(np.clip(1.0 - z, 0.0, None))
    g = np.abs(np.asarray(profile, dtype=float))
    if nz != nz_scene:
        raise ValueError(f"nz = {nz}: a shear profile given as {nz_scene} numbers is defined on the scene's "
                         f"{nz_scene} rows only (solve with nz = {nz_scene})")
    return g


def solve(scene, times: Sequence[float], form: str = "ca", *, nz: Optional[int] = None,
          classes_per_decade: Optional[float] = None, s_floor: float = 1e-20, dt: Optional[float] = None,
          cfl: float = 0.5, quad: int = 4) -> ContinuumResult:
    """Solve the continuum model of ``scene`` and return the state at ``times``.

    ``scene``: a path or dict (validated as ``grainca.Simulation`` would); ``times``: increasing
    times >= 0. ``form``: ``"ca"`` (the mean field of the CA's own rules, with the scene's
    rate conversion) or ``"paper"`` (the paper's equation as written). Resolution: ``nz`` rows
    (default the scene's ``N_z``), ``classes_per_decade`` log-spaced size classes (default 10)
    down to ``s_floor`` times the largest initial size when comminution is on (without it the
    distinct initial sizes are the classes, binned on the same log grid, default 40 per decade,
    when there are more than 64), ``dt`` the splitting step (default: ``0.05 / (k_b max|gdot|)`` with comminution,
    ``dz^2/D`` with mixing, else the gap to the next time), ``cfl`` the fraction of the largest
    explicit segregation step (every Euler stage positive at ``cfl <= 1``), ``quad``
    sub-points per class in the eligibility integral. Raises ``ValueError`` for what the
    continuum cannot express (``[cycles]``, neighbour means, array starts; see ``expressible``),
    and for an argument beyond its bound, before any work (``nz`` 1..2^31, ``quad`` 1..256,
    ``0 < s_floor < 1``, at most MAX_CLASSES classes and MAX_STEPS splitting steps or
    sub-steps, the result within the memory available), naming it.
    """
    from .scene import validate_scene
    sc = validate_scene(scene)
    if form not in FORMS:
        raise ValueError(f"form = {form!r} must be one of {FORMS}")
    why = _why_not(sc)
    if why:
        raise ValueError(f"the continuum cannot express this scene: {why}")
    if np.iscomplexobj(times):
        raise ValueError("times must be real numbers (got complex ones)")
    try:
        times = np.asarray(times, dtype=float).ravel()
    except (TypeError, ValueError):
        raise ValueError("times must be a sequence of numbers") from None
    if times.size == 0 or not np.all(np.isfinite(times)) or np.any(times < 0) or np.any(np.diff(times) < 0):
        raise ValueError("times must be a non-empty sequence of finite, non-decreasing times >= 0")
    if classes_per_decade is None:
        # comminution: 10 per decade over ~20 decades; without it a few decades at most
        classes_per_decade = 10.0 if _rules(sc)["comminution"] else 40.0
    classes_per_decade = _real("classes_per_decade", classes_per_decade)
    if not (classes_per_decade > 0 and math.isfinite(classes_per_decade)):
        raise ValueError(f"classes_per_decade = {classes_per_decade} must be finite and > 0")
    cfl = _real("cfl", cfl)
    if not (0 < cfl <= 1):
        raise ValueError(f"cfl = {cfl} must lie in (0, 1] (above 1 an explicit stage can make phi negative)")
    if dt is not None:
        dt = _real("dt", dt)
        if not (dt > 0 and math.isfinite(dt)):
            raise ValueError(f"dt = {dt} must be finite and > 0")
    s_floor = _real("s_floor", s_floor)
    if not 0 < s_floor < 1:
        raise ValueError(f"s_floor = {s_floor} must lie in (0, 1): the smallest class's lower edge, as a fraction "
                         "of the largest initial size")
    quad = _whole("quad", quad, 1, MAX_QUAD)

    rules = _rules(sc)
    nz_scene = sc["lattice"]["nz"]
    nz = nz_scene if nz is None else _whole("nz", nz, 1, MAX_NZ)
    _check_memory(8 * nz * (times.size + 16))   # at least one class: before any row is made
    dz = 1.0 / nz
    z = (np.arange(nz) + 0.5) * dz
    g = _shear(sc["shear"]["profile"], z, nz_scene, nz)
    prof = sc["shear"]["profile"]
    if isinstance(prof, str):
        g_face = _shear(prof, np.arange(1, nz) * dz, nz_scene, nz) if nz > 1 else np.zeros(0)
    else:
        g_face = 0.5 * (g[:-1] + g[1:])
    literal = sc["rates"]["conversion"] == "literal" and form == "ca"
    dt_scene = sc["time"]["dt"]

    # size classes and the start
    values, weights, layered_at = _initial_values(sc)
    if rules["comminution"]:
        _check_classes(float(values.max()), s_floor * float(values.max()), classes_per_decade)
        cl = _log_classes(float(values.max()), s_floor * float(values.max()), classes_per_decade)
    else:
        distinct = np.unique(values)
        if distinct.size <= MAX_POINT_CLASSES:
            cl = _Classes(sizes=distinct, edges=None)
        else:
            _check_classes(float(values.max()), float(values.min()) * 0.999, classes_per_decade)
            cl = _log_classes(float(values.max()), float(values.min()) * 0.999, classes_per_decade)
    # the result holds every class of every row at every time, and the steps a few copies of a state
    _check_memory(8 * cl.sizes.size * nz * (times.size + 16))
    row = _place(values, weights, cl)
    phi = np.tile(row, (nz, 1))
    if layered_at is not None:
        # smalls fill z < layered_at: each row's small fraction is its cell average of that step
        small = np.clip((layered_at - np.arange(nz) * dz) / dz, 0.0, 1.0)
        pure_small = _place(values[:1], np.ones(1), cl)
        pure_large = _place(values[1:], np.ones(1), cl)
        phi = small[:, None] * pure_small[None, :] + (1.0 - small)[:, None] * pure_large[None, :]

    seg = None
    if rules["segregation"] and nz > 1:
        seg = _Segregation(cl.sizes, g, g_face, sc["segregation"]["k_s"], dz, form, own_means=literal,
                           literal_dt=dt_scene if literal else None, dz_ratio=dz * nz_scene)
    com = None
    if rules["comminution"]:
        b = sc["comminution"]["k_b"] * g
        if literal:
            if np.any(b * dt_scene >= 1):
                raise ValueError("comminution: k_b |gdot| time.dt >= 1 with the literal conversion")
            b = -np.log1p(-b * dt_scene) / dt_scene
        com = _Comminution(cl, b, sc["comminution"]["beta"], quad=quad)
    D = sc["mixing"]["D"] if rules["mixing"] else 0.0
    if literal and D > 0:
        lam_scene = D * dt_scene * nz_scene ** 2
        if lam_scene >= 1:
            raise ValueError("mixing: D time.dt / dz^2 >= 1 with the literal conversion")
        D = D / (1.0 - lam_scene)

    if dt is None:
        limits = []
        if com is not None:
            limits.append(0.05 / max(1e-300, float(np.max(com.b))))
        if D > 0 and nz > 1:
            limits.append(dz * dz / D)
        dt_split = min(limits) if limits else math.inf
    else:
        dt_split = float(dt)
    # the splitting steps, and comminution's explicit sub-steps, to the last time
    end = float(times[-1])
    if end / dt_split > MAX_STEPS:
        raise ValueError(f"dt = {dt_split:g}{' (the default, from the scene)' if dt is None else ''} takes "
                         f"{end / dt_split:.3g} splitting steps to t = {end:g}, more than {MAX_STEPS:.0e}: "
                         f"dt must be at least {end / MAX_STEPS:.3g}")
    if com is not None and end * float(np.max(com.b)) / cfl > MAX_STEPS:
        raise ValueError(f"comminution: k_b |gdot| = {float(np.max(com.b)):.3g} takes {end * float(np.max(com.b)) / cfl:.3g}"
                         f" explicit sub-steps to t = {end:g} at cfl = {cfl:g}, more than {MAX_STEPS:.0e}")

    info = {"split_steps": 0, "segregation_substeps": 0, "retries": 0, "dt_split": dt_split,
            "classes": int(cl.sizes.size), "nz": nz}

    def seg_advance(phi_all, span):
        occupied = np.flatnonzero(phi_all.max(axis=0) > 0)
        k0 = int(occupied[0]) if occupied.size else 0
        ex = seg.above(k0)
        phi = phi_all[:, k0:]
        t_left = span
        while t_left > 1e-15 * max(1.0, span):
            co = ex.coefficients(phi)
            # the step is set by the classes that hold volume; the rest are capped (_cap)
            rate = float(np.max(np.where(phi > SIGNIFICANT, ex.loss(co), 0.0)))
            h = t_left if rate <= 0 else min(t_left, cfl / rate)
            while True:
                d1, _ = ex.assemble(co, h)
                p1 = phi + h * d1
                d2, _ = ex.rhs(p1, h) if np.all(p1 >= -1e-13) else (None, None)
                if d2 is not None:
                    p2 = 0.5 * (phi + p1 + h * d2)     # SSP-RK2 (Heun): a convex mix of Euler steps
                    if np.all(p2 >= -1e-13):
                        break
                h *= 0.5
                info["retries"] += 1
            phi = np.maximum(p2, 0.0)
            t_left -= h
            info["segregation_substeps"] += 1
            if info["segregation_substeps"] > MAX_STEPS or not h > 0:
                raise ValueError(f"segregation: more than {MAX_STEPS:.0e} explicit sub-steps (k_s |gdot| / dz = "
                                 f"{rate:.3g} at cfl = {cfl:g}); the scene's rates are too large for the continuum")
        out = phi_all.copy()
        out[:, k0:] = phi
        return out

    def com_advance(phi, span):
        t_left = span
        while t_left > 1e-15 * max(1.0, span):
            h = t_left
            rate = float(np.max(com.b))
            if rate > 0:
                h = min(h, cfl / rate)
            d1 = com.rhs(phi)
            p1 = phi + h * d1
            p2 = 0.5 * (phi + p1 + h * com.rhs(p1))
            phi = np.maximum(p2, 0.0)
            t_left -= h
        return phi

    out = np.empty((times.size, nz, cl.sizes.size))
    t = 0.0
    for n, T in enumerate(times):
        while T - t > 1e-12 * max(1.0, T):
            span = min(dt_split, T - t)
            if com is not None:
                phi = com_advance(phi, span)
            if seg is not None:
                phi = seg_advance(phi, span)
            if D > 0 and nz > 1:
                phi = _diffuse(phi, D * span / (dz * dz))
            t += span
            info["split_steps"] += 1
        out[n] = phi
    info["limit"] = ("comminution (k_b dt = 0.05)" if dt is None and com is not None else
                     "mixing (D dt/dz^2 = 1)" if dt is None and D > 0 else
                     "given" if dt is not None else "segregation CFL only")
    return ContinuumResult(t=times, z=z, mean_size=out @ cl.sizes, phi=out, sizes=cl.sizes, edges=cl.edges,
                           scene=sc, form=form, info=info)
