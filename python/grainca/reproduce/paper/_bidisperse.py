"""What figures 8 and 9 (bidisperse segregation) share: the shock rows and the segregated fraction.
"""

from __future__ import annotations

import numpy as np

from ... import continuum
from ._common import Row, _bi_sizes, _phi, close_to, crossing, fmt


def _shock_errors(r, scene, fractions):
    """CA shock positions (level crossings of phi) at t = fraction * t_meet, with the RH values."""
    s_s, s_l, phi0 = _bi_sizes(scene)
    k_s = scene["segregation"]["k_s"]
    tm = continuum.bidisperse_shocks(0.0, phi0, s_s, s_l, k_s).t_meet
    out = []
    for fr in fractions:
        i = int(np.argmin(np.abs(r.t - fr * tm)))
        t = r.t[i]
        phi = _phi(r.sbar[i], s_s, s_l)
        zl = crossing(r.z, phi, (1 + phi0) / 2)
        zu = crossing(r.z, phi, phi0 / 2, from_top=True)
        sh = continuum.bidisperse_shocks(float(t), phi0, s_s, s_l, k_s)
        out.append((t, zl, zu, sh.z_lower, sh.z_upper))
    return out


def _rms_vs_shocks(r, scene):
    s_s, s_l, phi0 = _bi_sizes(scene)
    k_s = scene["segregation"]["k_s"]
    err = [_phi(sb, s_s, s_l) - continuum.bidisperse_exact(r.z, float(t), phi0, s_s, s_l, k_s)
           for t, sb in zip(r.t[1:], r.sbar[1:])]
    return float(np.sqrt(np.mean(np.square(err))))


def _shock_rows(figure, runs, res, fractions, final=False):
    rows = []
    sc = runs[0].scene
    s_s, s_l, phi0 = _bi_sizes(sc)
    dz = 1.0 / sc["lattice"]["nz"]
    per = [_shock_errors(r, m.scene, fractions) for r, m in zip(res[runs[0].name], runs)]
    tm = continuum.bidisperse_shocks(0.0, phi0, s_s, s_l, sc["segregation"]["k_s"]).t_meet
    for k, fr in enumerate(fractions):
        t, _, _, el, eu = per[0][k]
        for which, idx, exact in (("lower", 1, el), ("upper", 2, eu)):
            v = [p[k][idx] for p in per]
            rows.append(Row(figure, f"{which} shock z at t = {t:.3g} ({fr:g} t_meet), {runs[0].name}",
                            f"continuum (Rankine-Hugoniot): {exact:.3f}", fmt(v), close_to(v, exact, 2 * dz),
                            f"level crossing of φ; tolerance 2 dz = {2 * dz:.3f} plus 2 sd; t_meet = {tm:.3g}"))
    if final:
        zf = []
        for r in res[runs[0].name]:
            zf.append(crossing(r.z, _phi(r.sbar[-1], s_s, s_l), 0.5))
        rows.append(Row(figure, f"final interface z at t = {res[runs[0].name][0].t[-1]:g}, {runs[0].name}",
                        f"continuum: z = φ0 = {phi0:g}", fmt(zf), close_to(zf, phi0, dz), "tolerance dz plus 2 sd"))
    return rows


def _segregated_fraction(r, scene):
    s_s, s_l, phi0 = _bi_sizes(scene)
    phi = _phi(r.sbar[-1], s_s, s_l)
    below = r.z < phi0
    return float(np.sum(phi[below]) / max(1e-300, np.sum(phi)))
