"""fig03: closed comminution: its plot, its report rows and the explanation of a difference.
"""

from __future__ import annotations

import numpy as np

from ... import analysis
from ._common import Row, _label_edges, _param, _pyplot, _save, _tag, close_to, fmt, fmt_time, msd
from . import register


def plot(fig, res, path, quick):
    plt = _pyplot()
    alphas = sorted({_param(fig, k, "initial", "alpha") for k in range(len(fig.members))})
    betas = sorted({_param(fig, k, "comminution", "beta") for k in range(len(fig.members))})
    f, axes = plt.subplots(len(alphas), len(betas), figsize=(9, 8), sharex=True, sharey=True,
                           constrained_layout=True, squeeze=False)
    for k, runs in enumerate(fig.members):
        a, b = _param(fig, k, "initial", "alpha"), _param(fig, k, "comminution", "beta")
        ax = axes[alphas.index(a)][betas.index(b)]
        r = res[runs[0].name][0]
        for ts, F in zip(r.snap_t, r.gradings):
            ax.loglog(r.sizes, np.where(F > 0, F, np.nan), label=f"t = {ts:g}")
        ax.set_title(fr"$\alpha_i$ = {a:g}, $\beta$ = {b:g}", fontsize=9)
        ax.set_xlim(1e-8, 1.5)
        ax.set_ylim(1e-6, 1.5)
    _label_edges(axes, "s", "F(s)")
    axes[0][0].legend(fontsize=7, loc="lower right")
    return _save(f, path, 90, fig.title + _tag(quick), fontsize=10)


def rows(fig, res, quick):
    rows = []
    by = {}
    for k, runs in enumerate(fig.members):
        by[(_param(fig, k, "initial", "alpha"), _param(fig, k, "comminution", "beta"))] = res[runs[0].name]
    alphas = sorted({a for a, _ in by})
    betas = sorted({b for _, b in by})
    small = [b for b in betas if b < 0.5]
    large = [b for b in betas if b >= 0.5]
    end = fig.members[0][0].scene["time"]["end"]
    for b in small:
        for a in alphas:
            vals = [r.alpha[-1] for r in by[(a, b)]]
            rows.append(Row(fig.figure, f"α at t = {end:g}, α_i = {a:g}, β = {b:g}", "1.99 ± 0.01 (small β)",
                            fmt(vals), close_to(vals, 1.99, 0.01),
                            "tolerance: the paper's ± 0.01 plus 2 sd over seeds"))
        ss = []
        for a in alphas:
            for r in by[(a, b)]:
                ok = np.isfinite(r.alpha)
                ss.append(analysis.steady_state_time(r.t[ok], r.alpha[ok], rtol=0.005))
        m = msd(ss)[0]
        rows.append(Row(fig.figure, f"time after which α stays within 0.5 % of its final value, β = {b:g} "
                        f"(all α_i)", "≈ 5 ('does not change appreciably after t = 5')", fmt_time(ss, end),
                        "agrees" if (np.isfinite(m) and m <= 7.5) else "differs",
                        "agrees when the mean is below 7.5 (the paper's 5 within a factor 1.5)"))
        finals = [msd([r.alpha[-1] for r in by[(a, b)]]) for a in alphas]
        means = [f[0] for f in finals]
        spread = max(means) - min(means)
        sd = max(f[1] for f in finals)
        rows.append(Row(fig.figure, f"spread of final α over the three α_i, β = {b:g}",
                        "'largely independent of the initial grading'",
                        f"{spread:.3f} (range of seed means; largest sd over seeds {sd:.3f})",
                        "agrees" if spread <= 0.05 + 2 * sd else "differs",
                        "agrees when below 0.05 plus 2 sd"))
    for b in large:
        for a in alphas:
            fin = [r.alpha[-1] for r in by[(a, b)]]
            i2 = [int(np.argmin(np.abs(r.t - 2.0))) for r in by[(a, b)]]
            at2 = [r.alpha[i] for r, i in zip(by[(a, b)], i2)]
            rising = msd(fin)[0] > msd(at2)[0] + 2 * msd(fin)[1] and msd(fin)[0] > 2.05
            rows.append(Row(fig.figure, f"α at t = {end:g} (α at t = 2), α_i = {a:g}, β = {b:g}",
                            "tends to 3 (large β keeps crushing the largest grains)",
                            f"{fmt(fin)}; at t = 2: {fmt(at2)}", "agrees" if rising else "differs",
                            "agrees when α still rises after t = 2 and exceeds 2.05; the paper shows no value"))
    return rows

EXPLANATION = ("α is a least-squares slope over s = 1e-4 .. 1e-1 of a grading that is not a perfect power law; "
             "the paper's ± 0.01 is tighter than the seed-to-seed spread at reduced N_x, and the steady state of "
             "the closed system is approached slowly (the last eligible cells break at rate k_b but are rare).")

FIGURE = register('fig03', kind='comminution', plot=plot, rows=rows, explanation=EXPLANATION, continuum='comminution')
