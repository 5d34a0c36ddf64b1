"""The continuum member of a figure (grainca.continuum.solve, form "ca", the CA's mean field),
plotted and reported beside the CA's members.
"""

from __future__ import annotations

import numpy as np

from ..results import ColumnResult, Failed
from ..runners import CONTINUUM_SUFFIX
from ._common import Row, _pyplot, _save, _tag, fmt, fmt_time


def _with_continuum(fig, res):
    """(member runs, CA results, continuum result) for the members that have a continuum."""
    out = []
    for runs in fig.members:
        c = res.get(runs[0].name + CONTINUUM_SUFFIX)
        if c and not isinstance(c[0], Failed) and runs[0].name in res:
            out.append((runs, res[runs[0].name], c[0]))
    return out


def plot(fig, res, path, quick):
    plt = _pyplot()
    pairs = _with_continuum(fig, res)
    if not pairs:
        return None
    f, axes = plt.subplots(1, len(pairs), figsize=(4.2 * len(pairs), 3.8), constrained_layout=True, squeeze=False)
    for ax, (runs, ca, c) in zip(axes[0], pairs):
        if isinstance(c, ColumnResult):      # a column: sbar(z) at a few times
            for k, frac in enumerate((0.1, 0.5, 1.0)):
                t = frac * c.t[-1]
                i = int(np.argmin(np.abs(c.t - t)))
                j = int(np.argmin(np.abs(ca[0].t - t)))
                m = np.mean([r.sbar[j] for r in ca], axis=0)
                ax.plot(m, ca[0].z, "-", color=f"C{k}", label=f"CA, t = {ca[0].t[j]:g}")
                ax.plot(c.sbar[i], c.z, "--", color=f"C{k}", label=f"continuum, t = {c.t[i]:g}")
            ax.set_xlabel(r"$\bar s$"), ax.set_ylabel("z / H")
        else:                # closed comminution: the mean size over time
            for r in ca:
                ax.plot(r.t, r.mean_size, "-", color="C0", lw=0.8)
            ax.plot(c.t, c.mean_size, "--", color="C3", label="continuum: mean size")
            ax2 = ax.twinx()
            for r in ca:
                ax2.plot(r.t, r.alpha, "-", color="k", lw=0.6)
            ax2.plot(c.t, c.alpha, ":", color="k", label=r"$\alpha$ (CA solid, continuum dotted)")
            ax2.set_ylabel(r"$\alpha$"), ax.set_xlabel("t"), ax.set_ylabel("mean size")
            ax2.legend(fontsize=6, loc="lower left")
        ax.set_title(runs[0].name, fontsize=8)
        ax.legend(fontsize=6)
    return _save(f, path, 85, fig.title + _tag(quick) + "\nsolid: CA (seed mean); dashed: grainca.continuum.solve (form 'ca', "
                 "the CA's mean field)", fontsize=8)


def rows(fig, res, quick):
    rows = []
    for runs, ca, c in _with_continuum(fig, res):
        name = runs[0].name
        if isinstance(c, ColumnResult):
            n = min(len(c.t), min(len(r.t) for r in ca))
            cam = np.mean([r.sbar[:n] for r in ca], axis=0)
            d = float(np.mean(np.abs(c.sbar[:n] - cam)))
            spread = float(np.mean(np.abs(ca[0].sbar[:n] - ca[-1].sbar[:n]))) if len(ca) > 1 else float("nan")
            rows.append(Row(fig.figure, f"continuum vs CA: mean |s̄_continuum − s̄_CA| over z and t, {name}",
                            "'captures segregation and mixing'", f"{d:.4f} (CA seed 1 vs seed {ca[-1].seed}: "
                            f"{spread:.4f}; s̄ of the column {np.mean(cam):.3f})",
                            ("agrees" if d <= 2 * spread + 0.01 * np.mean(cam) else "differs") if np.isfinite(spread)
                            else "—", "agrees within twice the CA's own seed-to-seed difference plus 1 % of s̄"
                            + ("; --quick: the continuum at 5 classes per decade with comminution (about 6 % "
                               "of s̄ coarser than at 10, docs/accuracy.md)" if quick and "comminution" in runs[0].scene
                               else "")))
            if len(c.alpha) and len(ca[0].alpha):
                for k, t in enumerate(c.alpha_t):
                    ks = [list(np.round(r.alpha_t, 9)).index(round(t, 9)) for r in ca if t in np.round(r.alpha_t, 9)]
                    if len(ks) != len(ca):
                        continue
                    v = [r.alpha[j] for r, j in zip(ca, ks)]
                    rows.append(Row(fig.figure, f"α at t = {t:g}, {name}: CA against the continuum",
                                    "— (the paper has no continuum α)", f"CA {fmt(v)}; continuum {c.alpha[k]:.3f}",
                                    "—", "α of the pooled grading over s = 1e-4 .. 1e-1"))
        else:
            v = [r.alpha[-1] for r in ca]
            rows.append(Row(fig.figure, f"α at t = {c.t[-1]:g}, {name}: CA against the continuum",
                            "—", f"CA {fmt(v)}; continuum {c.alpha[-1]:.3f}", "—",
                            "the continuum's fragments U s' give F ∝ s below every grain from the first break"))
            absorbed = [r.absorbed_at for r in ca]
            rows.append(Row(fig.figure, f"mean size at t = {c.t[-1]:g}, {name}: continuum; CA absorbed at",
                            "— (the CA stops where no cell is eligible)",
                            f"continuum {c.mean_size[-1]:.4f} (still falling: {c.mean_size[-2]:.4f} one record "
                            f"earlier); CA absorbing at t = {fmt_time(absorbed, c.t[-1])}", "—",
                            "independent neighbours keep some grain eligible at every size: it never stops"))
    return rows
