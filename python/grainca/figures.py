"""Figures in the paper's layout (matplotlib, no screen needed)."""

from __future__ import annotations

import numpy as np

from . import analysis


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def row_mean_and_gradings(t, z, mean_size, lattice, path, title=""):
    """sbar(z, t) as a colour map beside the final gradings at z = 0.1, 0.5, 0.9.

    ``mean_size`` is (len(t), len(z)); ``lattice`` the final (N_z, N_x) state.
    Writes a PNG to ``path`` and returns it.
    """
    plt = _pyplot()
    fig, (ax0, ax1) = plt.subplots(1, 2, figsize=(10, 4), constrained_layout=True)
    t = np.asarray(t)
    mesh = ax0.pcolormesh(t, z, np.asarray(mean_size).T, shading="nearest", cmap="viridis")
    fig.colorbar(mesh, ax=ax0, label=r"$\bar s$")
    ax0.set_xlabel("t")
    ax0.set_ylabel("z / H")
    ax0.set_title(r"row mean $\bar s(z, t)$")
    nz = lattice.shape[0]
    lo = max(float(lattice.min()), 1e-12)
    sizes = np.logspace(np.log10(lo), np.log10(float(lattice.max())), 200)
    for zz, colour, style in ((0.9, "C3", "-"), (0.5, "C2", "--"), (0.1, "k", "-.")):
        i = min(nz - 1, int(zz * nz))
        ax1.semilogx(sizes, analysis.grading(lattice[i], sizes), style, color=colour, label=f"z = {zz}")
        if np.unique(lattice[i]).size > 2:
            fit = analysis.lognormal_fit(lattice[i])
            ax1.semilogx(sizes, fit.cdf(sizes), ":", color="C0", lw=1)
    ax1.set_xlabel("s")
    ax1.set_ylabel("F(s)")
    ax1.set_ylim(0, 1)
    ax1.set_title("final gradings (dotted: log-normal fits)")
    ax1.legend(loc="upper left")
    if title:
        fig.suptitle(title)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
