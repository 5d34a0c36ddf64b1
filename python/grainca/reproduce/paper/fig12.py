"""fig12: mixing only: its plot, its report rows and the explanation of a difference.
"""

from __future__ import annotations

import math

import numpy as np

from ... import continuum
from ._common import Row, _bi_sizes, _phi, _row_mean_maps, close_to, fmt, msd
from . import register


def _fick(r, scene):
    s_s, s_l, phi0 = _bi_sizes(scene)
    D = scene["mixing"]["D"]
    dz = 1.0 / scene["lattice"]["nz"]
    return np.array([continuum.mixing_exact(r.z, float(t), phi0, D, dz=dz) for t in r.t])


def _mode_D(r, scene):
    """D from the decay of the slowest mode cos(pi z) of phi, fitted over its clean range."""
    s_s, s_l, _ = _bi_sizes(scene)
    phi = _phi(r.sbar, s_s, s_l)
    amp = 2 * np.mean(phi * np.cos(np.pi * r.z)[None, :], axis=1)
    t = r.t
    keep = (t > 0.05 * t[-1]) & (amp > 0.05 * amp[0])
    if np.count_nonzero(keep) < 3:
        return float("nan")
    slope = np.polyfit(t[keep], np.log(amp[keep]), 1)[0]
    return float(-slope / np.pi**2)


def plot(fig, res, path, quick):
    def fick(ax, r, sc):
        s_s, s_l, _ = _bi_sizes(sc)
        sbar_fick = s_l - _fick(r, sc) * (s_l - s_s)
        ax.contour(r.t, r.z, sbar_fick.T, levels=np.linspace(s_s, s_l, 9)[1:-1], colors="w", linewidths=0.8)
    return _row_mean_maps(fig, res, path, quick, fick, "white contours: Fick's law")


def rows(fig, res, quick):
    rows = []
    for runs in fig.members:
        sc = runs[0].scene
        nx = sc["lattice"]["nx"]
        s_s, s_l, _ = _bi_sizes(sc)
        v = [float(np.sqrt(np.mean((_phi(r.sbar, s_s, s_l) - _fick(r, m.scene))[1:] ** 2)))
             for r, m in zip(res[runs[0].name], runs)]
        bound = 0.5 / math.sqrt(nx) + 0.01
        rows.append(Row(fig.figure, f"RMS |φ − φ_Fick| over z and t, {runs[0].name}",
                        "converges on Fick's law as N_x grows", fmt(v),
                        "agrees" if msd(v)[0] <= bound else "differs",
                        f"agrees below the binomial noise 0.5/sqrt(N_x) plus 0.01 = {bound:.3f}"))
    runs = fig.members[-1]
    D = runs[0].scene["mixing"]["D"]
    v = [_mode_D(r, m.scene) for r, m in zip(res[runs[0].name], runs)]
    rows.append(Row(fig.figure, f"D from the decay of the slowest mode cos(πz), {runs[0].name}",
                    f"D = {D:g} (Fick's law)", fmt(v, 5), close_to(v, D, 0.03 * D), "tolerance 3 % plus 2 sd"))
    return rows

EXPLANATION = ("With N_x = 1 or 5 a row holds too few cells for its mean to follow Fick's law; the remaining "
             "difference is the binomial noise of N_x cells.")

FIGURE = register('fig12', kind='column', plot=plot, rows=rows, explanation=EXPLANATION)
