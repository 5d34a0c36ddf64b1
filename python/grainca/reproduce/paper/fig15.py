"""fig15: log-normal gradings under crushing and segregation: its plot, its report rows and the
explanation of a difference.
"""

from __future__ import annotations

import numpy as np

from ... import analysis
from ._common import Row, STYLES, _colour_map, _pyplot, _save, _tag, fmt, fmt_time, msd
from ._lognormal import _drift, _ln_plot, _ln_rows
from . import register


def plot(fig, res, path, quick):
    plt = _pyplot()
    n = len(fig.members)
    f, axes = plt.subplots(3, n, figsize=(3.6 * n, 9), constrained_layout=True, squeeze=False)
    for k, runs in enumerate(fig.members):
        r = res[runs[0].name][0]
        mesh = _colour_map(axes[0][k], r.t, r.z, r.sbar)
        f.colorbar(mesh, ax=axes[0][k], label=r"$\bar s$")
        axes[0][k].set_title(runs[0].name, fontsize=9)
        axes[0][k].set_xlabel("t")
        for tg in r.grading_t:
            axes[0][k].plot([tg] * len(r.depths), r.depths, "wx", ms=7, mew=2)
        if len(r.gradings_at):
            for (c, ls), z, F in zip(STYLES, r.depths, r.gradings_at[0]):
                axes[1][k].semilogx(r.sizes, F, ls, color=c, label=f"z = {z:g}")
            axes[1][k].set_title(f"t = {r.grading_t[0]:g} (crosses)", fontsize=8)
        axes[1][k].set_ylim(0, 1.02), axes[1][k].set_xlim(1e-6, 1.2)
        _ln_plot(axes[2][k], r)
        axes[2][k].set_title(f"t = {r.t[-1]:g}; blue: log-normal fits", fontsize=8)
        axes[2][k].set_xlabel("s")
    axes[0][0].set_ylabel("z / H"), axes[1][0].set_ylabel("F(s)"), axes[2][0].set_ylabel("F(s)")
    axes[1][0].legend(fontsize=7)
    return _save(f, path, 80, fig.title + _tag(quick))


def rows(fig, res, quick):
    rows = []
    tss = {}
    for runs in fig.members:
        rr = res[runs[0].name]
        v = [analysis.steady_state_time(r.t, r.sbar, rtol=0.02) for r in rr]
        tss[(runs[0].scene["comminution"]["k_b"], runs[0].scene["segregation"]["k_s"])] = msd(v)[0]
        rows.append(Row(fig.figure, f"time after which s̄(z, t) stays within 2 % of its final profile, {runs[0].name}",
                        "shorter for larger k_s or k_b", fmt_time(v, rr[0].t[-1]), "—", ""))
    for runs in fig.members:
        rr = res[runs[0].name]
        v = [_drift(r) for r in rr]
        rows.append(Row(fig.figure, f"relative change of the column-mean s̄ over the last 20 % of the run, {runs[0].name}",
                        "no significant change at steady state", fmt(v), "agrees" if msd(v)[0] < 0.02 else "differs",
                        "agrees below 2 %: crushing continues wherever segregation has made neighbours alike"))
    drifting = any(msd([_drift(r) for r in res[runs[0].name]])[0] >= 0.02 for runs in fig.members)
    keys = sorted(tss)
    ok = True
    for a in keys:
        for b in keys:
            if a != b and a[0] <= b[0] and a[1] <= b[1] and np.isfinite(tss[a]) and np.isfinite(tss[b]):
                ok &= tss[b] <= tss[a]
    rows.append(Row(fig.figure, "steady-state time never grows when k_b or k_s grows", "yes",
                    ("yes" if ok else "no") + ": " + ", ".join(f"(k_b, k_s) = {k}: {tss[k]:.2f}" for k in keys),
                    "—" if drifting else ("agrees" if ok else "differs"),
                    "pairwise over the cases with a finite time" + (
                        "; not tested: some case is still drifting (rows above), so these times mostly measure "
                        "the length of the run" if drifting else "")))
    rows += _ln_rows(fig, res, "log-normal fit of the final grading")
    return rows

EXPLANATION = ("The paper's 'log-normal, with p < 0.001 in the bottom half' is ambiguous: a KS p-value below 0.001 "
             "rejects the log-normal. We report both the KS distance and p; p depends mostly on N_x (the number "
             "of cells in a row), so a small lattice gives large p and a large one small p for the same shape. "
             "Under our rules crushing does not stop: segregation makes x-neighbours alike, which is exactly the "
             "crushing condition, so the mean size keeps falling (the drift rows) and a 'steady-state time' "
             "mostly measures the length of the run. Our (k_b, k_s) cases are not the paper's (it gives none). Continuum rows: the continuum (form 'ca') redraws every grain's neighbours at every instant, so it keeps crushing where the CA's crushed neighbourhoods slow or stop it; it agrees where something reshuffles neighbours fast (strong mixing; docs/continuum.md, section 12).")

FIGURE = register('fig15', kind='column', plot=plot, rows=rows, explanation=EXPLANATION, continuum='column')
