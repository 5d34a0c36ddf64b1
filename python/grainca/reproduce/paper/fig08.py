"""fig08: bidisperse segregation, the averaging of the row mean: its plot, its report rows and
the explanation of a difference.
"""

from __future__ import annotations

import math

import numpy as np

from ... import continuum
from ._common import Row, _bi_sizes, _row_mean_maps, fmt, msd
from ._bidisperse import _segregated_fraction, _rms_vs_shocks, _shock_rows
from . import register


def plot(fig, res, path, quick):
    def shocks(ax, r, sc):
        s_s, s_l, phi0 = _bi_sizes(sc)
        t = np.linspace(0, r.t[-1], 300)
        shocks = [continuum.bidisperse_shocks(float(x), phi0, s_s, s_l, sc["segregation"]["k_s"]) for x in t]
        zl, zu = [sh.z_lower for sh in shocks], [sh.z_upper for sh in shocks]
        ax.plot(t, zl, "k-", lw=1.2)
        ax.plot(t, zu, "k-", lw=1.2)
    return _row_mean_maps(fig, res, path, quick, shocks, "black: continuum shocks (Rankine-Hugoniot)")


def rows(fig, res, quick):
    rows = []
    rms = []
    for runs in fig.members:
        vals = [_rms_vs_shocks(r, m.scene) for r, m in zip(res[runs[0].name], runs)]
        rms.append(msd(vals))
        rows.append(Row(fig.figure, f"RMS |φ − φ_continuum| over z and t, {runs[0].name}",
                        "converges on the shock solution as N_x grows", fmt(vals), "—",
                        "φ = volume fraction of small grains from the row mean; "
                        "the binomial noise alone is of order 0.5 / sqrt(N_x)"))
    trend = rms[-1][0] < rms[0][0] and all(
        rms[k + 1][0] < rms[k][0] + 2 * math.hypot(rms[k][1], rms[k + 1][1]) for k in range(1, len(rms) - 1))
    rows.append(Row(fig.figure, "RMS error does not grow with N_x (N_x ≥ 10) and ends below N_x = 1", "yes",
                    "yes" if trend else "no: " + ", ".join(f"{x[0]:.3f}" for x in rms),
                    "agrees" if trend else "differs",
                    "growth within 2 combined sd counts as flat; at large N_x the error is set by dz, not N_x"))
    for runs in fig.members:
        v = [_segregated_fraction(r, m.scene) for r, m in zip(res[runs[0].name], runs)]
        rows.append(Row(fig.figure, f"fraction of small grains below z = φ0 at the end, {runs[0].name}",
                        "— (complete segregation shown for every N_x)", fmt(v), "—",
                        "docs/model.md expects N_x ~ 10 to jam with own-row means; the calibrated pair mean un-jams"))
    runs = fig.members[-1]
    rows += _shock_rows(fig.figure, runs, res, (0.25, 0.5, 0.75), final=True)
    return rows

EXPLANATION = ("Rows of one size have no drive under the row mean (docs/model.md: frozen layers), so small N_x "
             "stalls; the shock positions are measured as level crossings on a lattice of spacing dz.")

FIGURE = register('fig08', kind='column', plot=plot, rows=rows, explanation=EXPLANATION)
