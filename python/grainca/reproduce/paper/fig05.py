"""fig05: box counting: its plot, its report rows and the explanation of a difference.
"""

from __future__ import annotations

import numpy as np

from ._common import Row, _pyplot, _save, _tag, close_to, fmt
from . import register


def plot(fig, res, path, quick):
    plt = _pyplot()
    runs = res[fig.members[0][0].name]
    f, ax = plt.subplots(figsize=(6, 4), constrained_layout=True)
    r0 = runs[0]
    nx = r0.cells
    for k, a in enumerate(r0.centres):
        vals = np.array([r.alpha[k] for r in runs])
        ax.errorbar(r0.L, np.nanmean(vals, axis=0), yerr=np.nanstd(vals, axis=0), marker="o", ms=3,
                    capsize=2, label=f"a = {a / nx:g} N_x")
    ax.set_xscale("log")
    ax.set_xlabel("window length L (cells)")
    ax.set_ylabel(r"$\alpha$ (fit of F over s = 1e-4 .. 1e-1)")
    ax.legend(fontsize=8)
    ax.set_title(fig.title + _tag(quick) + f"\nmean ± sd over {len(runs)} seeds", fontsize=9)
    return _save(f, path, 90)


def rows(fig, res, quick):
    runs = res[fig.members[0][0].name]
    L = runs[0].L
    nx = runs[0].cells
    whole = [r.alpha_all for r in runs]
    big = L >= min(int(fig.record.get("compare_from", 10000)), nx)
    dev_big = [np.nanmax(np.abs(r.alpha[:, big] - r.alpha_all)) for r in runs]
    dev_small = [np.nanmax(np.abs(r.alpha[:, 0] - r.alpha_all)) for r in runs]
    # systematic change with L: the mean over centres and seeds of alpha(L, a) - alpha(N_x),
    # whose sampling noise averages out, against its standard error
    flat = np.array([r.alpha - r.alpha_all for r in runs]).reshape(-1, L.size)   # (seed, centre) x L
    n_eff = np.sum(np.isfinite(flat), axis=0)
    bias = np.nanmean(flat, axis=0)
    se = np.nanstd(flat, axis=0, ddof=1) / np.sqrt(np.maximum(n_eff, 1))
    sel = np.flatnonzero(big & (L < nx))
    if sel.size:
        k = sel[int(np.nanargmax(np.abs(bias[sel])))]
        bias_row = Row(fig.figure, f"systematic change: largest |mean over centres and seeds of α(L, a) − α(N_x)| "
                       f"for {int(L[big].min())} ≤ L < N_x (at L = {int(L[k])})", "'does not change slope significantly'",
                       f"{bias[k]:+.3f} ± {se[k]:.3f} (standard error, n = {int(n_eff[k])})",
                       "agrees" if abs(bias[k]) <= 0.02 + 2 * se[k] else "differs", "agrees within 0.02 plus 2 se")
    else:
        bias_row = Row(fig.figure, "systematic change of α with L", "'does not change slope significantly'",
                       "no window between compare_from and N_x", "differs", "lattice too small for the windows")
    return [
        Row(fig.figure, "α of the whole row", "1.99 ± 0.01 (figure 3, β = 0.2)", fmt(whole), close_to(whole, 1.99, 0.01),
            "tolerance ± 0.01 plus 2 sd"),
        Row(fig.figure, f"largest |α(L, a) − α(N_x)| over L ≥ {int(L[big].min())} and the four centres",
            "'does not change slope significantly'", fmt(dev_big), "—", "single windows: sampling noise included"),
        bias_row,
        Row(fig.figure, f"largest |α(L, a) − α(N_x)| at the smallest window L = {int(L[0])}", "— (range of L not given)",
            fmt(dev_small), "—", "sampling noise: few cells fall below s = 1e-3 in a small window"),
    ]

EXPLANATION = ("Small windows hold few cells below s = 1e-3, so α fitted there is noisy (sampling, not a change "
             "of slope).")

FIGURE = register('fig05', kind='boxcount', plot=plot, rows=rows, explanation=EXPLANATION)
