"""fig14: bidisperse segregation with diffusion: its plot, its report rows and the explanation
of a difference.
"""

from __future__ import annotations

import numpy as np

from ... import continuum
from ._common import Row, _bi_sizes, _colour_map, _phi, _pyplot, _save, _tag, close_to, crossing, fmt
from . import register


def _steady(r, scene, frac):
    s_s, s_l, _ = _bi_sizes(scene)
    keep = r.t >= frac * r.t[-1]
    return _phi(np.mean(r.sbar[keep], axis=0), s_s, s_l)


def _width(z, phi):
    """10-90 % width of a falling interface."""
    return crossing(z, phi, 0.1) - crossing(z, phi, 0.9)


def plot(fig, res, path, quick):
    plt = _pyplot()
    n = len(fig.members)
    f, axes = plt.subplots(2, n, figsize=(4 * n, 6.5), constrained_layout=True, squeeze=False,
                           gridspec_kw=dict(height_ratios=[1.3, 1]))
    frac = float(fig.record.get("steady_from", 0.6))
    for k, runs in enumerate(fig.members):
        sc = runs[0].scene
        r = res[runs[0].name][0]
        s_s, s_l, phi0 = _bi_sizes(sc)
        mesh = _colour_map(axes[0][k], r.t, r.z, r.sbar, vmin=s_s, vmax=s_l)
        axes[0][k].set_title(runs[0].name, fontsize=9)
        axes[0][k].set_xlabel("t")
        zf = np.linspace(0, 1, 801)
        exact = continuum.bidisperse_steady(zf, phi0, sc["mixing"]["D"], s_s, s_l, sc["segregation"]["k_s"])
        axes[1][k].plot(_steady(r, sc, frac), r.z, "o", ms=2.5, label="grainca (steady mean)")
        axes[1][k].plot(exact, zf, "k-", lw=1, label="continuum steady state")
        axes[1][k].set_xlabel(r"$\phi$ (small-grain fraction)")
    axes[0][0].set_ylabel("z / H")
    axes[1][0].set_ylabel("z / H")
    axes[1][0].legend(fontsize=7)
    f.colorbar(mesh, ax=axes[0].tolist(), label=r"$\bar s$", shrink=0.8)
    return _save(f, path, 90, fig.title + _tag(quick)
                 + "\nbottom row (grainca's addition): steady profile against the continuum")


def rows(fig, res, quick):
    rows = []
    frac = float(fig.record.get("steady_from", 0.6))
    for runs in fig.members:
        sc = runs[0].scene
        s_s, s_l, phi0 = _bi_sizes(sc)
        D, k_s = sc["mixing"]["D"], sc["segregation"]["k_s"]
        dz = 1.0 / sc["lattice"]["nz"]
        zf = np.linspace(0, 1, 4001)
        w_exact = _width(zf, continuum.bidisperse_steady(zf, phi0, D, s_s, s_l, k_s))
        v = [_width(r.z, _steady(r, m.scene, frac)) for r, m in zip(res[runs[0].name], runs)]
        rows.append(Row(fig.figure, f"10–90 % width of the steady interface, {runs[0].name}",
                        f"smoother for larger D (continuum steady state: {w_exact:.3f})", fmt(v),
                        close_to(v, w_exact, max(dz, 0.1 * w_exact)),
                        f"tolerance max(dz, 10 %) plus 2 sd; mean of φ over t ≥ {frac:g} t_end"))
    return rows

EXPLANATION = ("The CA interface cannot be thinner than about one row (dz), and moving grains one row per swap "
             "adds a numerical diffusivity of order |w| dz / 2 to D; at small D both widen the interface beyond "
             "the continuum's.")

FIGURE = register('fig14', kind='column', plot=plot, rows=rows, explanation=EXPLANATION)
