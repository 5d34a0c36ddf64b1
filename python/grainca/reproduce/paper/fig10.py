"""fig10: polydisperse segregation: its plot, its report rows and the explanation of a
difference.
"""

from __future__ import annotations

from ... import analysis
from ._common import Row, STYLES, _colour_map, _pyplot, _save, _tag, fmt, fmt_time, msd
from . import register


def plot(fig, res, path, quick):
    plt = _pyplot()
    n = len(fig.members)
    f, axes = plt.subplots(n, 3, figsize=(11, 3 * n), constrained_layout=True, squeeze=False)
    for k, runs in enumerate(fig.members):
        r = res[runs[0].name][0]
        for (c, ls), z, F0, F1 in zip(STYLES, r.depths, r.initial_gradings, r.final_gradings):
            axes[k][0].semilogx(r.sizes, F0, ls, color=c, label=f"z = {z:g}")
            axes[k][2].semilogx(r.sizes, F1, ls, color=c, label=f"z = {z:g}")
        mesh = _colour_map(axes[k][1], r.t, r.z, r.sbar)
        f.colorbar(mesh, ax=axes[k][1], label=r"$\bar s$")
        axes[k][0].set_ylabel(f"{runs[0].name}\nF(s)")
        for j in (0, 2):
            axes[k][j].set_xlim(1e-3, 1.2)
            axes[k][j].set_ylim(0, 1.02)
        axes[k][1].set_ylabel("z / H")
    axes[0][0].set_title("initial gradings")
    axes[0][1].set_title(r"$\bar s(z, t)$")
    axes[0][2].set_title("final gradings")
    axes[0][0].legend(fontsize=7)
    axes[-1][0].set_xlabel("s"), axes[-1][1].set_xlabel("t"), axes[-1][2].set_xlabel("s")
    return _save(f, path, 80, fig.title + _tag(quick))


def rows(fig, res, quick):
    rows = []
    for runs in fig.members:
        rr = res[runs[0].name]
        ratio = [r.sbar[-1][r.rows[0]] / r.sbar[-1][r.rows[-1]] for r in rr]
        rows.append(Row(fig.figure, f"final s̄(z = {rr[0].depths[0]:g}) / s̄(z = {rr[0].depths[-1]:g}), "
                        f"{runs[0].name}", "> 1: non-homogeneous steady state, large grains on top", fmt(ratio),
                        "agrees" if msd(ratio)[0] - 2 * msd(ratio)[1] > 1 else "differs", "agrees when above 1 by 2 sd"))
        ss = [analysis.steady_state_time(r.t, r.sbar, rtol=0.01) for r in rr]
        rows.append(Row(fig.figure, f"time after which s̄(z, t) stays within 1 % of its final profile, {runs[0].name}",
                        "— ('after some time')", fmt_time(ss, rr[0].t[-1]), "—", ""))
    return rows

EXPLANATION = ("No row of this figure has differed in the runs so far (docs/paper/report.md): large grains end on "
    "top whenever segregation has a drive, which rows of one size under the row mean lack (docs/model.md: "
    "frozen layers).")

FIGURE = register('fig10', kind='column', plot=plot, rows=rows, explanation=EXPLANATION, continuum='column')
