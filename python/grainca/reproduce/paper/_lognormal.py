"""The log-normal fits of figures 15 and 16: a panel and the report rows.
"""

from __future__ import annotations

import numpy as np

from ._common import Row, STYLES, fmt, fmt_g


def _ln_plot(ax, r, fits=True):
    for (c, ls), z, F, fit in zip(STYLES, r.depths, r.final_gradings, r.lognormal if r.lognormal is not None else [None] * 3):
        ax.semilogx(r.sizes, F, ls, color=c, label=f"z = {z:g}")
        if fits and fit is not None and np.all(np.isfinite(fit[:2])):
            mu, sigma = fit[0], fit[1]
            from scipy import special

            ax.semilogx(r.sizes, 0.5 * special.erfc(-(np.log(r.sizes) - mu) / (sigma * np.sqrt(2))), "-",
                        color="C0", lw=0.8)
    ax.set_ylim(0, 1.02)
    ax.set_xlim(1e-6, 1.2)


def _ln_rows(fig, res, label_quantity):
    rows = []
    for runs in fig.members:
        rr = res[runs[0].name]
        for d, z in enumerate(rr[0].depths):
            fits = np.array([r.lognormal[d] for r in rr])
            p = fits[:, 3]
            measured = (f"μ = {fmt(fits[:, 0], 2)}; σ = {fmt(fits[:, 1], 2)}; KS D = {fmt(fits[:, 2], 3)}; "
                        f"p = {fmt_g(p, 2)}")
            if z <= 0.5:
                verdict = "agrees" if np.nanmax(p) < 1e-3 else "differs"
                paper = "log-normal; p < 0.001 in the bottom half"
                note = ("verdict on p < 0.001 for every seed, as the paper states it (such a p rejects the "
                        "log-normal; p falls with N_x for the same shape)")
            else:
                verdict = "agrees" if np.nanmin(p) >= 0.05 else "differs"
                paper = "log-normal"
                note = "verdict: KS does not reject the log-normal at 5 % for any seed (p ≥ 0.05)"
            rows.append(Row(fig.figure, f"{label_quantity} at z = {z:g}, {runs[0].name} (N_x cells of one row)",
                            paper, measured, verdict, note))
    return rows


def _drift(r):
    """|sbar(end) - sbar(0.8 end)| / sbar(0.8 end), sbar averaged over the whole column."""
    col = np.mean(r.sbar, axis=1)
    k = int(np.argmin(np.abs(r.t - 0.8 * r.t[-1])))
    return float(abs(col[-1] - col[k]) / col[k])
