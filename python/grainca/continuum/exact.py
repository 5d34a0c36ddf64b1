"""Exact references for the segregation and mixing rules (docs/continuum.md, sections 1-6).

Pure numpy/scipy: nothing here touches the compiled engine, so the CA can be judged
against solutions that share none of its code.

The equation is the CA's own mean-field limit for a bimixture of smalls (size
``s_small``) and larges (``s_large``) on ``0 <= z <= 1``, ``phi`` the small volume
fraction:

    phi_t + d/dz( k_s |shear_rate(z)| f(phi) - D phi_z ) = 0,

with no flux through either wall, ``f`` the flux of flux.py. Without diffusion from a
homogeneous start (``bidisperse_exact``, ``bidisperse_shocks``) or from inverted layers
(``bidisperse_inverted_exact``); the steady state with diffusion (``bidisperse_steady``);
mixing alone as a Fourier series (``mixing_exact``).
"""

from __future__ import annotations

import functools
import math
from typing import NamedTuple, Optional

import numpy as np
from scipy.integrate import solve_ivp
from scipy.optimize import brentq
from scipy.special import expit as _expit

from .flux import ShearLike, _check_k_s, _check_phi0, _check_sizes, _df, _f, _shear_rate

__all__ = ["bidisperse_exact", "bidisperse_mean_size", "bidisperse_shocks", "bidisperse_inverted_exact",
           "bidisperse_steady", "mixing_exact", "Shocks"]


# --------------------------------------------------------------------------- #
# Exact entropy solution, no diffusion, homogeneous start
# --------------------------------------------------------------------------- #

class _Inclined(NamedTuple):
    """The inclined-shear solution in similarity form, shared by every t (k_s t = 1 units)."""
    a: float
    phi0: float
    phi_upper: float       # constant state just below the upper shock
    eta_upper: float       # upper shock at sqrt(1 - z) = eta_upper * k_s t
    log_v_lower: object    # dense output: log p of the state above the lower shock -> log v
    t_meet: float          # k_s * meeting time
    z_meet: float          # where the shocks meet (= phi0 by mass; checked in the tests)


def _log_ratio_antiderivative(q, a):
    """I(q) = integral of (1 - a q)^2 / (q (1 - q))^2, so that tau = 2|f0| (I(phi0) - I(p)) / a^2."""
    return -1.0 / q + 2.0 * (1.0 - a) * np.log(q / (1.0 - q)) + (1.0 - a) ** 2 / (1.0 - q)


def _tau(p, phi0, a):
    """k_s t / v0 for the characteristic that left v0 = sqrt(1 - z0) with phi0 and now carries p.

    Along a characteristic v = sqrt(1 - z) obeys dv/dt = -k_s f'(phi)/2 and
    v f(phi) is conserved, so dp/d(k_s t/v0) = f(p)^2 / (2 f(phi0)): an
    integral in closed form with the partial fractions of
    (1 - a p)/(p (1 - p)) = 1/p + (1 - a)/(1 - p).
    """
    f0 = abs(_f(phi0, a))
    return 2.0 * f0 / a ** 2 * (_log_ratio_antiderivative(phi0, a) - _log_ratio_antiderivative(p, a))


def _eta(p, phi0, a):
    """sqrt(1 - z) / (k_s t) of the point that carries p (valid between the shocks)."""
    f0 = abs(_f(phi0, a))
    return f0 / (np.abs(_f(p, a)) * _tau(p, phi0, a))


@functools.lru_cache(maxsize=64)
def _inclined(phi0: float, a: float) -> _Inclined:
    # Pure function of its arguments: the cache only saves the shock ODE solve.
    f0 = abs(_f(phi0, a))

    # Upper shock: phi = 0 above, p below, self-similar v = eta k_s t. Rankine-Hugoniot
    # with the local shear rate gives eta = |f(p)|/(2 p); p must also sit at eta(p).
    # eta - |f|/(2p) is a difference of two numbers near a/2 that differ by O(p): for
    # small phi0 the root lies near exp(-1/(2 (1 - a) phi0)), far below where that
    # difference is resolved. Written as f^2 tau/(2 p |f0|) = 1 + p R(p), the same
    # condition R(p) = 0 has no cancellation (docs/continuum.md):
    log_ratio_0 = _log_ratio_antiderivative(phi0, a)

    def excess(log_p):
        q = math.exp(log_p)
        j = log_ratio_0 - 2.0 * (1.0 - a) * (log_p - math.log1p(-q)) - (1.0 - a) ** 2 / (1.0 - q)
        return ((1.0 - q) / (1.0 - a * q)) ** 2 * j - (1.0 - a) * (2.0 - (1.0 + a) * q) / (1.0 - a * q) ** 2

    # eta(p) falls from +inf at phi0 to a minimum and then rises towards a/2 (the
    # characteristics cross there): the root we want is the first sign change
    # coming down from phi0, on the branch where eta is still monotone.
    log_grid = np.concatenate([np.log(phi0) + np.log1p(-np.geomspace(1e-12, 0.5, 200)),
                               np.linspace(np.log(0.5 * phi0), math.log(1e-300), 4000)[1:]])
    m = np.array([excess(x) for x in log_grid])
    if not np.any(m > 0):
        # below 1e-300 the upper shock has no amplitude a double can show
        log_phi_upper = math.log(1e-300)
    else:
        k = int(np.argmax(m > 0))
        log_phi_upper = brentq(excess, log_grid[k], log_grid[k - 1], xtol=1e-14,
                               rtol=4 * np.finfo(float).eps)
    phi_upper = math.exp(log_phi_upper)
    eta_upper = abs(_f(phi_upper, a)) / (2.0 * phi_upper)

    # Lower shock: phi = 1 below, p above, dv/dt = -k_s c(p), c = (a/2) p/(1 - a p).
    # With v = k_s t eta(p), y = log v obeys dy/dp = c L s / (c s + 1), where
    # s = 1/eta and L s = f'(p) tau/|f0| + 2/|f(p)| is regular at p = phi0.
    # integrated in log p: for small phi0 the upstream state runs down to ~1e-300
    def rhs(log_p, y):
        p = math.exp(log_p)
        tau = _tau(p, phi0, a)
        fp = abs(_f(p, a))
        s = fp * tau / f0
        c = 0.5 * a * p / (1.0 - a * p)
        ls = _df(p, a) * tau / f0 + 2.0 / fp
        return [p * c * ls / (c * s + 1.0)]

    sol = solve_ivp(rhs, (math.log(phi0), log_phi_upper), [0.0], method="DOP853", rtol=1e-12,
                    atol=1e-12, dense_output=True)
    if not sol.success:
        raise RuntimeError(f"lower-shock ODE failed: {sol.message}")
    y_meet = float(sol.y[0, -1])
    v_meet = math.exp(y_meet)
    t_meet = v_meet / eta_upper
    return _Inclined(a, phi0, phi_upper, eta_upper, sol.sol, t_meet, 1.0 - v_meet ** 2)


def _inclined_lower_state(sol: _Inclined, kt: float) -> float:
    """State p just above the lower shock at scaled time kt (< t_meet)."""
    a, phi0 = sol.a, sol.phi0

    def time_of(log_p):
        return math.exp(float(sol.log_v_lower(log_p)[0])) / float(_eta(math.exp(log_p), phi0, a))

    hi = math.log(phi0) + math.log1p(-1e-15)
    if kt <= time_of(hi):
        return math.exp(hi)
    return math.exp(brentq(lambda x: time_of(x) - kt, math.log(sol.phi_upper), hi, xtol=1e-14,
                           rtol=4 * np.finfo(float).eps))


class Shocks(NamedTuple):
    """Positions and states of the two shocks of the homogeneous start at one time."""
    z_lower: float
    z_upper: float
    phi_below_upper: float   # state between the shocks next to the upper shock
    phi_above_lower: float   # state between the shocks next to the lower shock
    t_meet: float
    z_final: float


def bidisperse_shocks(t: float, phi0: float, s_small: float = 0.5, s_large: float = 1.0,
                      k_s: float = 1.0, shear: str = "simple") -> Shocks:
    """The shocks of the exact solution from phi(z, 0) = phi0 (docs/continuum.md).

    Below ``z_lower`` phi = 1, above ``z_upper`` phi = 0. From ``t_meet`` on they
    are one stationary interface at ``z_final`` (= phi0).
    """
    a = _check_sizes(s_small, s_large)
    _check_phi0(phi0)
    _check_k_s(k_s)
    if not t >= 0:
        raise ValueError(f"t={t} must be >= 0")
    if shear not in ("simple", "inclined"):
        raise ValueError(f"shear={shear!r}: the exact solution exists for 'simple' and 'inclined'")
    if phi0 in (0.0, 1.0):
        return Shocks(phi0, phi0, 0.0, 1.0, 0.0, phi0)
    if k_s == 0:
        return Shocks(0.0, 1.0, phi0, phi0, math.inf, phi0)
    if shear == "simple":
        sbar0 = phi0 * s_small + (1 - phi0) * s_large
        speed_lower = k_s * (s_large - s_small) * phi0 / sbar0
        speed_upper = -k_s * (s_large - s_small) * (1 - phi0) / sbar0
        t_meet = sbar0 / (k_s * (s_large - s_small))
        if t >= t_meet:
            return Shocks(phi0, phi0, 0.0, 1.0, t_meet, phi0)
        return Shocks(speed_lower * t, 1.0 + speed_upper * t, phi0, phi0, t_meet, phi0)
    else:
        sol = _inclined(float(phi0), float(a))
        t_meet = sol.t_meet / k_s
        kt = k_s * t
        if kt >= sol.t_meet:
            return Shocks(phi0, phi0, 0.0, 1.0, t_meet, phi0)
        if kt == 0:
            return Shocks(0.0, 1.0, phi0, phi0, t_meet, phi0)
        p = _inclined_lower_state(sol, kt)
        v_lower = kt * float(_eta(p, phi0, a))
        v_upper = kt * sol.eta_upper
        return Shocks(1.0 - v_lower ** 2, 1.0 - v_upper ** 2, sol.phi_upper, p, t_meet, phi0)


def _invert_eta(eta_target: np.ndarray, lo: float, hi: float, phi0: float, a: float) -> np.ndarray:
    """p in [lo, hi] with eta(p) = eta_target; eta increases with p there. Bisection, vectorised."""
    lo = np.full_like(eta_target, lo)
    hi = np.full_like(eta_target, hi)
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        up = _eta(mid, phi0, a) < eta_target
        lo = np.where(up, mid, lo)
        hi = np.where(up, hi, mid)
        if np.all(hi - lo <= 4 * np.finfo(float).eps * np.maximum(hi, 1e-300)):
            break
    return 0.5 * (lo + hi)


def bidisperse_exact(z, t: float, phi0: float, s_small: float = 0.5, s_large: float = 1.0,
                     k_s: float = 1.0, shear: str = "simple") -> np.ndarray:
    """Exact entropy solution phi(z, t) of segregation alone from phi(z, 0) = phi0.

    ``shear`` is ``"simple"`` (shear_rate 1) or ``"inclined"`` (sqrt(1 - z)).
    Vectorised over ``z``; a point exactly on a shock gets the value below it.
    """
    z = np.asarray(z, dtype=float)
    if np.any((z < 0) | (z > 1)):
        raise ValueError("z must lie in [0, 1]")
    sh = bidisperse_shocks(t, phi0, s_small, s_large, k_s, shear)
    out = np.where(z <= sh.z_lower, 1.0, np.where(z <= sh.z_upper, float(phi0), 0.0))
    if shear == "inclined" and 0 < t and k_s * t < k_s * sh.t_meet and 0 < phi0 < 1:
        a = 1.0 - s_small / s_large
        between = (z > sh.z_lower) & (z <= sh.z_upper)
        if np.any(between):
            eta = np.sqrt(1.0 - z[between]) / (k_s * t)
            out[between] = _invert_eta(eta, sh.phi_below_upper, sh.phi_above_lower, phi0, a)
    return out


def _fan(xi, a):
    """phi with f'(phi) = xi: the centred rarefaction of the convex f, xi in [-a, a/(1-a)]."""
    xi = np.clip(xi, -a, a / (1.0 - a))
    return (1.0 - np.sqrt((1.0 - a) / (1.0 + xi))) / a


class _Inverted(NamedTuple):
    a: float
    phi0: float
    t_bottom: float        # k_s t at which the fan reaches the bottom wall
    t_top: float           # ... and the top wall
    t_meet: float
    z_meet: float

    def shocks(self, kt):
        """(z_lower, z_upper) at scaled time kt; each at its wall before it forms.

        Mass below a fan ray xi is kt (xi phi - f(phi)) at every time, which with 1
        below the lower shock gives its upstream state p in closed form:
        kt = z0 (1 - a p)^2 / (a (1 - p)^2); for the upper shock
        kt = phi0 (1 - a p)^2 / (a (1 - a) p^2) (docs/continuum.md).
        """
        a, phi0 = self.a, self.phi0
        z0 = 1.0 - phi0
        kt = min(kt, self.t_meet)
        z_lower, z_upper = 0.0, 1.0
        if kt > self.t_bottom:
            r = math.sqrt(a * kt / z0)
            p = (r - 1.0) / (r - a)
            z_lower = z0 + float(_df(p, a)) * kt
        if kt > self.t_top:
            q = math.sqrt(a * (1.0 - a) * kt / phi0)
            p = 1.0 / (q + a)
            z_upper = z0 + float(_df(p, a)) * kt
        return z_lower, z_upper


@functools.lru_cache(maxsize=64)
def _inverted(phi0: float, a: float) -> _Inverted:
    z0 = 1.0 - phi0
    # the shocks meet on the ray whose state p* makes both formulas agree
    p_meet = math.sqrt(phi0) / (math.sqrt(phi0) + math.sqrt((1.0 - a) * z0))
    t_meet = (math.sqrt((1.0 - a) * phi0) + math.sqrt(z0)) ** 2 / a
    z_meet = z0 + float(_df(p_meet, a)) * t_meet
    return _Inverted(a, phi0, z0 / a, phi0 * (1.0 - a) / a, t_meet, z_meet)


def bidisperse_inverted_exact(z, t: float, phi0: float, s_small: float = 0.5,
                              s_large: float = 1.0, k_s: float = 1.0) -> np.ndarray:
    """Exact entropy solution from inverted layers: larges below z = 1 - phi0, smalls above.

    Simple shear only. The jump 0 | 1 opens into a centred rarefaction (the
    convex f); when the fan reaches a wall a shock forms there, the two shocks
    meet and leave the stationary interface at z = phi0 (docs/continuum.md).
    The CA with row means keeps the inverted layers frozen: a stationary weak
    solution that this entropy solution is not.
    """
    a = _check_sizes(s_small, s_large)
    _check_phi0(phi0)
    _check_k_s(k_s)
    if not t >= 0:
        raise ValueError(f"t={t} must be >= 0")
    z = np.asarray(z, dtype=float)
    if np.any((z < 0) | (z > 1)):
        raise ValueError("z must lie in [0, 1]")
    z0 = 1.0 - phi0
    kt = k_s * t
    if kt == 0 or phi0 in (0.0, 1.0):
        return np.where(z <= z0, 0.0, 1.0)
    sol = _inverted(float(phi0), float(a))
    if kt >= sol.t_meet:
        return np.where(z <= phi0, 1.0, 0.0)
    out = _fan((z - z0) / kt, a)
    z_lower, z_upper = sol.shocks(max(kt, min(sol.t_bottom, sol.t_top)))
    if kt > sol.t_bottom:
        out = np.where(z <= z_lower, 1.0, out)
    if kt > sol.t_top:
        out = np.where(z > z_upper, 0.0, out)
    return out


def bidisperse_mean_size(z, t: float, phi0: float, s_small: float = 0.5, s_large: float = 1.0,
                         k_s: float = 1.0, shear: str = "simple") -> np.ndarray:
    """Row mean size sbar(z, t) = phi s_small + (1 - phi) s_large of the exact solution."""
    phi = bidisperse_exact(z, t, phi0, s_small, s_large, k_s, shear)
    return phi * s_small + (1.0 - phi) * s_large


# --------------------------------------------------------------------------- #
# Steady state with diffusion
# --------------------------------------------------------------------------- #

def bidisperse_steady(z, phi0: float, D: float, s_small: float = 0.5, s_large: float = 1.0,
                      k_s: float = 1.0, shear: ShearLike = "simple") -> np.ndarray:
    """Steady state of segregation with diffusion D: zero total flux and mean phi0.

    Zero flux at the walls and a steady state give zero flux everywhere:
    ``D phi' = k_s |shear_rate| f(phi)``. It is integrated with solve_ivp
    (DOP853, rtol = atol = 1e-12) and the starting value is shot for by brentq
    (xtol 1e-12) until the mean is phi0. The unknown is the log-odds
    theta = log(phi/(1 - phi)), not phi(0): for D = 0.002 the bottom holds
    phi(0) = 1 - e^-250, which no double can tell from 1, while theta(0) is
    an ordinary number and the mean depends smoothly on it.
    """
    a = _check_sizes(s_small, s_large)
    _check_phi0(phi0)
    _check_k_s(k_s)
    if not (D > 0 and math.isfinite(D)):
        raise ValueError(f"D={D} must be finite and > 0 (without diffusion see bidisperse_exact)")
    z = np.asarray(z, dtype=float)
    if np.any((z < 0) | (z > 1)):
        raise ValueError("z must lie in [0, 1]")
    if phi0 in (0.0, 1.0) or k_s == 0:
        return np.full_like(z, phi0)
    rate = _shear_rate(shear)

    def expit(theta):
        # both branches keep phi's relative precision: far above the interface
        # phi ~ 1e-100, which 0.5 (1 + tanh) would round to 0
        if theta >= 0:
            return 1.0 / (1.0 + math.exp(-theta))
        e = math.exp(theta)
        return e / (1.0 + e)

    # d theta/dz = phi'/(phi (1 - phi)) = -(a k_s/D) |shear_rate| / (1 - a phi)
    def rhs(zz, y):
        phi = expit(y[0])
        return [-a * k_s * float(rate(zz)) / (D * (1.0 - a * phi)), phi]

    def shoot(theta0, z_eval=None):
        return solve_ivp(rhs, (0.0, 1.0), [theta0, 0.0], method="DOP853", rtol=1e-12,
                         atol=1e-12, t_eval=z_eval)

    def mean_excess(theta0):
        return shoot(theta0).y[1, -1] - phi0

    # theta falls by between a k_s G/D and a k_s G/(D (1 - a)) over the column,
    # G = integral of |shear_rate|: starting at logit(phi0) every phi is <= phi0,
    # starting that much higher every phi is >= phi0.
    zq = np.linspace(0.0, 1.0, 2001)
    g = rate(zq)
    drop = a * k_s * float(np.sum(0.5 * (g[1:] + g[:-1])) * (zq[1] - zq[0])) / (D * (1.0 - a))
    lo = math.log(phi0 / (1.0 - phi0))
    hi = lo + 1.01 * drop + 1.0
    theta0 = brentq(mean_excess, lo, hi, xtol=1e-12, rtol=4 * np.finfo(float).eps)
    order = np.argsort(z.ravel())
    zs = z.ravel()[order]
    # solve_ivp wants z_eval strictly inside the span and increasing
    sol = shoot(theta0, np.clip(zs, 0.0, 1.0))
    theta = np.empty_like(zs)
    theta[order] = sol.y[0]
    return _expit(theta).reshape(z.shape)


# --------------------------------------------------------------------------- #
# Mixing only: Fourier series
# --------------------------------------------------------------------------- #

def _mixing_terms(D: float, t: float, tol: float) -> int:
    """Terms of the cosine series whose tail is below tol (bound in docs/continuum.md)."""
    c = D * math.pi ** 2 * t
    n = 1
    while True:
        # tail after n terms <= 2/(pi (n+1)) * sum_{m>n} e^{-c m^2}
        #                  <= 2/(pi (n+1)) * sqrt(pi/c)/2 * erfc(n sqrt(c))
        bound = 2.0 / (math.pi * (n + 1)) * 0.5 * math.sqrt(math.pi / c) * math.erfc(n * math.sqrt(c))
        if bound < tol:
            return n
        n = max(n + 1, int(n * 1.2))


def mixing_exact(z, t: float, phi0: float, D: float, tol: float = 1e-12,
                 dz: Optional[float] = None) -> np.ndarray:
    """Fick's law from the layered start (phi = 1 below z = phi0, 0 above), no-flux walls.

    phi = phi0 + sum_n 2 sin(n pi phi0)/(n pi) cos(n pi z) exp(-D n^2 pi^2 t), summed
    until the tail is bounded by ``tol``. At t = 0 the start itself is returned.
    With ``dz``, the average over [z - dz/2, z + dz/2] (what a row of height dz
    holds): each mode is multiplied by sinc(n dz / 2) = sin(n pi dz/2) / (n pi dz/2).
    """
    _check_phi0(phi0)
    if not (D >= 0 and math.isfinite(D)):
        raise ValueError(f"D={D} must be finite and >= 0")
    if not t >= 0:
        raise ValueError(f"t={t} must be >= 0")
    if dz is not None and not (dz > 0 and math.isfinite(dz)):
        raise ValueError(f"dz={dz} must be finite and > 0")
    z = np.asarray(z, dtype=float)
    if t == 0 or D == 0:
        if dz is None:
            return np.where(z <= phi0, 1.0, 0.0)
        return np.clip((phi0 - z) / dz + 0.5, 0.0, 1.0)
    n_terms = _mixing_terms(D, t, tol)
    out = np.full(z.shape, float(phi0))
    zf = z.ravel()
    # blocks of modes keep the (modes x points) table small for early times
    block = max(1, 2 ** 20 // max(1, zf.size))
    for start in range(1, n_terms + 1, block):
        n = np.arange(start, min(n_terms, start + block - 1) + 1, dtype=float)
        amp = 2.0 * np.sin(n * math.pi * phi0) / (n * math.pi) * np.exp(-D * (n * math.pi) ** 2 * t)
        if dz is not None:
            amp = amp * np.sinc(n * dz / 2)
        out += (amp[:, None] * np.cos(np.outer(n, math.pi * zf))).sum(axis=0).reshape(z.shape)
    return out
