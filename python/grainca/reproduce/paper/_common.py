"""What the figure modules share: a report row, the mean +- sd over seeds and its formats,
the verdict, and small plotting helpers.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass
class Row:
    figure: str
    quantity: str
    paper: str
    measured: str
    verdict: str
    note: str = ""


def _clean(values):
    v = np.asarray([x for x in np.ravel(np.asarray(values, dtype=float))], dtype=float)
    return v[np.isfinite(v)], v.size


def msd(values):
    """(mean, standard deviation with ddof=1, n finite, n total) over seeds."""
    v, n = _clean(values)
    if v.size == 0:
        return float("nan"), float("nan"), 0, n
    return float(v.mean()), float(v.std(ddof=1)) if v.size > 1 else 0.0, int(v.size), n


def fmt(values, digits=3):
    m, s, k, n = msd(values)
    if k == 0:
        return "nan (no finite value)"
    extra = "" if k == n else f", {n - k} of {n} undefined"
    return f"{m:.{digits}f} ± {s:.{digits}f} (n = {k}{extra})"


def fmt_g(values, digits=2):
    m, s, k, n = msd(values)
    if k == 0:
        return "nan (no finite value)"
    return f"{m:.{digits}g} ± {s:.{digits}g} (n = {k})"


def fmt_time(values, end, digits=2):
    """A time to steady state over seeds; nan (never settled) is said in words."""
    m, s, k, n = msd(values)
    if k == 0:
        return f"not steady by t = {end:g} (n = {n})"
    extra = "" if k == n else f"; {n - k} of {n} not steady by t = {end:g}"
    return f"{m:.{digits}f} ± {s:.{digits}f} (n = {k}{extra})"


def close_to(values, target, tol):
    """'agrees' when |mean - target| <= tol + 2 sd (sd over seeds), else 'differs'."""
    m, s, k, _ = msd(values)
    if k == 0:
        return "differs"
    return "agrees" if abs(m - target) <= tol + 2 * s else "differs"


def _param(fig, k, table, key):
    return fig.members[k][0].scene[table][key]


def _phi(sbar, s_small, s_large):
    return (s_large - np.asarray(sbar)) / (s_large - s_small)


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _colour_map(ax, t, z, sbar, vmin=None, vmax=None):
    return ax.pcolormesh(t, z, np.asarray(sbar).T, shading="nearest", cmap="viridis", vmin=vmin, vmax=vmax,
                         rasterized=True)


def _label_edges(axes, xlabel, ylabel):
    """A grid of panels labelled on its edges: x under the bottom row, y left of the first column."""
    for ax in axes[-1]:
        ax.set_xlabel(xlabel)
    for row in axes:
        row[0].set_ylabel(ylabel)


def _save(f, path, dpi, title=None, fontsize=9):
    """The title over all panels (none: the figure titled its one panel itself), the PNG,
    then the figure closed: the reproduction draws every figure in one process."""
    import matplotlib.pyplot as plt

    if title is not None:
        f.suptitle(title, fontsize=fontsize)
    f.savefig(path, dpi=dpi)
    plt.close(f)
    return path


def _tag(quick):
    return "\n[--quick: reduced lattices]" if quick else ""


def _bi_sizes(scene):
    ini = scene["initial"]
    return ini["small"], ini["large"], ini["fraction_small"]


def _row_mean_maps(fig, res, path, quick, overlay, note):
    """A 2 x 2 panel of sbar(t, z) colour maps, one per member, with `overlay(ax, r,
    scene)` (the continuum reference) drawn on the last."""
    plt = _pyplot()
    f, axes = plt.subplots(2, 2, figsize=(9, 7), sharex=True, sharey=True, constrained_layout=True)
    for ax, runs in zip(axes.ravel(), fig.members):
        r = res[runs[0].name][0]
        sc = runs[0].scene
        s_s, s_l, _ = _bi_sizes(sc)
        mesh = _colour_map(ax, r.t, r.z, r.sbar, vmin=s_s, vmax=s_l)
        ax.set_title(runs[0].name, fontsize=9)
        if runs is fig.members[-1]:
            overlay(ax, r, sc)
    _label_edges(axes, "t", "z / H")
    f.colorbar(mesh, ax=axes, label=r"$\bar s$", shrink=0.8)
    return _save(f, path, 90, fig.title + _tag(quick) + "\n" + note)


STYLES = (("C3", "-"), ("C2", "--"), ("k", "-."))


def crossing(z, phi, level, from_top=False):
    """First height where a profile crosses ``level``, scanning up (or down from the
    top), by linear interpolation between row centres; nan if it never does."""
    z = np.asarray(z, dtype=float)
    phi = np.asarray(phi, dtype=float)
    if from_top:
        z, phi = z[::-1], phi[::-1]
        above = phi > level          # scanning down from pure large (phi ~ 0)
    else:
        above = phi < level          # scanning up from pure small (phi ~ 1)
    idx = np.flatnonzero(above)
    if idx.size == 0:
        return float("nan")
    k = int(idx[0])
    if k == 0:
        return float(z[0])
    z0, z1, p0, p1 = z[k - 1], z[k], phi[k - 1], phi[k]
    return float(z0 + (level - p0) * (z1 - z0) / (p1 - p0)) if p1 != p0 else float(z1)
