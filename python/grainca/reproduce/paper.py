"""The paper's figures and the report: one plot function and one rows function per
figure file, keyed by its ``figure`` name.

Every number in the report is computed here from the results of the run; the
only constants are the paper's own quoted values (the "paper" column) and the
tolerances that decide the verdict column, stated beside each row.
"""

from __future__ import annotations

import datetime
import math
import os
import platform
from dataclasses import dataclass

import numpy as np

from .. import __version__, analysis
from . import continuum_ref as cref
from .runners import CONTINUUM_SUFFIX


# ---------------------------------------------------------------------------
# report rows
# ---------------------------------------------------------------------------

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


def _tag(quick):
    return "\n[--quick: reduced lattices]" if quick else ""


# ---------------------------------------------------------------------------
# fig03: closed comminution
# ---------------------------------------------------------------------------

def plot_fig03(fig, res, path, quick):
    plt = _pyplot()
    alphas = sorted({_param(fig, k, "initial", "alpha") for k in range(len(fig.members))})
    betas = sorted({_param(fig, k, "comminution", "beta") for k in range(len(fig.members))})
    f, axes = plt.subplots(len(alphas), len(betas), figsize=(9, 8), sharex=True, sharey=True,
                           constrained_layout=True, squeeze=False)
    for k, runs in enumerate(fig.members):
        a, b = _param(fig, k, "initial", "alpha"), _param(fig, k, "comminution", "beta")
        ax = axes[alphas.index(a)][betas.index(b)]
        r = res[runs[0].name][0]
        for ts, F in zip(r["snap_t"], r["gradings"]):
            ax.loglog(r["sizes"], np.where(F > 0, F, np.nan), label=f"t = {ts:g}")
        ax.set_title(fr"$\alpha_i$ = {a:g}, $\beta$ = {b:g}", fontsize=9)
        ax.set_xlim(1e-8, 1.5)
        ax.set_ylim(1e-6, 1.5)
    for ax in axes[-1]:
        ax.set_xlabel("s")
    for row in axes:
        row[0].set_ylabel("F(s)")
    axes[0][0].legend(fontsize=7, loc="lower right")
    f.suptitle(fig.title + _tag(quick), fontsize=10)
    f.savefig(path, dpi=90)
    plt.close(f)
    return path


def rows_fig03(fig, res, quick):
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
            vals = [r["alpha"][-1] for r in by[(a, b)]]
            rows.append(Row(fig.figure, f"α at t = {end:g}, α_i = {a:g}, β = {b:g}", "1.99 ± 0.01 (small β)",
                            fmt(vals), close_to(vals, 1.99, 0.01),
                            "tolerance: the paper's ± 0.01 plus 2 sd over seeds"))
        ss = []
        for a in alphas:
            for r in by[(a, b)]:
                ok = np.isfinite(r["alpha"])
                ss.append(analysis.steady_state_time(r["t"][ok], r["alpha"][ok], rtol=0.005))
        m = msd(ss)[0]
        rows.append(Row(fig.figure, f"time after which α stays within 0.5 % of its final value, β = {b:g} "
                        f"(all α_i)", "≈ 5 ('does not change appreciably after t = 5')", fmt_time(ss, end),
                        "agrees" if (np.isfinite(m) and m <= 7.5) else "differs",
                        "agrees when the mean is below 7.5 (the paper's 5 within a factor 1.5)"))
        finals = [msd([r["alpha"][-1] for r in by[(a, b)]]) for a in alphas]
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
            fin = [r["alpha"][-1] for r in by[(a, b)]]
            i2 = [int(np.argmin(np.abs(r["t"] - 2.0))) for r in by[(a, b)]]
            at2 = [r["alpha"][i] for r, i in zip(by[(a, b)], i2)]
            rising = msd(fin)[0] > msd(at2)[0] + 2 * msd(fin)[1] and msd(fin)[0] > 2.05
            rows.append(Row(fig.figure, f"α at t = {end:g} (α at t = 2), α_i = {a:g}, β = {b:g}",
                            "tends to 3 (large β keeps crushing the largest grains)",
                            f"{fmt(fin)}; at t = 2: {fmt(at2)}", "agrees" if rising else "differs",
                            "agrees when α still rises after t = 2 and exceeds 2.05; the paper shows no value"))
    return rows


# ---------------------------------------------------------------------------
# fig04: cycles of crushing
# ---------------------------------------------------------------------------

def plot_fig04(fig, res, path, quick):
    plt = _pyplot()
    r = res[fig.members[0][0].name][0]
    f, (a0, a1) = plt.subplots(2, 1, figsize=(6, 8), constrained_layout=True)
    for c, F, N in zip(r["cycles"], r["gradings"], r["numbers"]):
        a0.loglog(r["sizes"], np.where(F > 0, F, np.nan), label=f"{c} cycles")
        a1.loglog(r["sizes"], np.where(N > 0, N, np.nan), label=f"{c} cycles")
    a0.set_xlabel("s"), a0.set_ylabel("F(s)"), a0.set_xlim(1e-9, 1.5), a0.set_ylim(1e-7, 1.5)
    a1.set_xlabel("s"), a1.set_ylabel(r"$\Delta$: number of particles > s (normalised)"), a1.set_xlim(1e-9, 1.5)
    a0.legend(fontsize=7, loc="lower right")
    a0.set_title(fig.title + _tag(quick), fontsize=9)
    f.savefig(path, dpi=90)
    plt.close(f)
    return path


def rows_fig04(fig, res, quick):
    runs = res[fig.members[0][0].name]
    cyc = runs[0]["cycles"]
    last = int(cyc[-1])
    rows = []

    def at(c, key="alpha"):
        return [r[key][list(r["cycles"]).index(c)] for r in runs]

    if 1 in cyc:
        v = at(1)
        rows.append(Row(fig.figure, "α after 1 cycle (closed comminution to the absorbing state)", "2 (α = 1.99 ± 0.01)",
                        fmt(v), close_to(v, 1.99, 0.01), "tolerance ± 0.01 plus 2 sd"))
    for c in cyc:
        if 1 < c < last:
            rows.append(Row(fig.figure, f"α after {c} cycles", "between 2 and 3, rising", fmt(at(c)), "—",
                            "the paper shows these gradings but quotes no value"))
    v = at(last)
    rows.append(Row(fig.figure, f"α after {last} cycles (the last), from F", "→ 3 ('α_f = 3' after 500 cycles)",
                    fmt(v), close_to(v, 3.0, 0.1),
                    "agrees within 0.1 of 3 (plus 2 sd)" + ("; --quick runs far fewer than 500 cycles" if quick else "")))
    vn = at(last, "alpha_number")
    rows.append(Row(fig.figure, f"α after {last} cycles, slope of the number curve Δ(s)", "3",
                    fmt(vn), close_to(vn, 3.0, 0.1), "slope of log Δ against log s over 1e-4 .. 1e-1"))
    spc = [np.mean(r["steps_per_cycle"]) for r in runs]
    rows.append(Row(fig.figure, "steps per cycle to the absorbing state (dt = 0.05)", "— (not given)",
                    fmt(spc, 1), "—", "context for the cost"))
    return rows


# ---------------------------------------------------------------------------
# fig05: box counting
# ---------------------------------------------------------------------------

def plot_fig05(fig, res, path, quick):
    plt = _pyplot()
    runs = res[fig.members[0][0].name]
    f, ax = plt.subplots(figsize=(6, 4), constrained_layout=True)
    r0 = runs[0]
    nx = r0["cells"]
    for k, a in enumerate(r0["centres"]):
        vals = np.array([r["alpha"][k] for r in runs])
        ax.errorbar(r0["L"], np.nanmean(vals, axis=0), yerr=np.nanstd(vals, axis=0), marker="o", ms=3,
                    capsize=2, label=f"a = {a / nx:g} N_x")
    ax.set_xscale("log")
    ax.set_xlabel("window length L (cells)")
    ax.set_ylabel(r"$\alpha$ (fit of F over s = 1e-4 .. 1e-1)")
    ax.legend(fontsize=8)
    ax.set_title(fig.title + _tag(quick) + f"\nmean ± sd over {len(runs)} seeds", fontsize=9)
    f.savefig(path, dpi=90)
    plt.close(f)
    return path


def rows_fig05(fig, res, quick):
    runs = res[fig.members[0][0].name]
    L = runs[0]["L"]
    nx = runs[0]["cells"]
    whole = [r["alpha_all"] for r in runs]
    big = L >= min(int(fig.record.get("compare_from", 10000)), nx)
    dev_big = [np.nanmax(np.abs(r["alpha"][:, big] - r["alpha_all"])) for r in runs]
    dev_small = [np.nanmax(np.abs(r["alpha"][:, 0] - r["alpha_all"])) for r in runs]
    # systematic change with L: the mean over centres and seeds of alpha(L, a) - alpha(N_x),
    # whose sampling noise averages out, against its standard error
    flat = np.array([r["alpha"] - r["alpha_all"] for r in runs]).reshape(-1, L.size)   # (seed, centre) x L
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


# ---------------------------------------------------------------------------
# fig08 and fig09: bidisperse segregation
# ---------------------------------------------------------------------------

def _bi_sizes(scene):
    ini = scene["initial"]
    return ini["small"], ini["large"], ini["fraction_small"]


def _shock_errors(r, scene, fractions):
    """CA shock positions (level crossings of phi) at t = fraction * t_meet, with the RH values."""
    s_s, s_l, phi0 = _bi_sizes(scene)
    k_s = scene["segregation"]["k_s"]
    tm = cref.bidisperse_meeting_time(phi0, s_s, s_l, k_s)
    out = []
    for fr in fractions:
        i = int(np.argmin(np.abs(r["t"] - fr * tm)))
        t = r["t"][i]
        phi = _phi(r["sbar"][i], s_s, s_l)
        zl = cref.crossing(r["z"], phi, (1 + phi0) / 2)
        zu = cref.crossing(r["z"], phi, phi0 / 2, from_top=True)
        el, eu = cref.bidisperse_shocks(t, phi0, s_s, s_l, k_s)
        out.append((t, zl, zu, float(el), float(eu)))
    return out


def _rms_vs_shocks(r, scene):
    s_s, s_l, phi0 = _bi_sizes(scene)
    k_s = scene["segregation"]["k_s"]
    err = [_phi(sb, s_s, s_l) - cref.bidisperse_profile(r["z"], t, phi0, s_s, s_l, k_s)
           for t, sb in zip(r["t"][1:], r["sbar"][1:])]
    return float(np.sqrt(np.mean(np.square(err))))


def _row_mean_maps(fig, res, path, quick, overlay, note):
    """A 2 x 2 panel of sbar(t, z) colour maps, one per member, with `overlay(ax, r,
    scene)` (the continuum reference) drawn on the last."""
    plt = _pyplot()
    f, axes = plt.subplots(2, 2, figsize=(9, 7), sharex=True, sharey=True, constrained_layout=True)
    for ax, runs in zip(axes.ravel(), fig.members):
        r = res[runs[0].name][0]
        sc = runs[0].scene
        s_s, s_l, _ = _bi_sizes(sc)
        mesh = _colour_map(ax, r["t"], r["z"], r["sbar"], vmin=s_s, vmax=s_l)
        ax.set_title(runs[0].name, fontsize=9)
        if runs is fig.members[-1]:
            overlay(ax, r, sc)
    for ax in axes[-1]:
        ax.set_xlabel("t")
    for row in axes:
        row[0].set_ylabel("z / H")
    f.colorbar(mesh, ax=axes, label=r"$\bar s$", shrink=0.8)
    f.suptitle(fig.title + _tag(quick) + "\n" + note, fontsize=9)
    f.savefig(path, dpi=90)
    plt.close(f)
    return path


def plot_fig08(fig, res, path, quick):
    def shocks(ax, r, sc):
        s_s, s_l, phi0 = _bi_sizes(sc)
        t = np.linspace(0, r["t"][-1], 300)
        zl, zu = cref.bidisperse_shocks(t, phi0, s_s, s_l, sc["segregation"]["k_s"])
        ax.plot(t, zl, "k-", lw=1.2)
        ax.plot(t, zu, "k-", lw=1.2)
    return _row_mean_maps(fig, res, path, quick, shocks, "black: continuum shocks (Rankine-Hugoniot)")


def rows_fig08(fig, res, quick):
    rows = []
    rms = []
    for runs in fig.members:
        vals = [_rms_vs_shocks(r, m.scene) for r, m in zip(res[runs[0].name], runs)]
        rms.append(msd(vals))
        rows.append(Row(fig.figure, f"RMS |φ − φ_continuum| over z and t, {runs[0].name}",
                        "converges on the shock solution as N_x grows", fmt(vals), "—",
                        "φ = volume fraction of small grains from the row mean; "
                        "the binomial noise alone is of order 0.5 / sqrt(N_x)"))
    trend = rms[-1][0] < rms[0][0] and all(
        rms[k + 1][0] < rms[k][0] + 2 * math.hypot(rms[k][1], rms[k + 1][1]) for k in range(1, len(rms) - 1))
    rows.append(Row(fig.figure, "RMS error does not grow with N_x (N_x ≥ 10) and ends below N_x = 1", "yes",
                    "yes" if trend else "no: " + ", ".join(f"{x[0]:.3f}" for x in rms),
                    "agrees" if trend else "differs",
                    "growth within 2 combined sd counts as flat; at large N_x the error is set by dz, not N_x"))
    for runs in fig.members:
        v = [_segregated_fraction(r, m.scene) for r, m in zip(res[runs[0].name], runs)]
        rows.append(Row(fig.figure, f"fraction of small grains below z = φ0 at the end, {runs[0].name}",
                        "— (complete segregation shown for every N_x)", fmt(v), "—",
                        "docs/model.md expects N_x ~ 10 to jam with own-row means; the calibrated pair mean un-jams"))
    runs = fig.members[-1]
    rows += _shock_rows(fig.figure, runs, res, (0.25, 0.5, 0.75), final=True)
    return rows


def _shock_rows(figure, runs, res, fractions, final=False):
    rows = []
    sc = runs[0].scene
    s_s, s_l, phi0 = _bi_sizes(sc)
    dz = 1.0 / sc["lattice"]["nz"]
    per = [_shock_errors(r, m.scene, fractions) for r, m in zip(res[runs[0].name], runs)]
    tm = cref.bidisperse_meeting_time(phi0, s_s, s_l, sc["segregation"]["k_s"])
    for k, fr in enumerate(fractions):
        t, _, _, el, eu = per[0][k]
        for which, idx, exact in (("lower", 1, el), ("upper", 2, eu)):
            v = [p[k][idx] for p in per]
            rows.append(Row(figure, f"{which} shock z at t = {t:.3g} ({fr:g} t_meet), {runs[0].name}",
                            f"continuum (Rankine-Hugoniot): {exact:.3f}", fmt(v), close_to(v, exact, 2 * dz),
                            f"level crossing of φ; tolerance 2 dz = {2 * dz:.3f} plus 2 sd; t_meet = {tm:.3g}"))
    if final:
        zf = []
        for r in res[runs[0].name]:
            zf.append(cref.crossing(r["z"], _phi(r["sbar"][-1], s_s, s_l), 0.5))
        rows.append(Row(figure, f"final interface z at t = {res[runs[0].name][0]['t'][-1]:g}, {runs[0].name}",
                        f"continuum: z = φ0 = {phi0:g}", fmt(zf), close_to(zf, phi0, dz), "tolerance dz plus 2 sd"))
    return rows


def plot_fig09(fig, res, path, quick):
    plt = _pyplot()
    f, axes = plt.subplots(2, 3, figsize=(11, 6), sharex=True, sharey=True, constrained_layout=True)
    for k, runs in enumerate(fig.members):
        ax = axes.ravel()[k]
        r = res[runs[0].name][0]
        s_s, s_l, _ = _bi_sizes(runs[0].scene)
        mesh = _colour_map(ax, r["t"], r["z"], r["sbar"], vmin=s_s, vmax=s_l)
        ax.set_title(runs[0].name, fontsize=9)
    for ax in axes[-1]:
        ax.set_xlabel("t")
    for row in axes:
        row[0].set_ylabel("z / H")
    f.colorbar(mesh, ax=axes, label=r"$\bar s$", shrink=0.8)
    f.suptitle(fig.title + _tag(quick), fontsize=9)
    f.savefig(path, dpi=90)
    plt.close(f)
    return path


def _segregated_fraction(r, scene):
    s_s, s_l, phi0 = _bi_sizes(scene)
    phi = _phi(r["sbar"][-1], s_s, s_l)
    below = r["z"] < phi0
    return float(np.sum(phi[below]) / max(1e-300, np.sum(phi)))


def rows_fig09(fig, res, quick):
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
            v = [float(np.max(np.abs(_phi(ra["sbar"][-1], s_s, s_l) - _phi(rb["sbar"][-1], s_s, s_l))))
                 for ra, rb in zip(res[a[0].name], res[b[0].name])]
            rows.append(Row(fig.figure, f"largest |φ_simple − φ_inclined| over z at the end, {100 * phi0:g} % small",
                            "0 (final state independent of the shear profile)", fmt(v), close_to(v, 0.0, 0.1),
                            "same seed paired; agrees below 0.1 (one row of an imperfect interface) plus 2 sd"))
        if ("simple", phi0) in by:
            rows += _shock_rows(fig.figure, by[("simple", phi0)], res, (0.5,))
    return rows


# ---------------------------------------------------------------------------
# fig10: polydisperse segregation
# ---------------------------------------------------------------------------

STYLES = (("C3", "-"), ("C2", "--"), ("k", "-."))


def plot_fig10(fig, res, path, quick):
    plt = _pyplot()
    n = len(fig.members)
    f, axes = plt.subplots(n, 3, figsize=(11, 3 * n), constrained_layout=True, squeeze=False)
    for k, runs in enumerate(fig.members):
        r = res[runs[0].name][0]
        for (c, ls), z, F0, F1 in zip(STYLES, r["depths"], r["initial_gradings"], r["final_gradings"]):
            axes[k][0].semilogx(r["sizes"], F0, ls, color=c, label=f"z = {z:g}")
            axes[k][2].semilogx(r["sizes"], F1, ls, color=c, label=f"z = {z:g}")
        mesh = _colour_map(axes[k][1], r["t"], r["z"], r["sbar"])
        f.colorbar(mesh, ax=axes[k][1], label=r"$\bar s$")
        axes[k][0].set_ylabel(f"{runs[0].name}\nF(s)")
        for j in (0, 2):
            axes[k][j].set_xlim(1e-3, 1.2)
            axes[k][j].set_ylim(0, 1.02)
        axes[k][1].set_ylabel("z / H")
    axes[0][0].set_title("initial gradings")
    axes[0][1].set_title(r"$\bar s(z, t)$")
    axes[0][2].set_title("final gradings")
    axes[0][0].legend(fontsize=7)
    axes[-1][0].set_xlabel("s"), axes[-1][1].set_xlabel("t"), axes[-1][2].set_xlabel("s")
    f.suptitle(fig.title + _tag(quick), fontsize=9)
    f.savefig(path, dpi=80)
    plt.close(f)
    return path


def rows_fig10(fig, res, quick):
    rows = []
    for runs in fig.members:
        rr = res[runs[0].name]
        ratio = [r["sbar"][-1][r["rows"][0]] / r["sbar"][-1][r["rows"][-1]] for r in rr]
        rows.append(Row(fig.figure, f"final s̄(z = {rr[0]['depths'][0]:g}) / s̄(z = {rr[0]['depths'][-1]:g}), "
                        f"{runs[0].name}", "> 1: non-homogeneous steady state, large grains on top", fmt(ratio),
                        "agrees" if msd(ratio)[0] - 2 * msd(ratio)[1] > 1 else "differs", "agrees when above 1 by 2 sd"))
        ss = [analysis.steady_state_time(r["t"], r["sbar"], rtol=0.01) for r in rr]
        rows.append(Row(fig.figure, f"time after which s̄(z, t) stays within 1 % of its final profile, {runs[0].name}",
                        "— ('after some time')", fmt_time(ss, rr[0]["t"][-1]), "—", ""))
    return rows


# ---------------------------------------------------------------------------
# fig12: mixing only
# ---------------------------------------------------------------------------

def _fick(r, scene):
    s_s, s_l, phi0 = _bi_sizes(scene)
    D = scene["mixing"]["D"]
    dz = 1.0 / scene["lattice"]["nz"]
    return np.array([cref.fick_layered(r["z"], t, D, interface=phi0, dz=dz) for t in r["t"]])


def plot_fig12(fig, res, path, quick):
    def fick(ax, r, sc):
        s_s, s_l, _ = _bi_sizes(sc)
        sbar_fick = s_l - _fick(r, sc) * (s_l - s_s)
        ax.contour(r["t"], r["z"], sbar_fick.T, levels=np.linspace(s_s, s_l, 9)[1:-1], colors="w", linewidths=0.8)
    return _row_mean_maps(fig, res, path, quick, fick, "white contours: Fick's law")


def _mode_D(r, scene):
    """D from the decay of the slowest mode cos(pi z) of phi, fitted over its clean range."""
    s_s, s_l, _ = _bi_sizes(scene)
    phi = _phi(r["sbar"], s_s, s_l)
    amp = 2 * np.mean(phi * np.cos(np.pi * r["z"])[None, :], axis=1)
    t = r["t"]
    keep = (t > 0.05 * t[-1]) & (amp > 0.05 * amp[0])
    if np.count_nonzero(keep) < 3:
        return float("nan")
    slope = np.polyfit(t[keep], np.log(amp[keep]), 1)[0]
    return float(-slope / np.pi**2)


def rows_fig12(fig, res, quick):
    rows = []
    for runs in fig.members:
        sc = runs[0].scene
        nx = sc["lattice"]["nx"]
        s_s, s_l, _ = _bi_sizes(sc)
        v = [float(np.sqrt(np.mean((_phi(r["sbar"], s_s, s_l) - _fick(r, m.scene))[1:] ** 2)))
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


# ---------------------------------------------------------------------------
# fig13: comminution and mixing
# ---------------------------------------------------------------------------

def plot_fig13(fig, res, path, quick):
    plt = _pyplot()
    f, ax = plt.subplots(figsize=(6, 4.2), constrained_layout=True)
    Ds = [_param(fig, k, "mixing", "D") for k in range(len(fig.members))]
    times = res[fig.members[0][0].name][0]["alpha_t"]
    for k, (t, ls) in enumerate(zip(times, ("-", "--", "-.", ":"))):
        vals = np.array([[r["alpha"][k] for r in res[runs[0].name]] for runs in fig.members])
        ax.errorbar(Ds, np.nanmean(vals, axis=1), yerr=np.nanstd(vals, axis=1), ls=ls, color="k", marker="o", ms=3,
                    capsize=2, label=f"t = {t:g}")
    ax.set_xscale("log")
    ax.set_xlabel(r"$D / (k_b H^2)$")
    ax.set_ylabel(r"$\alpha$")
    ax.axhline(2.91, color="C3", lw=0.8, ls=":", label="paper: 2.91")
    ax.legend(fontsize=8)
    ax.set_title(fig.title + _tag(quick), fontsize=8)
    f.savefig(path, dpi=90)
    plt.close(f)
    return path


def rows_fig13(fig, res, quick):
    rows = []
    Ds = [_param(fig, k, "mixing", "D") for k in range(len(fig.members))]
    r0 = res[fig.members[0][0].name][0]
    t_first, t_last = r0["alpha_t"][0], r0["alpha_t"][-1]
    last = [[r["alpha"][-1] for r in res[runs[0].name]] for runs in fig.members]
    first = [[r["alpha"][0] for r in res[runs[0].name]] for runs in fig.members]
    kmax = int(np.argmax(Ds))
    rows.append(Row(fig.figure, f"α at t = {t_last:g}, largest D/(k_b H²) = {Ds[kmax]:g}", "2.91 (plateau)",
                    fmt(last[kmax]), close_to(last[kmax], 2.91, 0.02), "tolerance 0.02 plus 2 sd"
                    + ("; --quick stops at t = 50" if quick else "")))
    kmin = int(np.argmin(Ds))
    rows.append(Row(fig.figure, f"α at t = {t_first:g}, smallest D/(k_b H²) = {Ds[kmin]:g}",
                    "≈ 2 (short times: little mixing yet)", fmt(first[kmin]), close_to(first[kmin], 2.0, 0.05),
                    "tolerance 0.05 plus 2 sd"))
    for k, D in enumerate(Ds):
        rows.append(Row(fig.figure, f"α at t = {t_last:g}, D/(k_b H²) = {D:g}", "between 2 and 3, higher for larger D",
                        fmt(last[k]), "—", "the paper plots these but quotes no value"))
    stats_ = [msd(v) for v in last]
    idx = list(np.argsort(Ds))
    m_sorted = [stats_[k][0] for k in idx]
    s_sorted = [stats_[k][1] for k in idx]
    inc = all(m_sorted[k + 1] - m_sorted[k] > -0.01 - 2 * math.hypot(s_sorted[k], s_sorted[k + 1])
              for k in range(len(idx) - 1))
    rows.append(Row(fig.figure, f"α at t = {t_last:g} does not decrease as D grows", "yes ('faster as D grows')",
                    "yes" if inc else "no: " + ", ".join(f"{x:.3f}" for x in m_sorted), "agrees" if inc else "differs",
                    "seed means; a drop of less than 0.01 plus 2 combined sd counts as flat"))
    return rows


# ---------------------------------------------------------------------------
# fig14: bidisperse segregation with diffusion
# ---------------------------------------------------------------------------

def _steady(r, scene, frac):
    s_s, s_l, _ = _bi_sizes(scene)
    keep = r["t"] >= frac * r["t"][-1]
    return _phi(np.mean(r["sbar"][keep], axis=0), s_s, s_l)


def _width(z, phi):
    """10-90 % width of a falling interface."""
    return cref.crossing(z, phi, 0.1) - cref.crossing(z, phi, 0.9)


def plot_fig14(fig, res, path, quick):
    plt = _pyplot()
    n = len(fig.members)
    f, axes = plt.subplots(2, n, figsize=(4 * n, 6.5), constrained_layout=True, squeeze=False,
                           gridspec_kw=dict(height_ratios=[1.3, 1]))
    frac = float(fig.record.get("steady_from", 0.6))
    for k, runs in enumerate(fig.members):
        sc = runs[0].scene
        r = res[runs[0].name][0]
        s_s, s_l, phi0 = _bi_sizes(sc)
        mesh = _colour_map(axes[0][k], r["t"], r["z"], r["sbar"], vmin=s_s, vmax=s_l)
        axes[0][k].set_title(runs[0].name, fontsize=9)
        axes[0][k].set_xlabel("t")
        zf = np.linspace(0, 1, 801)
        exact = cref.bidisperse_steady_with_diffusion(zf, phi0, s_s, s_l, sc["segregation"]["k_s"], sc["mixing"]["D"])
        axes[1][k].plot(_steady(r, sc, frac), r["z"], "o", ms=2.5, label="grainca (steady mean)")
        axes[1][k].plot(exact, zf, "k-", lw=1, label="continuum steady state")
        axes[1][k].set_xlabel(r"$\phi$ (small-grain fraction)")
    axes[0][0].set_ylabel("z / H")
    axes[1][0].set_ylabel("z / H")
    axes[1][0].legend(fontsize=7)
    f.colorbar(mesh, ax=axes[0].tolist(), label=r"$\bar s$", shrink=0.8)
    f.suptitle(fig.title + _tag(quick) + "\nbottom row (grainca's addition): steady profile against the continuum",
               fontsize=9)
    f.savefig(path, dpi=90)
    plt.close(f)
    return path


def rows_fig14(fig, res, quick):
    rows = []
    frac = float(fig.record.get("steady_from", 0.6))
    for runs in fig.members:
        sc = runs[0].scene
        s_s, s_l, phi0 = _bi_sizes(sc)
        D, k_s = sc["mixing"]["D"], sc["segregation"]["k_s"]
        dz = 1.0 / sc["lattice"]["nz"]
        zf = np.linspace(0, 1, 4001)
        w_exact = _width(zf, cref.bidisperse_steady_with_diffusion(zf, phi0, s_s, s_l, k_s, D))
        v = [_width(r["z"], _steady(r, m.scene, frac)) for r, m in zip(res[runs[0].name], runs)]
        rows.append(Row(fig.figure, f"10–90 % width of the steady interface, {runs[0].name}",
                        f"smoother for larger D (continuum steady state: {w_exact:.3f})", fmt(v),
                        close_to(v, w_exact, max(dz, 0.1 * w_exact)),
                        f"tolerance max(dz, 10 %) plus 2 sd; mean of φ over t ≥ {frac:g} t_end"))
    return rows


# ---------------------------------------------------------------------------
# fig15 and fig16: log-normal gradings
# ---------------------------------------------------------------------------

def _ln_plot(ax, r, fits=True):
    for (c, ls), z, F, fit in zip(STYLES, r["depths"], r["final_gradings"], r.get("lognormal", [None] * 3)):
        ax.semilogx(r["sizes"], F, ls, color=c, label=f"z = {z:g}")
        if fits and fit is not None and np.all(np.isfinite(fit[:2])):
            mu, sigma = fit[0], fit[1]
            from scipy import special

            ax.semilogx(r["sizes"], 0.5 * special.erfc(-(np.log(r["sizes"]) - mu) / (sigma * np.sqrt(2))), "-",
                        color="C0", lw=0.8)
    ax.set_ylim(0, 1.02)
    ax.set_xlim(1e-6, 1.2)


def plot_fig15(fig, res, path, quick):
    plt = _pyplot()
    n = len(fig.members)
    f, axes = plt.subplots(3, n, figsize=(3.6 * n, 9), constrained_layout=True, squeeze=False)
    for k, runs in enumerate(fig.members):
        r = res[runs[0].name][0]
        mesh = _colour_map(axes[0][k], r["t"], r["z"], r["sbar"])
        f.colorbar(mesh, ax=axes[0][k], label=r"$\bar s$")
        axes[0][k].set_title(runs[0].name, fontsize=9)
        axes[0][k].set_xlabel("t")
        for tg in r["grading_t"]:
            axes[0][k].plot([tg] * len(r["depths"]), r["depths"], "wx", ms=7, mew=2)
        if len(r["gradings_at"]):
            for (c, ls), z, F in zip(STYLES, r["depths"], r["gradings_at"][0]):
                axes[1][k].semilogx(r["sizes"], F, ls, color=c, label=f"z = {z:g}")
            axes[1][k].set_title(f"t = {r['grading_t'][0]:g} (crosses)", fontsize=8)
        axes[1][k].set_ylim(0, 1.02), axes[1][k].set_xlim(1e-6, 1.2)
        _ln_plot(axes[2][k], r)
        axes[2][k].set_title(f"t = {r['t'][-1]:g}; blue: log-normal fits", fontsize=8)
        axes[2][k].set_xlabel("s")
    axes[0][0].set_ylabel("z / H"), axes[1][0].set_ylabel("F(s)"), axes[2][0].set_ylabel("F(s)")
    axes[1][0].legend(fontsize=7)
    f.suptitle(fig.title + _tag(quick), fontsize=9)
    f.savefig(path, dpi=80)
    plt.close(f)
    return path


def _ln_rows(fig, res, label_quantity):
    rows = []
    for runs in fig.members:
        rr = res[runs[0].name]
        for d, z in enumerate(rr[0]["depths"]):
            fits = np.array([r["lognormal"][d] for r in rr])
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
    col = np.mean(r["sbar"], axis=1)
    k = int(np.argmin(np.abs(r["t"] - 0.8 * r["t"][-1])))
    return float(abs(col[-1] - col[k]) / col[k])


def rows_fig15(fig, res, quick):
    rows = []
    tss = {}
    for runs in fig.members:
        rr = res[runs[0].name]
        v = [analysis.steady_state_time(r["t"], r["sbar"], rtol=0.02) for r in rr]
        tss[(runs[0].scene["comminution"]["k_b"], runs[0].scene["segregation"]["k_s"])] = msd(v)[0]
        rows.append(Row(fig.figure, f"time after which s̄(z, t) stays within 2 % of its final profile, {runs[0].name}",
                        "shorter for larger k_s or k_b", fmt_time(v, rr[0]["t"][-1]), "—", ""))
    for runs in fig.members:
        rr = res[runs[0].name]
        v = [_drift(r) for r in rr]
        rows.append(Row(fig.figure, f"relative change of the column-mean s̄ over the last 20 % of the run, {runs[0].name}",
                        "no significant change at steady state", fmt(v), "agrees" if msd(v)[0] < 0.02 else "differs",
                        "agrees below 2 %: crushing continues wherever segregation has made neighbours alike"))
    drifting = any(msd([_drift(r) for r in res[runs[0].name]])[0] >= 0.02 for runs in fig.members)
    keys = sorted(tss)
    ok = True
    for a in keys:
        for b in keys:
            if a != b and a[0] <= b[0] and a[1] <= b[1] and np.isfinite(tss[a]) and np.isfinite(tss[b]):
                ok &= tss[b] <= tss[a]
    rows.append(Row(fig.figure, "steady-state time never grows when k_b or k_s grows", "yes",
                    ("yes" if ok else "no") + ": " + ", ".join(f"(k_b, k_s) = {k}: {tss[k]:.2f}" for k in keys),
                    "—" if drifting else ("agrees" if ok else "differs"),
                    "pairwise over the cases with a finite time" + (
                        "; not tested: some case is still drifting (rows above), so these times mostly measure "
                        "the length of the run" if drifting else "")))
    rows += _ln_rows(fig, res, "log-normal fit of the final grading")
    return rows


def plot_fig16(fig, res, path, quick):
    plt = _pyplot()
    n = len(fig.members)
    f, axes = plt.subplots(n, 2, figsize=(9, 3 * n), constrained_layout=True, squeeze=False)
    for k, runs in enumerate(fig.members):
        r = res[runs[0].name][0]
        _ln_plot(axes[k][0], r)
        axes[k][0].set_ylabel(f"{runs[0].name}\nF(s)")
        mesh = _colour_map(axes[k][1], r["t"], r["z"], r["sbar"])
        f.colorbar(mesh, ax=axes[k][1], label=r"$\bar s$")
        axes[k][1].set_ylabel("z / H")
    axes[0][0].legend(fontsize=7)
    axes[0][0].set_title("final gradings; blue: log-normal fits", fontsize=9)
    axes[0][1].set_title(r"$\bar s(z, t)$", fontsize=9)
    axes[-1][0].set_xlabel("s"), axes[-1][1].set_xlabel("t")
    f.suptitle(fig.title + _tag(quick), fontsize=9)
    f.savefig(path, dpi=85)
    plt.close(f)
    return path


def rows_fig16(fig, res, quick):
    rows = _ln_rows(fig, res, "log-normal fit of the final grading")
    bottoms = []
    for runs in fig.members:
        rr = res[runs[0].name]
        v = [r["sbar"][-1][0] for r in rr]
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


# ---------------------------------------------------------------------------
# dispatch and report
# ---------------------------------------------------------------------------

def _key(fig):
    return fig.figure.split("_")[0]


def plot(fig, res, path, quick=False):
    out = globals()[f"plot_{_key(fig)}"](fig, res, path, quick)
    if any(k.endswith(CONTINUUM_SUFFIX) for k in res):
        plot_continuum(fig, res, path.replace(".png", "_continuum.png"), quick)
    return out


# ---------------------------------------------------------------------------
# the continuum member (grainca.continuum.solve, form "ca"), beside the CA
# ---------------------------------------------------------------------------

def _with_continuum(fig, res):
    """(member runs, CA results, continuum result) for the members that have a continuum."""
    out = []
    for runs in fig.members:
        c = res.get(runs[0].name + CONTINUUM_SUFFIX)
        if c and "error" not in c[0] and runs[0].name in res:
            out.append((runs, res[runs[0].name], c[0]))
    return out


def plot_continuum(fig, res, path, quick):
    plt = _pyplot()
    pairs = _with_continuum(fig, res)
    if not pairs:
        return None
    f, axes = plt.subplots(1, len(pairs), figsize=(4.2 * len(pairs), 3.8), constrained_layout=True, squeeze=False)
    for ax, (runs, ca, c) in zip(axes[0], pairs):
        if "sbar" in c:      # a column: sbar(z) at a few times
            for k, frac in enumerate((0.1, 0.5, 1.0)):
                t = frac * c["t"][-1]
                i = int(np.argmin(np.abs(c["t"] - t)))
                j = int(np.argmin(np.abs(ca[0]["t"] - t)))
                m = np.mean([r["sbar"][j] for r in ca], axis=0)
                ax.plot(m, ca[0]["z"], "-", color=f"C{k}", label=f"CA, t = {ca[0]['t'][j]:g}")
                ax.plot(c["sbar"][i], c["z"], "--", color=f"C{k}", label=f"continuum, t = {c['t'][i]:g}")
            ax.set_xlabel(r"$\bar s$"), ax.set_ylabel("z / H")
        else:                # closed comminution: the mean size over time
            for r in ca:
                ax.plot(r["t"], r.get("mean_t", np.full(r["t"].size, np.nan)), "-", color="C0", lw=0.8)
            ax.plot(c["t"], c["mean"], "--", color="C3", label="continuum: mean size")
            ax2 = ax.twinx()
            for r in ca:
                ax2.plot(r["t"], r["alpha"], "-", color="k", lw=0.6)
            ax2.plot(c["t"], c["alpha"], ":", color="k", label=r"$\alpha$ (CA solid, continuum dotted)")
            ax2.set_ylabel(r"$\alpha$"), ax.set_xlabel("t"), ax.set_ylabel("mean size")
            ax2.legend(fontsize=6, loc="lower left")
        ax.set_title(runs[0].name, fontsize=8)
        ax.legend(fontsize=6)
    f.suptitle(fig.title + _tag(quick) + "\nsolid: CA (seed mean); dashed: grainca.continuum.solve (form 'ca', "
               "the CA's mean field)", fontsize=8)
    f.savefig(path, dpi=85)
    plt.close(f)
    return path


def rows_continuum(fig, res, quick):
    key = _key(fig)
    rows = []
    if key == "fig04":
        from ..continuum import expressible
        why = expressible(fig.members[0][0].scene)
        rows.append(Row(fig.figure, "continuum model: cycles of crushing", "cannot be produced (the continuum forgets "
                        "neighbours)", f"refused: {why}", "agrees",
                        "its closed comminution never stops (every instant redraws neighbours): the limit of "
                        "cycles shuffled infinitely often (docs/continuum.md, section 12)"))
        return rows
    for runs, ca, c in _with_continuum(fig, res):
        name = runs[0].name
        if "sbar" in c:
            n = min(len(c["t"]), min(len(r["t"]) for r in ca))
            cam = np.mean([r["sbar"][:n] for r in ca], axis=0)
            d = float(np.mean(np.abs(c["sbar"][:n] - cam)))
            spread = float(np.mean(np.abs(ca[0]["sbar"][:n] - ca[-1]["sbar"][:n]))) if len(ca) > 1 else float("nan")
            rows.append(Row(fig.figure, f"continuum vs CA: mean |s̄_continuum − s̄_CA| over z and t, {name}",
                            "'captures segregation and mixing'", f"{d:.4f} (CA seed 1 vs seed {ca[-1].get('seed')}: "
                            f"{spread:.4f}; s̄ of the column {np.mean(cam):.3f})",
                            ("agrees" if d <= 2 * spread + 0.01 * np.mean(cam) else "differs") if np.isfinite(spread)
                            else "—", "agrees within twice the CA's own seed-to-seed difference plus 1 % of s̄"
                            + ("; --quick: the continuum at 5 classes per decade with comminution (about 6 % "
                               "of s̄ coarser than at 10, docs/accuracy.md)" if quick and "comminution" in runs[0].scene
                               else "")))
            if len(c.get("alpha", [])) and len(ca[0].get("alpha", [])):
                for k, t in enumerate(c["alpha_t"]):
                    ks = [list(np.round(r["alpha_t"], 9)).index(round(t, 9)) for r in ca if t in np.round(r["alpha_t"], 9)]
                    if len(ks) != len(ca):
                        continue
                    v = [r["alpha"][j] for r, j in zip(ca, ks)]
                    rows.append(Row(fig.figure, f"α at t = {t:g}, {name}: CA against the continuum",
                                    "— (the paper has no continuum α)", f"CA {fmt(v)}; continuum {c['alpha'][k]:.3f}",
                                    "—", "α of the pooled grading over s = 1e-4 .. 1e-1"))
        else:
            v = [r["alpha"][-1] for r in ca]
            rows.append(Row(fig.figure, f"α at t = {c['t'][-1]:g}, {name}: CA against the continuum",
                            "—", f"CA {fmt(v)}; continuum {c['alpha'][-1]:.3f}", "—",
                            "the continuum's fragments U s' give F ∝ s below every grain from the first break"))
            absorbed = [r.get("absorbed_at", float("nan")) for r in ca]
            rows.append(Row(fig.figure, f"mean size at t = {c['t'][-1]:g}, {name}: continuum; CA absorbed at",
                            "— (the CA stops where no cell is eligible)",
                            f"continuum {c['mean'][-1]:.4f} (still falling: {c['mean'][-2]:.4f} one record "
                            f"earlier); CA absorbing at t = {fmt_time(absorbed, c['t'][-1])}", "—",
                            "independent neighbours keep some grain eligible at every size: it never stops"))
    return rows


def failures(res):
    """Error messages of the runs of one figure that failed."""
    return [f"{name}, seed {r.get('seed')}: {r['error']}" for name, rr in res.items() for r in rr if "error" in r]


def rows(fig, res, quick=False):
    failed = failures(res)
    if failed or not res:
        return [Row(fig.figure, "the runs of this figure", "—", "run failed: " + ("; ".join(failed) or "no results"),
                    "differs", "no figure and no numbers; fix the run and use --replot or rerun --only this figure")]
    out = globals()[f"rows_{_key(fig)}"](fig, res, quick)
    if _key(fig) == "fig04" or any(k.endswith(CONTINUUM_SUFFIX) for k in res):
        out += rows_continuum(fig, res, quick)
    return out


#: what we think lies behind each disagreement, keyed by figure; printed under the
#: table only for figures that have a row marked "differs"
EXPLANATIONS = {
    "fig03": "α is a least-squares slope over s = 1e-4 .. 1e-1 of a grading that is not a perfect power law; "
             "the paper's ± 0.01 is tighter than the seed-to-seed spread at reduced N_x, and the steady state of "
             "the closed system is approached slowly (the last eligible cells break at rate k_b but are rare).",
    "fig04": "The climb towards α = 3 is slow: each cycle only adds breakage among the coarsest grains, so after "
             "few cycles (and in --quick, far fewer than 500) α is still well below 3.",
    "fig05": "Small windows hold few cells below s = 1e-3, so α fitted there is noisy (sampling, not a change "
             "of slope).",
    "fig08": "Rows of one size have no drive under the row mean (docs/model.md: frozen layers), so small N_x "
             "stalls; the shock positions are measured as level crossings on a lattice of spacing dz.",
    "fig09": "Inclined shear vanishes at the free surface (gdot = sqrt(1 - z)), so the top rows segregate very "
             "slowly and the final state is reached only long after the simple-shear one.",
    "fig12": "With N_x = 1 or 5 a row holds too few cells for its mean to follow Fick's law; the remaining "
             "difference is the binomial noise of N_x cells.",
    "fig13": "The paper does not give the initial grading, β, the range of D or the time step; ours are in the "
             "figure file. The value at the largest D depends on how long the run lasts against the time scale "
             "of crushing in a well-mixed row. Continuum rows: the continuum (form 'ca') redraws every grain's neighbours at every instant, so it keeps crushing where the CA's crushed neighbourhoods slow or stop it; it agrees where something reshuffles neighbours fast (strong mixing; docs/continuum.md, section 12).",
    "fig14": "The CA interface cannot be thinner than about one row (dz), and moving grains one row per swap "
             "adds a numerical diffusivity of order |w| dz / 2 to D; at small D both widen the interface beyond "
             "the continuum's.",
    "fig15": "The paper's 'log-normal, with p < 0.001 in the bottom half' is ambiguous: a KS p-value below 0.001 "
             "rejects the log-normal. We report both the KS distance and p; p depends mostly on N_x (the number "
             "of cells in a row), so a small lattice gives large p and a large one small p for the same shape. "
             "Under our rules crushing does not stop: segregation makes x-neighbours alike, which is exactly the "
             "crushing condition, so the mean size keeps falling (the drift rows) and a 'steady-state time' "
             "mostly measures the length of the run. Our (k_b, k_s) cases are not the paper's (it gives none). Continuum rows: the continuum (form 'ca') redraws every grain's neighbours at every instant, so it keeps crushing where the CA's crushed neighbourhoods slow or stop it; it agrees where something reshuffles neighbours fast (strong mixing; docs/continuum.md, section 12).",
    "fig16": "As figure 15 for the fits. Where the bottom-row row differs: mixing brings coarse grains back "
             "into the bottom rows, which raises their mean size; the paper's finer bottom layer with mixing may "
             "rest on a different time, β or lattice, none of which it gives. Continuum rows: the continuum (form 'ca') redraws every grain's neighbours at every instant, so it keeps crushing where the CA's crushed neighbourhoods slow or stop it; it agrees where something reshuffles neighbours fast (strong mixing; docs/continuum.md, section 12).",
}


def write_report(figs, results, path, quick=False, wall=float("nan"), jobs=2, replot=False):
    all_rows = []
    for fig in figs:
        all_rows += rows(fig, results.get(fig.figure, {}), quick)
    n_runs = sum(len(r) for f in figs for r in f.members)
    cells = sum(res.get("cells", 0) * res.get("steps", 0) for f in results.values() for rr in f.values() for res in rr)
    run_wall = sum(res.get("wall_total", 0.0) for f in results.values() for rr in f.values() for res in rr)
    lines = [
        "# grainca against Marks & Einav: the reproduction report",
        "",
        f"Generated by `python -m grainca.reproduce{' --quick' if quick else ''}` (grainca {__version__}, "
        f"{datetime.datetime.now(datetime.timezone.utc):%Y-%m-%d %H:%M} UTC, {platform.machine()}, "
        f"{os.cpu_count()} cores, {jobs} processes).",
        "",
        f"{len(figs)} figures, {n_runs} runs (every member with every seed), {cells / 1e9:.3g} × 10⁹ cell-updates, "
        f"{run_wall:.0f} s of worker time, {wall:.0f} s wall for the runs" + (" (figures and report redone from the saved data)" if replot else "") + ".",
        "",
    ]
    if quick:
        lines += ["**--quick mode**: lattices and runs are scaled down (each figure file's `[quick]` table), so "
                  "numbers are noisier than the paper's and some rows (500 cycles, t = 500) are measured at the "
                  "reduced end; the full mode is what docs/paper/ holds.", ""]
    lines += [
        "Measured values are mean ± standard deviation over seeds (n = number of seeds). The verdict compares "
        "with the paper's value using the tolerance stated in the note; '—' marks a row that documents a "
        "quantity the paper shows but does not quantify. The scenes, sizes and time steps the paper does not "
        "give are recorded in `scenes/paper/` with the reason for each.",
        "",
        "| figure | quantity | paper | grainca | verdict | note |",
        "|---|---|---|---|---|---|",
    ]
    for r in all_rows:
        cells_ = [r.figure, r.quantity, r.paper, r.measured, r.verdict, r.note]
        lines.append("| " + " | ".join(str(c).replace("|", "\\|") for c in cells_) + " |")
    counts = {v: sum(r.verdict == v for r in all_rows) for v in ("agrees", "differs", "—")}
    lines += ["", f"{counts['agrees']} rows agree, {counts['differs']} differ, {counts['—']} are documentation only.", ""]
    differ = sorted({r.figure for r in all_rows if r.verdict == "differs"})
    if differ:
        lines += ["## Where grainca differs, and why we think it does", ""]
        for name in differ:
            lines.append(f"- **{name}**: {EXPLANATIONS.get(name.split('_')[0], '(no explanation recorded)')}")
        lines.append("")
    lines += ["## Figures", ""]
    for fig in figs:
        lines.append(f"- [{fig.figure}]({fig.figure}.png): {fig.title} (`{os.path.relpath(fig.path)}`)")
    lines.append("")
    with open(path, "w", encoding="utf-8") as f:
        f.write("\n".join(lines))
    return path
