"""fig13: comminution and mixing: its plot, its report rows and the explanation of a
difference.
"""

from __future__ import annotations

import math

import numpy as np

from ._common import Row, _param, _pyplot, _save, _tag, close_to, fmt, msd
from . import register


def plot(fig, res, path, quick):
    plt = _pyplot()
    f, ax = plt.subplots(figsize=(6, 4.2), constrained_layout=True)
    Ds = [_param(fig, k, "mixing", "D") for k in range(len(fig.members))]
    times = res[fig.members[0][0].name][0].alpha_t
    for k, (t, ls) in enumerate(zip(times, ("-", "--", "-.", ":"))):
        vals = np.array([[r.alpha[k] for r in res[runs[0].name]] for runs in fig.members])
        ax.errorbar(Ds, np.nanmean(vals, axis=1), yerr=np.nanstd(vals, axis=1), ls=ls, color="k", marker="o", ms=3,
                    capsize=2, label=f"t = {t:g}")
    ax.set_xscale("log")
    ax.set_xlabel(r"$D / (k_b H^2)$")
    ax.set_ylabel(r"$\alpha$")
    ax.axhline(2.91, color="C3", lw=0.8, ls=":", label="paper: 2.91")
    ax.legend(fontsize=8)
    ax.set_title(fig.title + _tag(quick), fontsize=8)
    return _save(f, path, 90)


def rows(fig, res, quick):
    rows = []
    Ds = [_param(fig, k, "mixing", "D") for k in range(len(fig.members))]
    r0 = res[fig.members[0][0].name][0]
    t_first, t_last = r0.alpha_t[0], r0.alpha_t[-1]
    last = [[r.alpha[-1] for r in res[runs[0].name]] for runs in fig.members]
    first = [[r.alpha[0] for r in res[runs[0].name]] for runs in fig.members]
    kmax = int(np.argmax(Ds))
    rows.append(Row(fig.figure, f"α at t = {t_last:g}, largest D/(k_b H²) = {Ds[kmax]:g}", "2.91 (plateau)",
                    fmt(last[kmax]), close_to(last[kmax], 2.91, 0.02), "tolerance 0.02 plus 2 sd"
                    + ("; --quick stops at t = 50" if quick else "")))
    kmin = int(np.argmin(Ds))
    rows.append(Row(fig.figure, f"α at t = {t_first:g}, smallest D/(k_b H²) = {Ds[kmin]:g}",
                    "≈ 2 (short times: little mixing yet)", fmt(first[kmin]), close_to(first[kmin], 2.0, 0.05),
                    "tolerance 0.05 plus 2 sd"))
    for k, D in enumerate(Ds):
        rows.append(Row(fig.figure, f"α at t = {t_last:g}, D/(k_b H²) = {D:g}", "between 2 and 3, higher for larger D",
                        fmt(last[k]), "—", "the paper plots these but quotes no value"))
    stats_ = [msd(v) for v in last]
    idx = list(np.argsort(Ds))
    m_sorted = [stats_[k][0] for k in idx]
    s_sorted = [stats_[k][1] for k in idx]
    inc = all(m_sorted[k + 1] - m_sorted[k] > -0.01 - 2 * math.hypot(s_sorted[k], s_sorted[k + 1])
              for k in range(len(idx) - 1))
    rows.append(Row(fig.figure, f"α at t = {t_last:g} does not decrease as D grows", "yes ('faster as D grows')",
                    "yes" if inc else "no: " + ", ".join(f"{x:.3f}" for x in m_sorted), "agrees" if inc else "differs",
                    "seed means; a drop of less than 0.01 plus 2 combined sd counts as flat"))
    return rows

EXPLANATION = ("The paper does not give the initial grading, β, the range of D or the time step; ours are in the "
             "figure file. The value at the largest D depends on how long the run lasts against the time scale "
             "of crushing in a well-mixed row. Continuum rows: the continuum (form 'ca') redraws every grain's neighbours at every instant, so it keeps crushing where the CA's crushed neighbourhoods slow or stop it; it agrees where something reshuffles neighbours fast (strong mixing; docs/continuum.md, section 12).")

FIGURE = register('fig13', kind='column', plot=plot, rows=rows, explanation=EXPLANATION, continuum='column')
