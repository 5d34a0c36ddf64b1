"""fig09: bidisperse segregation under simple and inclined shear: its plot, its report rows and
the explanation of a difference.
"""

from __future__ import annotations

import numpy as np

from ._common import Row, _bi_sizes, _colour_map, _label_edges, _phi, _pyplot, _save, _tag, close_to, fmt
from ._bidisperse import _segregated_fraction, _shock_rows
from . import register


def plot(fig, res, path, quick):
    plt = _pyplot()
    f, axes = plt.subplots(2, 3, figsize=(11, 6), sharex=True, sharey=True, constrained_layout=True)
    for k, runs in enumerate(fig.members):
        ax = axes.ravel()[k]
        r = res[runs[0].name][0]
        s_s, s_l, _ = _bi_sizes(runs[0].scene)
        mesh = _colour_map(ax, r.t, r.z, r.sbar, vmin=s_s, vmax=s_l)
        ax.set_title(runs[0].name, fontsize=9)
    _label_edges(axes, "t", "z / H")
    f.colorbar(mesh, ax=axes, label=r"$\bar s$", shrink=0.8)
    return _save(f, path, 90, fig.title + _tag(quick))


def rows(fig, res, quick):
    rows = []
    by = {}
    for runs in fig.members:
        sc = runs[0].scene
        prof = sc["shear"]["profile"]
        by[(prof if isinstance(prof, str) else "custom", _bi_sizes(sc)[2])] = runs
    phis = sorted({p for _, p in by})
    for phi0 in phis:
        for shear in ("simple", "inclined"):
            runs = by.get((shear, phi0))
            if runs is None:
                continue
            v = [_segregated_fraction(r, m.scene) for r, m in zip(res[runs[0].name], runs)]
            rows.append(Row(fig.figure, f"fraction of small grains below z = φ0 at the end, {runs[0].name}",
                            "1 (complete segregation)", fmt(v), close_to(v, 1.0, 0.01), "tolerance 0.01 plus 2 sd"))
        if ("simple", phi0) in by and ("inclined", phi0) in by:
            a, b = by[("simple", phi0)], by[("inclined", phi0)]
            s_s, s_l, _ = _bi_sizes(a[0].scene)
            v = [float(np.max(np.abs(_phi(ra.sbar[-1], s_s, s_l) - _phi(rb.sbar[-1], s_s, s_l))))
                 for ra, rb in zip(res[a[0].name], res[b[0].name])]
            rows.append(Row(fig.figure, f"largest |φ_simple − φ_inclined| over z at the end, {100 * phi0:g} % small",
                            "0 (final state independent of the shear profile)", fmt(v), close_to(v, 0.0, 0.1),
                            "same seed paired; agrees below 0.1 (one row of an imperfect interface) plus 2 sd"))
        if ("simple", phi0) in by:
            rows += _shock_rows(fig.figure, by[("simple", phi0)], res, (0.5,))
    return rows

EXPLANATION = ("Inclined shear vanishes at the free surface (gdot = sqrt(1 - z)), so the top rows segregate very "
             "slowly and the final state is reached only long after the simple-shear one.")

FIGURE = register('fig09', kind='column', plot=plot, rows=rows, explanation=EXPLANATION)
