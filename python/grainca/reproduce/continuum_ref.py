"""Continuum references the reproductions are measured against.

The bidisperse shock solution is the project's exact one (``grainca.continuum``),
here vectorised over time for the report; the rest are small closed-form or
one-dimensional solutions written for the report.

Symbols: ``phi`` is the volume fraction of small grains, ``s_small < s_large`` the
two sizes, ``sbar = phi s_small + (1 - phi) s_large`` the local mean size.
"""

from __future__ import annotations

import numpy as np
from scipy import integrate, optimize

from .. import continuum


def small_flux(phi, s_small, s_large, k_s, gdot=1.0):
    """Volume flux of small grains, phi * w_small (negative: downwards).

    w_small = k_s |gdot| (s_small / sbar - 1) = -k_s |gdot| (1 - phi)(s_large - s_small) / sbar.
    """
    phi = np.asarray(phi, dtype=float)
    sbar = phi * s_small + (1 - phi) * s_large
    return -k_s * abs(gdot) * phi * (1 - phi) * (s_large - s_small) / sbar


def bidisperse_shocks(t, phi0, s_small, s_large, k_s):
    """Shock positions (z_lower, z_upper) of bidisperse segregation under simple shear,
    for each t (arrays): grainca.continuum.bidisperse_shocks (docs/continuum.md),
    vectorised over t. After the shocks meet both equal the final interface z = phi0."""
    shocks = [continuum.bidisperse_shocks(float(x), phi0, s_small, s_large, k_s) for x in np.ravel(t)]
    shape = np.shape(t)
    return (np.reshape([sh.z_lower for sh in shocks], shape), np.reshape([sh.z_upper for sh in shocks], shape))


def bidisperse_meeting_time(phi0, s_small, s_large, k_s):
    """Time at which the two simple-shear shocks meet."""
    return continuum.bidisperse_shocks(0.0, phi0, s_small, s_large, k_s).t_meet


def bidisperse_profile(z, t, phi0, s_small, s_large, k_s):
    """phi(z, t) of the simple-shear shock solution (piecewise constant)."""
    return continuum.bidisperse_exact(z, t, phi0, s_small, s_large, k_s)


def bidisperse_steady_with_diffusion(z, phi0, s_small, s_large, k_s, D):
    """Steady phi(z) of segregation plus Fickian mixing between closed walls.

    Zero net flux: small_flux(phi) - D dphi/dz = 0, so
    dphi/dz = small_flux(phi) / D, with the mass condition integral phi dz = phi0.
    Solved by integrating both ways from the height z_half where phi = 1/2 and
    adjusting z_half (the mass is monotonic in it) with brentq.
    """
    z = np.asarray(z, dtype=float)

    def rhs(_z, y):
        return [float(small_flux(np.clip(y[0], 0.0, 1.0), s_small, s_large, k_s)) / D]

    def solve(z_half):
        prof = np.empty_like(z)
        up, dn = z >= z_half, z < z_half
        if up.any():
            r = integrate.solve_ivp(rhs, (z_half, 1.0), [0.5], t_eval=z[up], rtol=1e-9, atol=1e-12,
                                    method="LSODA")
            prof[up] = r.y[0]
        if dn.any():
            r = integrate.solve_ivp(rhs, (z_half, 0.0), [0.5], t_eval=z[dn][::-1], rtol=1e-9, atol=1e-12,
                                    method="LSODA")
            prof[dn] = r.y[0][::-1]
        return prof

    fine = np.linspace(0.0, 1.0, 4001)

    def mass(z_half):
        r_up = integrate.solve_ivp(rhs, (z_half, 1.0), [0.5], dense_output=True, rtol=1e-9, atol=1e-12,
                                   method="LSODA")
        r_dn = integrate.solve_ivp(rhs, (z_half, 0.0), [0.5], dense_output=True, rtol=1e-9, atol=1e-12,
                                   method="LSODA")
        vals = np.where(fine >= z_half, r_up.sol(np.maximum(fine, z_half))[0],
                        r_dn.sol(np.minimum(fine, z_half))[0])
        return integrate.trapezoid(np.clip(vals, 0, 1), fine) - phi0

    z_half = optimize.brentq(mass, 1e-6, 1 - 1e-6, xtol=1e-10)
    return np.clip(solve(z_half), 0.0, 1.0)


def fick_layered(z, t, D, interface=0.5, dz=None, modes=400):
    """Fick's law from phi = 1 below ``interface`` and 0 above, no-flux walls at 0 and 1.

    phi = c + sum_n a_n cos(n pi z) exp(-D n^2 pi^2 t), a_n = 2 sin(n pi c) / (n pi),
    c = interface. With ``dz``, the cell average over [z - dz/2, z + dz/2] (what a
    row of the automaton holds): each mode is multiplied by sinc(n dz / 2).
    """
    z = np.asarray(z, dtype=float)
    n = np.arange(1, modes + 1)[:, None]
    a = 2 * np.sin(n * np.pi * interface) / (n * np.pi)
    if dz is not None:
        a = a * np.sinc(n * dz / 2)
    return interface + np.sum(a * np.cos(n * np.pi * z[None, :]) * np.exp(-D * (n * np.pi) ** 2 * t), axis=0)


def crossing(z, phi, level, from_top=False):
    """First height where a profile crosses ``level``, scanning up (or down from the
    top), by linear interpolation between row centres; nan if it never does."""
    z = np.asarray(z, dtype=float)
    phi = np.asarray(phi, dtype=float)
    if from_top:
        z, phi = z[::-1], phi[::-1]
        above = phi > level          # scanning down from pure large (phi ~ 0)
    else:
        above = phi < level          # scanning up from pure small (phi ~ 1)
    idx = np.flatnonzero(above)
    if idx.size == 0:
        return float("nan")
    k = int(idx[0])
    if k == 0:
        return float(z[0])
    z0, z1, p0, p1 = z[k - 1], z[k], phi[k - 1], phi[k]
    return float(z0 + (level - p0) * (z1 - z0) / (p1 - p0)) if p1 != p0 else float(z1)
