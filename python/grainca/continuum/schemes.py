"""Finite-volume schemes for the bimixture (docs/continuum.md, "Finite volumes").

Pure numpy: nothing here touches the compiled engine.

    phi_t + (k_s |shear_rate| f(phi) - D phi_z)_z = 0

on N cells of width 1/N with no flux through the walls: Godunov (first order, exact
Riemann flux), Lax-Wendroff (Richtmyer two-step) and MUSCL (limited slopes, SSP-RK2),
diffusion by central differences.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from types import MappingProxyType
from typing import Union

import numpy as np

from .flux import ShearLike, _check_k_s, _check_phi0, _check_sizes, _f, _phi_min_flux, _shear_rate

__all__ = ["finite_volume", "l1_error", "STABILITY_LIMITS"]

# Largest admissible CFL number per scheme (docs/continuum.md, "Finite volumes").
# MUSCL's is 1/2, not 1: a limited slope may double the jump a face sees.
STABILITY_LIMITS = MappingProxyType({"godunov": 1.0, "lax-wendroff": 1.0, "muscl": 0.5})
DIFFUSION_LIMIT = 0.5


def l1_error(z, a, b) -> float:
    """L1 distance of two profiles on the same grid: sum |a - b| dz (cell widths from z).

    For cell centres of a uniform grid on [0, 1] this is the exact L1 norm of
    the difference of the two piecewise-constant profiles.
    """
    z = np.asarray(z, dtype=float)
    a = np.asarray(a, dtype=float)
    b = np.asarray(b, dtype=float)
    if not (z.shape == a.shape == b.shape and z.ndim == 1):
        raise ValueError("z, a and b must be 1-D arrays of the same length")
    if z.size == 1:
        return float(abs(a[0] - b[0]))
    # cell edges half-way between centres, walls at 0 and 1 when the grid reaches them
    edges = np.concatenate([[max(0.0, z[0] - 0.5 * (z[1] - z[0]))], 0.5 * (z[1:] + z[:-1]),
                            [min(1.0, z[-1] + 0.5 * (z[-1] - z[-2]))]])
    return float(np.sum(np.abs(a - b) * np.diff(edges)))


def _limited_slope(u: np.ndarray, limiter: str) -> np.ndarray:
    """Cell slopes (times dz); zero in the wall cells, so the walls see first order."""
    dm = u[1:-1] - u[:-2]
    dp = u[2:] - u[1:-1]
    slope = np.zeros_like(u)
    same_sign = dm * dp > 0
    if limiter == "minmod":
        s = np.where(np.abs(dm) < np.abs(dp), dm, dp)
    else:  # monotonised central
        s = np.sign(dm) * np.minimum(np.minimum(2 * np.abs(dm), 2 * np.abs(dp)), 0.5 * np.abs(dm + dp))
    slope[1:-1] = np.where(same_sign, s, 0.0)
    return slope


@dataclass(frozen=True)
class _Scheme:
    """One step of a scheme on a fixed grid: u -> u after dt."""
    scheme: str
    limiter: str
    a: float                # 1 - s_small/s_large
    k_s: float
    D: float
    dz: float
    dt: float
    g_face: np.ndarray      # |shear_rate| at the interior faces
    g_centre: np.ndarray    # ... and at the cell centres

    def godunov(self, ul, ur):
        # convex f: max(f(max(ul, phi_m)), f(min(ur, phi_m))) is the exact Riemann flux
        phi_m = _phi_min_flux(self.a)
        return np.maximum(_f(np.maximum(ul, phi_m), self.a), _f(np.minimum(ur, phi_m), self.a))

    def divergence(self, face_flux):
        full = np.concatenate([[0.0], face_flux, [0.0]])
        return (full[1:] - full[:-1]) / self.dz

    def diffusive(self, u):
        return -self.D * (u[1:] - u[:-1]) / self.dz

    def muscl_rate(self, u):
        slope = _limited_slope(u, self.limiter)
        ul = u[:-1] + 0.5 * slope[:-1]
        ur = u[1:] - 0.5 * slope[1:]
        return -self.divergence(self.k_s * self.g_face * self.godunov(ul, ur) + self.diffusive(u))

    def step(self, u):
        dt, dz = self.dt, self.dz
        if self.scheme == "godunov":
            return u - dt * self.divergence(self.k_s * self.g_face * self.godunov(u[:-1], u[1:]) + self.diffusive(u))
        if self.scheme == "lax-wendroff":
            flux_c = self.k_s * self.g_centre * _f(u, self.a)
            half = 0.5 * (u[1:] + u[:-1]) - 0.5 * dt / dz * (flux_c[1:] - flux_c[:-1])
            return u - dt * self.divergence(self.k_s * self.g_face * _f(half, self.a) + self.diffusive(u))
        u1 = u + dt * self.muscl_rate(u)
        return 0.5 * (u + u1 + dt * self.muscl_rate(u1))


def _check_arguments(scheme, N, t_end, phi0, D, cfl, diffusion_number, s_small, s_large, k_s, limiter,
                     allow_unstable) -> float:
    """Every argument of finite_volume against its bound; returns a = 1 - s_small/s_large."""
    if scheme not in STABILITY_LIMITS:
        raise ValueError(f"scheme={scheme!r} must be one of {sorted(STABILITY_LIMITS)}")
    if limiter not in ("minmod", "mc"):
        raise ValueError(f"limiter={limiter!r} must be 'minmod' or 'mc'")
    if not (isinstance(N, (int, np.integer)) and N >= 3):
        raise ValueError(f"N={N} must be an integer >= 3")
    if not (t_end >= 0 and math.isfinite(t_end)):
        raise ValueError(f"t_end={t_end} must be finite and >= 0")
    if not (D >= 0 and math.isfinite(D)):
        raise ValueError(f"D={D} must be finite and >= 0")
    if not (cfl > 0 and math.isfinite(cfl)):
        raise ValueError(f"cfl={cfl} must be finite and > 0")
    if not (diffusion_number > 0 and math.isfinite(diffusion_number)):
        raise ValueError(f"diffusion_number={diffusion_number} must be finite and > 0")
    a = _check_sizes(s_small, s_large)
    _check_phi0(phi0)
    _check_k_s(k_s)
    if not allow_unstable:
        if cfl > STABILITY_LIMITS[scheme]:
            raise ValueError(f"cfl={cfl} is past the stability limit {STABILITY_LIMITS[scheme]} of "
                             f"scheme {scheme!r} (pass allow_unstable=True to run it anyway)")
        if D > 0 and diffusion_number > DIFFUSION_LIMIT:
            raise ValueError(f"diffusion_number={diffusion_number} (D dt/dz^2) is past the explicit "
                             f"diffusion limit {DIFFUSION_LIMIT} (pass allow_unstable=True to run it anyway)")
    return a


def _initial_cells(initial, N: int, phi0: float) -> np.ndarray:
    """The start as N cell averages (see finite_volume)."""
    dz = 1.0 / N
    if initial is None:
        return np.full(N, float(phi0))
    if isinstance(initial, str):
        below = np.clip((phi0 - np.arange(N) * dz) / dz, 0.0, 1.0)   # cell averages of z < phi0
        if initial == "layered":
            return below
        if initial == "inverted":
            return below[::-1].copy()                              # smalls in the top phi0
        raise ValueError(f"initial={initial!r} must be None, 'layered', 'inverted' or an array")
    phi = np.array(initial, dtype=float)
    if phi.shape != (N,):
        raise ValueError(f"initial must have shape ({N},), not {phi.shape}")
    return phi


def finite_volume(scheme: str, N: int, t_end: float, phi0: float, D: float = 0.0,
                  cfl: float = 0.5, diffusion_number: float = 0.25,
                  s_small: float = 0.5, s_large: float = 1.0, k_s: float = 1.0,
                  shear: ShearLike = "simple", limiter: str = "mc",
                  initial: Union[None, str, np.ndarray] = None,
                  allow_unstable: bool = False):
    """Finite-volume solution of phi_t + (k_s |shear_rate| f(phi) - D phi_z)_z = 0.

    ``scheme``: ``"godunov"`` (first order, exact Riemann flux), ``"lax-wendroff"``
    (Richtmyer two-step) or ``"muscl"`` (MUSCL, ``limiter`` ``"minmod"`` or ``"mc"``,
    SSP-RK2). N cells of width 1/N, no flux through the walls; diffusion by
    central differences. The step is the largest with advective CFL number
    ``cfl`` (max |dF/dphi| dt/dz) and diffusion number ``diffusion_number``
    (D dt/dz^2), shortened so that a whole number of steps ends at ``t_end``.

    ``initial``: None (phi0 everywhere), ``"layered"`` (phi = 1 below z = phi0,
    0 above, as exact cell averages), ``"inverted"`` (phi = 1 above z = 1 - phi0)
    or an array of N cell averages.

    Returns ``(z_centres, phi)``. ``cfl`` above the scheme's limit
    (``STABILITY_LIMITS``) or ``diffusion_number`` above 1/2 raises ValueError
    unless ``allow_unstable=True``; an unstable run stops at the first
    non-finite value and returns what it has.
    """
    a = _check_arguments(scheme, N, t_end, phi0, D, cfl, diffusion_number, s_small, s_large, k_s, limiter,
                         allow_unstable)
    N = int(N)
    dz = 1.0 / N
    z = (np.arange(N) + 0.5) * dz
    faces = np.arange(1, N) * dz          # interior faces; the walls carry no flux
    rate = _shear_rate(shear)
    g_face = rate(faces)
    g_centre = rate(z)
    phi = _initial_cells(initial, N, phi0)

    # Fastest characteristic: |f'| peaks at a wall of [0, 1]: f'(0) = -a, f'(1) = a/(1 - a).
    speed = k_s * float(np.max(np.concatenate([g_face, g_centre]))) * max(a, a / (1.0 - a))
    dt_limits = []
    if speed > 0:
        dt_limits.append(cfl * dz / speed)
    if D > 0:
        dt_limits.append(diffusion_number * dz * dz / D)
    if not dt_limits or t_end == 0:
        return z, phi
    n_steps = max(1, math.ceil(t_end / min(dt_limits) - 1e-9))
    step = _Scheme(scheme, limiter, a, k_s, D, dz, t_end / n_steps, g_face, g_centre).step

    # underflow is harmless (phi -> 0 far above a shock); an overflow is not, unless asked for
    errors = "ignore" if allow_unstable else "raise"
    with np.errstate(over=errors, invalid=errors, divide=errors, under="ignore"):
        for _ in range(n_steps):
            phi = step(phi)
            if allow_unstable and not np.all(np.isfinite(phi)):
                break
    return z, phi
