"""fig16: log-normal gradings of a sturzstrom: its plot, its report rows and the explanation of
a difference.
"""

from __future__ import annotations

import math

from ._common import Row, _colour_map, _pyplot, _save, _tag, fmt_g, msd
from ._lognormal import _ln_plot, _ln_rows
from . import register


def plot(fig, res, path, quick):
    plt = _pyplot()
    n = len(fig.members)
    f, axes = plt.subplots(n, 2, figsize=(9, 3 * n), constrained_layout=True, squeeze=False)
    for k, runs in enumerate(fig.members):
        r = res[runs[0].name][0]
        _ln_plot(axes[k][0], r)
        axes[k][0].set_ylabel(f"{runs[0].name}\nF(s)")
        mesh = _colour_map(axes[k][1], r.t, r.z, r.sbar)
        f.colorbar(mesh, ax=axes[k][1], label=r"$\bar s$")
        axes[k][1].set_ylabel("z / H")
    axes[0][0].legend(fontsize=7)
    axes[0][0].set_title("final gradings; blue: log-normal fits", fontsize=9)
    axes[0][1].set_title(r"$\bar s(z, t)$", fontsize=9)
    axes[-1][0].set_xlabel("s"), axes[-1][1].set_xlabel("t")
    return _save(f, path, 85, fig.title + _tag(quick))


def rows(fig, res, quick):
    rows = _ln_rows(fig, res, "log-normal fit of the final grading")
    bottoms = []
    for runs in fig.members:
        rr = res[runs[0].name]
        v = [r.sbar[-1][0] for r in rr]
        bottoms.append((runs[0].scene["mixing"]["D"], msd(v)[0], msd(v)[1]))
        rows.append(Row(fig.figure, f"final s̄ of the bottom row, {runs[0].name}", "smaller with mixing",
                        fmt_g(v, 3), "—", ""))
    bottoms.sort()
    (d0, m0, s0), (d1, m1, s1) = bottoms[0], bottoms[-1]
    resolved = abs(m1 - m0) > 2 * math.hypot(s0, s1)
    ok = m1 < m0
    rows.append(Row(fig.figure, f"mixing reduces the bottom-row size (D = {d1:g} against D = {d0:g})", "yes",
                    ("yes" if ok else "no") + ": " + ", ".join(f"D = {d:g}: {m:.3g} ± {sd:.2g}" for d, m, sd in bottoms),
                    ("agrees" if ok else "differs") if resolved else "—",
                    "seed means ± sd" + ("" if resolved else "; not resolved: the difference is within 2 combined sd")))
    return rows

EXPLANATION = ("As figure 15 for the fits. Where the bottom-row row differs: mixing brings coarse grains back "
             "into the bottom rows, which raises their mean size; the paper's finer bottom layer with mixing may "
             "rest on a different time, β or lattice, none of which it gives. Continuum rows: the continuum (form 'ca') redraws every grain's neighbours at every instant, so it keeps crushing where the CA's crushed neighbourhoods slow or stop it; it agrees where something reshuffles neighbours fast (strong mixing; docs/continuum.md, section 12).")

FIGURE = register('fig16', kind='column', plot=plot, rows=rows, explanation=EXPLANATION, continuum='column')
