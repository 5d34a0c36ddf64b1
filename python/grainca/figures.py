"""The standard figures of grainca files (matplotlib, no screen needed).

``plot(path, out_dir)`` draws every figure a file supports, whatever kind of grainca
file it is (``python -m grainca plot FILE -o DIR`` calls it):

- a run's output ``OUT.h5``, or an unfinished run (``OUT.h5`` whose ``OUT.h5.run/``
  exists, or the run directory itself): the row-mean map ``sbar(z, t)``, gradings at
  chosen depths with their log-normal fits, ``alpha`` against time or cycle when
  ``N_z = 1``, the event counters, and the snapshots as images;
- one snapshot file of a run directory: the lattice as an image and its gradings;
- a sweep's index: one row-mean map per member, on a grid along the swept keys;
- a flow scene's file ([flow], docs/flow.md): the mean size over (x = distance down
  the slope, z) at chosen times, the basal row's and the column's gradings at several
  stations, the outflow's grading over time (the deposit), the event counters and the
  snapshots (the stations side by side).

Each figure is also a function of an opened file (``grainca.open(path)``) that draws
into a matplotlib ``Axes`` (or a new figure), so a notebook gets the same pictures:
``row_mean_map``, ``gradings``, ``alpha_series``, ``counters``, ``snapshots``,
``animate``; for a flow file ``station_map`` (and ``station_maps``),
``station_gradings`` and ``outflow_gradings``. A file that is not grainca's raises
``ValueError``.
"""

from __future__ import annotations

import math
import os
from typing import List, Optional, Sequence

import numpy as np

from . import _core, _durable, analysis

__all__ = ["plot", "kind_of", "row_mean_map", "gradings", "alpha_series", "counters", "has_events", "snapshots",
           "lattice_image", "sweep_grid", "animate", "overview", "row_mean_and_gradings", "station_map",
           "station_maps", "station_gradings", "outflow_gradings", "DEPTHS"]

DEPTHS = (0.9, 0.5, 0.1)   #: default depths z / H of the grading panels, top to bottom
_STYLES = ("-", "--", "-.", ":")
COUNTERS = tuple(c["name"] for c in _core.counters if not c["per_step"])  # the rules' event counters


def _pyplot():
    import matplotlib

    if matplotlib.get_backend().lower() not in ("agg", "module://matplotlib_inline.backend_inline") and \
            not os.environ.get("DISPLAY"):
        matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _axes(ax, figsize=(5, 4)):
    if ax is not None:
        return ax.figure, ax
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=figsize, constrained_layout=True)
    return fig, ax


def _fit_title(fig, text, fontsize=None):
    """``fig.suptitle(text)``, wrapped onto two or three lines, then shrunk, until it fits
    the figure's width (measured with the renderer): a long title loses nothing."""
    import textwrap

    t = fig.suptitle(text, fontsize=fontsize)
    renderer = fig.canvas.get_renderer()

    def fits():
        return t.get_window_extent(renderer).width <= 0.98 * fig.bbox.width

    if fits():
        return t
    for lines in (2, 3):
        t.set_text("\n".join(textwrap.wrap(text, width=-(-len(text) // lines) + 4)))
        if fits():
            return t
    size = t.get_fontsize()
    while not fits() and size > 5:
        size -= 0.5
        t.set_fontsize(size)
    return t


def _scale(out, quantity):
    """The factor and the axis label of ``quantity`` ("H", "time" or "size") from the
    scene's ``[units]`` ("0.1 m": values times 0.1, in m); ``(1, None)`` without."""
    text = (getattr(out, "scene", None) or {}).get("units", {}).get(quantity)
    if not text:
        return 1.0, None
    number, _, unit = text.partition(" ")
    try:
        return float(number), unit
    except ValueError:
        return 1.0, text


def _axis_label(out, quantity, bare):
    factor, unit = _scale(out, quantity)
    names = {"H": "z", "time": "t", "size": "s"}
    return bare if unit is None else f"{names[quantity]} ({unit})"


def _integer_ticks(ax, label):
    """Cycles and record numbers are whole: no tick at 1.25 cycles."""
    if label in ("cycle", "record"):
        from matplotlib.ticker import MaxNLocator

        ax.xaxis.set_major_locator(MaxNLocator(integer=True))


# -- what a file is ------------------------------------------------------------

def kind_of(path) -> str:
    """What grainca file ``path`` is: ``"output"`` (a run's file, finished or
    unfinished, or a run directory), ``"snapshot"`` or ``"sweep"``. Raises
    ``FileNotFoundError`` if there is nothing, ``ValueError`` if it is not a
    grainca file."""
    path = os.fspath(path)
    if path.endswith(".run") and os.path.isdir(path):
        return "output"
    if os.path.isdir(path + ".run"):
        return "output"
    if os.path.isdir(path):
        raise ValueError(f"{path}: a directory, not a grainca file (nor a run directory OUT.h5.run)")
    if not os.path.exists(path):
        raise FileNotFoundError(f"no grainca file {path!r}")
    with _reading(path) as f:   # a FIFO or a device is refused before it is opened
        fmt = f.attrs.get("format")
    fmt = fmt.decode() if isinstance(fmt, bytes) else fmt
    kinds = {_core.format_name: "output", _core.snapshot_format_name: "snapshot", _core.sweep_format_name: "sweep"}
    if fmt not in kinds:
        raise ValueError(f"{path}: an HDF5 file, but not one written by grainca")
    return kinds[fmt]


class _reading:
    """``with _reading(path) as f``: an HDF5 file read by a figure, refused before it is
    opened if it is not a regular file; damage met while reading (a checksum, a broken
    index) is a ValueError naming the file, as grainca.open's."""

    def __init__(self, path):
        from . import io

        self.path = os.fspath(path)
        self.f = io.open_hdf5(self.path)

    def __enter__(self):
        return self.f

    def __exit__(self, kind, value, tb):
        from . import io

        self.f.close()
        if kind is not None and issubclass(kind, io._DAMAGE):
            raise ValueError(f"{self.path}: cannot be read, damaged ({io._one_line(value)})") from None
        return False


def _open_output(path):
    from . import io

    path = os.fspath(path)
    if path.endswith(".run") and os.path.isdir(path):
        path = path[:-len(".run")]
    return io.open(path)


def _snapshot_data(out, k: int) -> np.ndarray:
    """Snapshot k of an output: from the file, or from its run directory while the
    run is unfinished (a checkpoint's /snapshots reads as NaN)."""
    if out.status == "complete":
        return out.snapshot(k)
    p = os.path.join(os.path.dirname(out.path), _core.snapshot_file_name(k))
    with _reading(p) as f:
        return f["lattice"][...]


def _record_axis(out):
    """The x axis of a time series: model time (in [units] time, if the scene gives
    them), or the cycle with [cycles]; the record number if neither increases strictly
    (cycles with nothing to break)."""
    if "cycles" in out.scene:
        x, label = np.asarray(out.cycle, dtype=float), "cycle"
    else:
        factor, _ = _scale(out, "time")
        x, label = np.asarray(out.time, dtype=float) * factor, _axis_label(out, "time", "t")
    if x.size > 1 and np.any(np.diff(x) <= 0):
        return np.arange(x.size, dtype=float), "record"
    return x, label


def _name(out) -> str:
    """OUT of OUT.h5, also for a checkpoint in OUT.h5.run/."""
    p = out.path
    if os.path.basename(p).startswith("checkpoint") and os.path.dirname(p).endswith(".run"):
        p = os.path.dirname(p)[:-len(".run")]
    base = os.path.basename(p)
    return base[:-len(".h5")] if base.endswith(".h5") else base


def _continuum(out) -> bool:
    return getattr(out, "model", "ca") == "continuum"


def _stations(out) -> int:
    """A flow file's stations N_c; 0 for a closed column (or anything without them)."""
    return int(getattr(out, "stations", 0) or 0)


def _title(out) -> str:
    sc = out.scene
    what = sc.get("description") or ("grainca continuum" if _continuum(out) else "grainca run")
    state = "" if out.status == "complete" else f", unfinished (checkpoint at t = {out.lattice_time:g})"
    nc = _stations(out)
    stations = f"{nc} station{'s' if nc > 1 else ''} of " if nc else ""
    nz = sc["lattice"]["nz"]
    size = (f"continuum, form {out.form}, {stations}{nz} row{'s' if nz != 1 else ''}" if _continuum(out)
            else f"{stations}{nz} x {sc['lattice']['nx']}")
    return f"{_name(out)}: {what} ({size}{state})"


# -- the figures of a run's file -------------------------------------------------

def _spans_decades(v) -> bool:
    """Positive values whose largest is more than ten times the smallest: a log scale."""
    v = np.asarray(v, dtype=float)
    v = v[np.isfinite(v)]
    return v.size > 0 and v.min() > 0 and v.max() > 10 * v.min()


def row_mean_map(out, ax=None, colorbar=True, title=None):
    """The row means ``sbar(z, t)`` as a colour map: records along x (model time, or
    the cycle with ``[cycles]``), height ``z / H`` up; on a log colour scale where
    ``sbar`` spans more than a decade. A lattice of one row (``N_z = 1``) has no
    height to map: its row mean is drawn against time."""
    fig, ax = _axes(ax)
    x, label = _record_axis(out)
    m = np.asarray(out.mean_size, dtype=float)
    size_factor, _ = _scale(out, "size")
    m = m * size_factor
    sbar = r"$\bar s$" if _scale(out, "size")[1] is None else rf"$\bar s$ ({_scale(out, 'size')[1]})"
    _integer_ticks(ax, label)
    ax.set_xlabel(label)
    if m.shape[1] == 1:
        ax.plot(x, m[:, 0], ".-" if x.size < 60 else "-")
        if _spans_decades(m):
            ax.set_yscale("log")
        ax.set_ylabel(sbar + " of the one row")
        ax.set_title(r"row mean $\bar s(t)$ ($N_z = 1$)" if title is None else title)
        return ax
    if x.size == 1:  # one record: a single column
        x = np.array([x[0] - 0.5, x[0] + 0.5])
        m = np.repeat(m, 2, axis=0)
    from matplotlib.colors import LogNorm

    norm = LogNorm(vmin=np.nanmin(m), vmax=np.nanmax(m)) if _spans_decades(m) else None
    z_factor, _ = _scale(out, "H")
    mesh = ax.pcolormesh(x, np.asarray(out.z) * z_factor, m.T, shading="nearest", cmap="viridis", norm=norm)
    if colorbar:
        fig.colorbar(mesh, ax=ax, label=sbar)
    ax.set_ylabel(_axis_label(out, "H", "z / H"))
    ax.set_title(r"row mean $\bar s(z, t)$" if title is None else title)
    return ax


#: The part of F(s) a grading axis shows: from where F reaches this fraction to where it
#: reaches 1, so that no decade on the axis is empty.
_F_SHOWN = 1e-3


def _shown_edges(edges, F):
    """The bin edges a grading axis shows: from where some curve reaches F = 0.001 to
    where all reach 1 (one bin either side)."""
    keep = np.flatnonzero(np.any(F >= _F_SHOWN, axis=0))
    first = max(0, keep[0] - 1) if keep.size else 0
    full = np.flatnonzero(np.all(F >= 1 - 1e-12, axis=0))
    last = min(edges.size - 1, full[0] + 1) if full.size else edges.size - 1
    return slice(first, max(last, first + 1) + 1)


def gradings(out, depths: Sequence[float] = DEPTHS, ax=None, lattice=None, title=None):
    """The gradings ``F(s)`` of the rows at heights ``depths`` (``z / H`` in [0, 1];
    each row once) of the lattice the file ends on (or of ``lattice``), each with its
    maximum-likelihood log-normal fit (dotted) where the row has more than two sizes.
    The size axis spans the sizes from ``F = 0.001`` to ``F = 1`` of those rows. The
    title (unless given) says what is dotted, if anything is."""
    fig, ax = _axes(ax)
    s = np.asarray(out.lattice if lattice is None else lattice)
    if lattice is None and s.size and np.all(np.isnan(s)) and hasattr(out, "cdf"):
        return _continuum_gradings(out, depths, ax, title)
    nz = s.shape[0]
    rows = _rows_at(depths, nz)
    drawn = s[rows]
    lo = max(float(np.quantile(drawn, _F_SHOWN)), 1e-300)
    hi = float(drawn.max())
    factor, _ = _scale(out, "size")
    sizes = np.logspace(np.log10(lo), np.log10(hi), 200) if hi > lo else np.array([lo / 2, lo, 2 * lo])
    fitted = False
    for k, i in enumerate(rows):
        colour = f"C{k}"
        ax.semilogx(sizes * factor, analysis.grading(s[i], sizes), _STYLES[k % len(_STYLES)], color=colour,
                    label=f"z = {(i + 0.5) / nz:.3g}")
        if np.unique(s[i]).size > 2:
            fit = analysis.lognormal_fit(s[i])
            ax.semilogx(sizes * factor, fit.cdf(sizes), ":", color=colour, lw=1)
            fitted = True
    if hi > lo:
        ax.set_xlim(lo * factor, hi * factor)
    if title is None:
        title = "gradings" + (" (dotted: log-normal fits)" if fitted else "")
    elif not fitted:
        title = title.replace(" (dotted: log-normal fits)", "")
    return _grading_axes(ax, title, _axis_label(out, "size", "s"))


def _rows_at(depths, nz):
    """The row holding each height of ``depths`` (z / H in [0, 1]), each row once (a
    lattice of few rows holds several heights in one)."""
    rows = []
    for zz in depths:
        if not 0 <= zz <= 1:
            raise ValueError(f"depths must lie in [0, 1] (z / H; got {zz})")
        i = min(nz - 1, int(zz * nz))
        if i not in rows:
            rows.append(i)
    return rows


def _grading_axes(ax, title, xlabel="s"):
    ax.set_xlabel(xlabel)
    ax.set_ylabel("F(s)")
    ax.set_ylim(0, 1)
    ax.set_title(title)
    ax.legend(loc="upper left")
    return ax


def _point_sizes(out):
    """The continuum's exact sizes where it solved the file's scene on point classes, else None."""
    from .continuum.classes import point_sizes
    from .scene import rules_on

    sc = out.scene
    edges = np.asarray(out.size, dtype=float)
    try:
        points = point_sizes(sc, bool(rules_on(sc).get("comminution")))
    except (KeyError, TypeError, ValueError):
        return None
    if points is None or points.size == 0:
        return None
    # each step is read at the first edge at or above its size: there must be one below the next size
    at = np.searchsorted(edges, points, side="left")
    if np.any(at >= edges.size) or np.any(edges[np.minimum(at[:-1], edges.size - 1)] >= points[1:]):
        return None
    return points


def _continuum_gradings(out, depths, ax, title):
    """A continuum file (docs/continuum.md, section 11) has no cells: its final F is the
    grading record at the bin edges (no log-normal fit: there is no sample to fit)."""
    F = out.cdf()[-1]
    nz = F.shape[0]
    rows = _rows_at(depths, nz)
    edges = np.asarray(out.size, dtype=float)
    shown = _shown_edges(edges, F[rows])
    factor, _ = _scale(out, "size")
    points = _point_sizes(out)
    for k, i in enumerate(rows):
        style = dict(color=f"C{k}", label=f"z = {(i + 0.5) / nz:.3g}")
        if points is not None:
            # point classes: F is flat between two sizes and steps at each, by the volume there
            # (read from the record at an edge between that size and the next)
            at = np.searchsorted(edges, points, side="left")
            steps = np.append(F[i, at[:-1]], 1.0)
            lo, hi = edges[shown][0], edges[shown][-1]
            x = np.concatenate([[min(lo, points[0] / 2)], points, [max(hi, points[-1] * 2)]])
            y = np.concatenate([[0.0], steps, [1.0]])
            ax.step(x * factor, y, _STYLES[k % len(_STYLES)], where="post", **style)
            ax.set_xscale("log")
        else:
            ax.semilogx(edges[shown] * factor, F[i, shown], _STYLES[k % len(_STYLES)], **style)
    if title is None or "log-normal" in title:
        title = "gradings (continuum: from the grading record)"
    return _grading_axes(ax, title, _axis_label(out, "size", "s"))


def _alpha_of_grading(edges, F, smin, smax):
    """alpha = 3 - d ln F / d ln s over the bin edges in [smin, smax] where F > 0:
    the fit analysis.fractal_dimension makes, at the file's exact F(size[k])."""
    from scipy import stats

    keep = (edges >= smin) & (edges <= smax) & (F > 0)
    if np.count_nonzero(keep) < 3 or np.ptp(np.log(F[keep])) == 0:
        return math.nan
    return float(3.0 - stats.linregress(np.log(edges[keep]), np.log(F[keep])).slope)


def alpha_series(out, ax=None, smin=1e-4, smax=1e-1, title=None):
    """The fractal dimension ``alpha`` of the grading against time (or cycle), for a
    lattice of one row (``N_z = 1``: the paper's closed comminution). Each record's
    ``F(s)`` at the bin edges is exact (docs/output.md), so ``alpha`` is fitted to
    those in ``[smin, smax]`` (where some cell is that small)."""
    if out.mean_size.shape[1] != 1:
        raise ValueError(f"alpha against time is drawn for N_z = 1 (this lattice has N_z = {out.mean_size.shape[1]})")
    fig, ax = _axes(ax)
    x, label = _record_axis(out)
    F = out.cdf()[:, 0, :]
    alpha = np.array([_alpha_of_grading(out.size, f, smin, smax) for f in F])
    ax.plot(x, alpha, ".-")
    _integer_ticks(ax, label)
    ax.set_xlabel(label)
    ax.set_ylabel(r"$\alpha$")
    ax.set_title(rf"fractal dimension, fit of F(s) over [{smin:g}, {smax:g}]" if title is None else title)
    return ax


def has_events(out) -> bool:
    """Whether any event counter of ``out`` is ever above zero (else there is no
    counters figure to draw: a continuum, or a scene with no rule on)."""
    return any(np.any(np.asarray(out.counters[name]) > 0) for name in COUNTERS)


def counters(out, ax=None, title=None):
    """The event counters so far (crushes, segregation and mixing swaps) against
    time or cycle, those that are not all zero, on a log axis (the counts of one rule
    can be a hundred times another's)."""
    fig, ax = _axes(ax)
    x, label = _record_axis(out)
    drawn = 0
    for k, name in enumerate(COUNTERS):
        y = np.asarray(out.counters[name], dtype=float)
        if np.any(y > 0):
            ax.plot(x, np.where(y > 0, y, np.nan), _STYLES[k % len(_STYLES)], label=name.replace("_", " "))
            drawn += 1
    if drawn:
        ax.set_yscale("log")
        ax.legend(loc="upper left")
    else:
        ax.text(0.5, 0.5, "no events", transform=ax.transAxes, ha="center")
    _integer_ticks(ax, label)
    ax.set_xlabel(label)
    ax.set_ylabel("events so far")
    ax.set_title("event counters" if title is None else title)
    return ax


def _image_of(s) -> np.ndarray:
    """``log10 s`` of a lattice ``(N_z, N_x)``, or of a channel's ``(N_c, N_z, N_x)``
    with its stations side by side, station 0 on the left: ``(N_z, N_c N_x)``."""
    s = np.asarray(s)
    if s.ndim == 3:
        s = np.concatenate(list(s), axis=1)
    return np.log10(s)


def lattice_image(s, ax=None, vmin=None, vmax=None, colorbar=True, title=None):
    """A lattice ``(N_z, N_x)`` as an image of ``log10 s``, row 0 at the bottom; a
    channel's ``(N_c, N_z, N_x)`` (a flow file's) with its stations side by side, down
    the slope to the right."""
    fig, ax = _axes(ax, figsize=(6, 3))
    nc = np.shape(s)[0] if np.ndim(s) == 3 else 0
    ls = _image_of(s)
    im = ax.imshow(ls, origin="lower", aspect="auto", cmap="magma", interpolation="nearest", vmin=vmin, vmax=vmax,
                   extent=(0, nc if nc else ls.shape[1], 0, 1))
    if colorbar:
        fig.colorbar(im, ax=ax, label=r"$\log_{10} s$")
    if nc:
        for c in range(1, nc):
            ax.axvline(c, color="w", lw=0.5)
    ax.set_xlabel("station (columns side by side, down the slope)" if nc else "x (column)")
    ax.set_ylabel("z / H")
    if title:
        ax.set_title(title)
    return im


def _snapshot_limits(out):
    lo, hi = math.inf, -math.inf
    for k in range(len(out.snapshot_time)):
        ls = _image_of(_snapshot_data(out, k))
        lo, hi = min(lo, float(ls.min())), max(hi, float(ls.max()))
    return lo, hi


def snapshots(out, path=None, columns=3):
    """Every snapshot as an image of ``log10 s`` on one colour scale; returns the
    figure (saved to ``path`` if given). Raises ``ValueError`` without snapshots."""
    n = len(out.snapshot_time)
    if n == 0:
        raise ValueError(f"{out.path} holds no snapshots ([output] snapshots in the scene takes them)")
    plt = _pyplot()
    cols = min(columns, n)
    rows = -(-n // cols)
    fig, axes = plt.subplots(rows, cols, figsize=(4 * cols, 2.6 * rows), squeeze=False, constrained_layout=True)
    lo, hi = _snapshot_limits(out)
    im = None
    for k, ax in enumerate(axes.flat):
        if k >= n:
            ax.set_visible(False)
            continue
        im = lattice_image(_snapshot_data(out, k), ax=ax, vmin=lo, vmax=hi, colorbar=False,
                           title=f"t = {out.snapshot_time[k]:g}")
    fig.colorbar(im, ax=axes, label=r"$\log_{10} s$")
    _fit_title(fig, _title(out))
    if path is not None:
        _durable.save_figure(fig, path, dpi=100)
    return fig


def animate(out, path, fps=4):
    """An animation of the snapshots: a GIF (through Pillow) if ``path`` ends in
    ``.gif``, an MP4 if it ends in ``.mp4`` (needs ffmpeg). Returns ``path``."""
    from matplotlib import animation

    n = len(out.snapshot_time)
    ext = os.path.splitext(os.fspath(path))[1].lower()
    _check_animation(out, ext.lstrip("."))
    writer = animation.PillowWriter(fps=fps) if ext == ".gif" else animation.FFMpegWriter(fps=fps)
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(6, 3), constrained_layout=True)
    lo, hi = _snapshot_limits(out)
    im = lattice_image(_snapshot_data(out, 0), ax=ax, vmin=lo, vmax=hi)
    title = ax.set_title("")

    def frame(k):
        im.set_data(_image_of(_snapshot_data(out, k)))
        title.set_text(f"{_name(out)}: t = {out.snapshot_time[k]:g}")
        return im, title

    anim = animation.FuncAnimation(fig, frame, frames=n, blit=False)
    try:
        with _durable.aside(path, keep_extension=True) as tmp:   # Pillow and ffmpeg choose the format by it
            anim.save(tmp, writer=writer)
    finally:
        plt.close(fig)
    return os.fspath(path)


def _check_animation(out, kind: str) -> None:
    from matplotlib import animation

    if kind not in ("gif", "mp4"):
        raise ValueError(f"an animation is a .gif or an .mp4 file (got .{kind})")
    if len(out.snapshot_time) == 0:
        raise ValueError(f"{out.path} holds no snapshots to animate ([output] snapshots in the scene takes them)")
    if kind == "mp4" and not animation.writers.is_available("ffmpeg"):
        raise ValueError("an MP4 animation needs ffmpeg, which is not installed (a GIF needs only Pillow: --animate gif)")


def overview(out, path, depths: Sequence[float] = DEPTHS):
    """The row-mean map beside the final gradings, in one PNG (what ``python -m
    grainca SCENE`` draws); for a flow file the mean size over (x, z) at the end, the
    basal row's gradings along the channel and the outflow's. Returns ``path``."""
    plt = _pyplot()
    if _stations(out):
        fig, (ax0, ax1, ax2) = plt.subplots(1, 3, figsize=(15, 4), constrained_layout=True)
        station_map(out, ax=ax0)
        station_gradings(out, ax=ax1)
        outflow_gradings(out, ax=ax2)
        _fit_title(fig, _title(out))
        _durable.save_figure(fig, path, dpi=110)
        return path
    fig, (ax0, ax1) = plt.subplots(1, 2, figsize=(10, 4), constrained_layout=True)
    row_mean_map(out, ax=ax0)
    gradings(out, depths, ax=ax1, title="final gradings (dotted: log-normal fits)")
    _fit_title(fig, _title(out))
    _durable.save_figure(fig, path, dpi=110)
    return path


def row_mean_and_gradings(t, z, mean_size, lattice, path, title=""):
    """sbar(z, t) as a colour map beside the final gradings at z = 0.9, 0.5, 0.1,
    from arrays (``mean_size`` is (len(t), len(z)), ``lattice`` the final
    (N_z, N_x) state). Writes a PNG to ``path`` and returns it."""
    from types import SimpleNamespace

    out = SimpleNamespace(time=np.asarray(t, dtype=float), cycle=np.asarray(t), z=np.asarray(z),
                          mean_size=np.asarray(mean_size), lattice=np.asarray(lattice), scene={})
    plt = _pyplot()
    fig, (ax0, ax1) = plt.subplots(1, 2, figsize=(10, 4), constrained_layout=True)
    row_mean_map(out, ax=ax0)
    gradings(out, DEPTHS, ax=ax1, title="final gradings (dotted: log-normal fits)")
    if title:
        _fit_title(fig, title)
    _durable.save_figure(fig, path, dpi=110)
    return path


# -- a flow file's figures ([flow], docs/flow.md) -----------------------------------

def _chosen_records(out, times=None, n=4) -> List[int]:
    """The records nearest each of ``times`` (model time), or ``n`` records evenly
    spread from the first to the last; each once, in time order."""
    t = np.asarray(out.time, dtype=float)
    if times is None:
        picks = np.round(np.linspace(0, t.size - 1, min(n, t.size))).astype(int)
    else:
        picks = [int(np.argmin(np.abs(t - float(x)))) for x in np.atleast_1d(times)]
    return sorted(set(int(k) for k in picks))


def _chosen_stations(nc: int, n=5) -> List[int]:
    """``n`` stations evenly spread from the first to the last (all of them if fewer)."""
    return sorted(set(np.round(np.linspace(0, nc - 1, min(n, nc))).astype(int).tolist()))


def _distance(out):
    """The stations' distances down the slope (the file's /station, in [units] H) and their label."""
    factor, unit = _scale(out, "H")
    return np.asarray(out.station, dtype=float) * factor, ("x / H" if unit is None else f"x ({unit})")


def _station_edges(out):
    """Cell edges of the (x, z) map: station c spans [c dx, (c + 1) dx], row i [i / N_z, (i + 1) / N_z]."""
    z_factor, _ = _scale(out, "H")
    dx = float(out.scene["flow"]["dx"]) * z_factor
    nz = np.shape(out.mean_size)[-1]
    return np.arange(_stations(out) + 1) * dx, np.arange(nz + 1) / nz * z_factor


def _need_stations(out, what):
    if not _stations(out):
        raise ValueError(f"{getattr(out, 'path', 'this file')}: {what} is drawn for a flow scene's file "
                         "([flow]); this one is a closed column")


def _sbar_label(out):
    unit = _scale(out, "size")[1]
    return r"$\bar s$" if unit is None else rf"$\bar s$ ({unit})"


def _sbar_norm(m):
    from matplotlib.colors import LogNorm, Normalize

    m = np.asarray(m, dtype=float)
    return LogNorm(vmin=np.nanmin(m), vmax=np.nanmax(m)) if _spans_decades(m) else \
        Normalize(vmin=np.nanmin(m), vmax=np.nanmax(m))


def station_map(out, record: int = -1, ax=None, colorbar=True, norm=None, title=None):
    """The row means of a flow file at one record over (x = distance down the slope,
    z / H) as a colour map (on a log scale where they span more than a decade). A
    channel of one-row stations (``N_z = 1``) has no height to map: its mean size is
    drawn against x; a channel of one station (``N_c = 1``) has no length: its profile
    ``sbar(z)`` is drawn. Returns the axes."""
    _need_stations(out, "the mean size over (x, z)")
    fig, ax = _axes(ax)
    m = np.asarray(out.mean_size, dtype=float)[record] * _scale(out, "size")[0]   # (station, z)
    t = float(np.asarray(out.time)[record]) * _scale(out, "time")[0]
    nc, nz = m.shape
    x, xlabel = _distance(out)
    if title is None:
        title = rf"$\bar s$ at t = {t:g}"
    if nz == 1 or nc == 1:
        if nz == 1:
            ax.plot(x, m[:, 0], ".-")
            ax.set_xlabel(xlabel)
            ax.set_ylabel(_sbar_label(out) + " of the one row")
        else:
            ax.plot(m[0], np.asarray(out.z) * _scale(out, "H")[0], ".-")
            ax.set_ylabel(_axis_label(out, "H", "z / H"))
            ax.set_xlabel(_sbar_label(out) + " (one station)")
        if _spans_decades(m):
            (ax.set_yscale if nz == 1 else ax.set_xscale)("log")
        ax.set_title(title)
        return ax
    xe, ze = _station_edges(out)
    mesh = ax.pcolormesh(xe, ze, m.T, shading="flat", cmap="viridis", norm=norm or _sbar_norm(m))
    if colorbar:
        fig.colorbar(mesh, ax=ax, label=_sbar_label(out))
    ax.set_xlabel(xlabel)
    ax.set_ylabel(_axis_label(out, "H", "z / H"))
    ax.set_title(title)
    return ax


def station_maps(out, times=None, path=None):
    """The mean size over (x, z) at the records nearest ``times`` (default: four from
    the first record to the last), on one colour scale; for one-row stations or one
    station, one panel with a line per record. Returns the figure (saved to ``path``)."""
    _need_stations(out, "the mean size over (x, z)")
    plt = _pyplot()
    records = _chosen_records(out, times)
    m = np.asarray(out.mean_size, dtype=float)
    nc, nz = m.shape[1:]
    if nz == 1 or nc == 1:
        fig, ax = plt.subplots(figsize=(6, 4), constrained_layout=True)
        for j, k in enumerate(records):
            station_map(out, record=k, ax=ax)
            ax.lines[-1].set(color=f"C{j}", linestyle=_STYLES[j % len(_STYLES)],
                             label=f"t = {float(out.time[k]) * _scale(out, 'time')[0]:g}")
        ax.legend(loc="best")
        ax.set_title(r"$\bar s$ " + ("along the channel" if nz == 1 else "of the one station"))
    else:
        cols = len(records)
        fig, axes = plt.subplots(1, cols, figsize=(3.6 * cols + 1, 3.4), squeeze=False, constrained_layout=True,
                                 sharey=True)
        norm = _sbar_norm(m[records] * _scale(out, "size")[0])
        for ax, k in zip(axes[0], records):
            station_map(out, record=k, ax=ax, colorbar=False, norm=norm)
        for ax in axes[0, 1:]:
            ax.set_ylabel("")
        fig.colorbar(axes[0, 0].collections[0], ax=axes, label=_sbar_label(out))
    _fit_title(fig, _title(out))
    if path is not None:
        _durable.save_figure(fig, path, dpi=100)
    return fig


def _draw_gradings(out, ax, curves, title):
    """Draws ``curves`` [(label, F at the bin edges, style kwargs)] against size on a
    log axis, over the sizes where they are neither 0 nor 1."""
    edges = np.asarray(out.size, dtype=float)
    factor, _ = _scale(out, "size")
    shown = _shown_edges(edges, np.array([F for _, F, _ in curves]))
    for label, F, style in curves:
        ax.semilogx(edges[shown] * factor, F[shown], label=label, **style)
    return _grading_axes(ax, title, _axis_label(out, "size", "s"))


def station_gradings(out, record: int = -1, stations=None, rows="base", ax=None, title=None):
    """The gradings ``F(s)`` at several stations of a flow file (default: up to five,
    the first to the last) at one record, from its grading record at the bin edges
    (exact, docs/output.md): of the basal row (``rows="base"``: where crushing makes the
    fines) or of the whole column (``rows="column"``); the inflow's grading dashed, as
    fed so far. Returns the axes."""
    _need_stations(out, "the gradings along the channel")
    if rows not in ("base", "column"):
        raise ValueError(f"rows is 'base' or 'column' (got {rows!r})")
    fig, ax = _axes(ax)
    g = np.asarray(out.grading)[record]                   # (station, z, size)
    picks = _chosen_stations(g.shape[0]) if stations is None else list(stations)
    x, _ = _distance(out)
    import matplotlib

    cmap = matplotlib.colormaps["viridis"]
    curves = []
    for j, c in enumerate(picks):
        counts = g[c, 0] if rows == "base" else g[c].sum(axis=0)
        F = np.cumsum(counts) / counts.sum()
        share = j / max(1, len(picks) - 1)
        unit = _scale(out, "H")[1]
        curves.append((f"x = {x[c]:.3g}" + (f" {unit}" if unit else ""), F, dict(color=cmap(0.9 * share))))
    fed = np.asarray(out.inflow_grading)[record]
    fed = fed[0] if rows == "base" else fed.sum(axis=0)
    if fed.sum() > 0:
        curves.append(("inflow", np.cumsum(fed) / fed.sum(), dict(color="k", linestyle="--", lw=1)))
    t = float(np.asarray(out.time)[record]) * _scale(out, "time")[0]
    what = "basal row" if rows == "base" and np.shape(g)[1] > 1 else "column" if rows == "column" else "row"
    return _draw_gradings(out, ax, curves, f"gradings of the {what} along the channel, t = {t:g}"
                          if title is None else title)


def outflow_gradings(out, times=None, ax=None, title=None):
    """The outflow's grading over time, what the channel deposits: ``F(s)`` of the cells
    that left the last station between successive chosen records (default: four
    intervals from the first record to the last), every row together, and of all that
    left by the last one (black, dashed). Returns the axes."""
    _need_stations(out, "the outflow's grading")
    fig, ax = _axes(ax)
    tally = np.asarray(out.outflow_grading).sum(axis=1)   # (time, size), cumulative
    records = _chosen_records(out, times, n=5)
    if records[0] != 0 and times is None:
        records = [0] + records
    factor = _scale(out, "time")[0]
    t = np.asarray(out.time, dtype=float) * factor
    import matplotlib

    cmap = matplotlib.colormaps["plasma"]
    curves = []
    spans = list(zip(records[:-1], records[1:]))
    for j, (a, b) in enumerate(spans):
        left = tally[b] - tally[a]
        if left.sum() > 0:
            curves.append((f"t in ({t[a]:g}, {t[b]:g}]", np.cumsum(left) / left.sum(),
                           dict(color=cmap(0.85 * j / max(1, len(spans) - 1)))))
    last = records[-1]
    if tally[last].sum() > 0 and len(curves) != 1:
        curves.append((f"all by t = {t[last]:g}", np.cumsum(tally[last]) / tally[last].sum(),
                       dict(color="k", linestyle="--", lw=1)))
    if title is None:
        title = "the outflow's grading (the deposit)"
    if not curves:
        ax.text(0.5, 0.5, "nothing has left the channel yet", transform=ax.transAxes, ha="center")
        ax.set_title(title)
        return ax
    return _draw_gradings(out, ax, curves, title)


# -- a sweep's index ---------------------------------------------------------------

def _text(v):
    return v.decode() if isinstance(v, bytes) else v


def sweep_grid(index, path=None):
    """One row-mean map per member of a sweep's index: a grid along the swept keys
    (rows the first key's values, columns the second's) for one or two keys in
    product mode, else one panel per member. A member that is not complete gets an
    empty panel with its error. Closed columns draw sbar(t, z); channels ([flow]
    scenes, docs/flow.md) their last record's sbar over (distance down the slope, z),
    or sbar against the distance for one-row stations. Returns the figure (saved to
    ``path`` if given)."""
    import h5py

    from .io import check_sweep_index

    plt = _pyplot()
    with _reading(check_sweep_index(index)) as f:
        text = np.vectorize(lambda v: v.decode() if isinstance(v, bytes) else str(v), otypes=[object])
        names, errors = text(f["name"][...]), text(f["error"][...])
        status = f["status"][...]
        dim_dsets = [f["name"].dims[k][0] for k in range(f["name"].ndim)]
        coords = [[v.decode() if isinstance(v, bytes) else v for v in d[...]] for d in dim_dsets]
        # The swept key: its attribute `key` ("segregation.k_s"; the dimension is
        # segregation_k_s), or, in an index of grainca <= 0.2.0, the dimension's name.
        dim_names = [str(_text(d.attrs["key"])) if "key" in d.attrs else os.path.basename(d.name) for d in dim_dsets]
        title = _text(f.attrs.get("title", b""))
        t_units = _text(f["time"].attrs.get("units", b"1")) if "time" in f else "1"
        z_units = _text(f["z"].attrs.get("units", b"1")) if "z" in f else "1"
        mode = f.attrs.get("mode")
        mode = mode.decode() if isinstance(mode, bytes) else mode
        mean = f["mean_size"][...] if "mean_size" in f else None
        final = f["final_mean_size"][...] if "final_mean_size" in f else None
        t = f["time"][...] if "time" in f and mean is not None else None
        z = f["z"][...] if "z" in f else None
        # A channel's index: a station dimension before z, each member's distances.
        distance = f["station_distance"][...] if "station_distance" in f and "z" in f else None
        keys = {}
        if mode == "zip":  # each swept key is a coordinate along `member`
            for name in f:
                d = f[name]
                if isinstance(d, h5py.Dataset) and "key" in d.attrs and name != "member":
                    keys[str(_text(d.attrs["key"]))] = [v.decode() if isinstance(v, bytes) else v for v in d[...]]
    shape = names.shape
    members = list(np.ndindex(*shape))
    grid = mode == "product" and len(shape) in (1, 2)
    if grid:
        rows, cols = (1, shape[0]) if len(shape) == 1 else shape
    else:
        cols = min(4, len(members))
        rows = -(-len(members) // cols)
    fig, axes = plt.subplots(rows, cols, figsize=(3.2 * cols, 2.6 * rows), squeeze=False, constrained_layout=True,
                             sharex=True, sharey=True)
    if distance is not None:
        # What each panel draws: the last record (time, station, z), or the final means.
        shown = mean[(Ellipsis, -1, slice(None), slice(None))] if mean is not None else final
        mean, final = None, shown
    finite = [v for v in (mean, final) if v is not None]
    lo = np.nanmin(finite[0]) if finite and np.isfinite(finite[0]).any() else None
    hi = np.nanmax(finite[0]) if finite and np.isfinite(finite[0]).any() else None
    from matplotlib.colors import LogNorm

    norm = LogNorm(vmin=lo, vmax=hi) if lo is not None and lo > 0 and hi > 10 * lo else None
    if norm is not None:
        lo = hi = None
    mesh = None
    for k, idx in enumerate(members):
        ax = axes[idx] if grid and len(shape) == 2 else axes[0, idx[0]] if grid else axes.flat[k]
        if mode == "zip":
            label = ", ".join(f"{key.split('.')[-1]} = {vals[idx[0]]}" for key, vals in keys.items())
        else:
            label = ", ".join(f"{dim_names[a].split('.')[-1]} = {coords[a][i]}" for a, i in enumerate(idx))
        ax.set_title(f"{names[idx]}: {label}", fontsize=8 if len(label) < 32 else 6)
        if not status[idx]:
            ax.text(0.5, 0.5, "not complete\n" + (errors[idx][:60] or ""), transform=ax.transAxes, ha="center",
                    va="center", fontsize=7, wrap=True)
            continue
        if distance is not None and len(z) == 1:
            ax.plot(distance[idx], final[idx][:, 0], marker="." if len(distance[idx]) < 30 else None)
            if norm is not None:
                ax.set_yscale("log")
        elif distance is not None:
            mesh = ax.pcolormesh(distance[idx], z, final[idx].T, shading="nearest", cmap="viridis", vmin=lo, vmax=hi,
                                 norm=norm)
        elif mean is not None:
            mesh = ax.pcolormesh(t, z, mean[idx].T, shading="nearest", cmap="viridis", vmin=lo, vmax=hi, norm=norm)
        elif final is not None:
            ax.plot(final[idx], z)
    for ax in axes[-1, :]:
        if distance is not None:
            ax.set_xlabel("x / H, down the slope" if z_units == "1" else f"x / H (H = {z_units}), down the slope")
        else:
            ax.set_xlabel(("t" if t_units == "1" else f"t (1 = {t_units})") if mean is not None else r"final $\bar s$")
    for ax in axes[:, 0]:
        if distance is not None and len(z) == 1:
            ax.set_ylabel(r"$\bar s$")
        else:
            ax.set_ylabel("z / H" if z_units == "1" else f"z / H (H = {z_units})")
    for ax in list(axes.flat)[len(members):]:
        ax.set_visible(False)
    if mesh is not None:
        fig.colorbar(mesh, ax=axes, label=r"$\bar s$")
    what = f": {title}" if title and title != "grainca sweep" else ""
    at = (f" at t = {t[-1]:g}" if t is not None else " at their ends") if distance is not None else ""
    _fit_title(fig, f"{os.path.basename(os.path.dirname(os.path.abspath(index)))}{what}: row means of "
                    f"{len(members)} members{at}")
    if path is not None:
        _durable.save_figure(fig, path, dpi=100)
    return fig


# -- every figure of a file ------------------------------------------------------

def plot(path, out_dir, depths: Sequence[float] = DEPTHS, animate_to: Optional[str] = None) -> List[str]:
    """Draws the standard figures of the grainca file ``path`` (see the module's
    docstring) as PNGs in ``out_dir`` (created), named after the file; with
    ``animate_to`` = ``"gif"`` or ``"mp4"`` also an animation of its snapshots.
    Returns the paths written. Raises ``ValueError`` if ``path`` is not a grainca
    file (or has nothing to animate)."""
    kind = kind_of(path)
    if animate_to not in (None, "gif", "mp4"):
        raise ValueError(f"an animation is gif or mp4 (got {animate_to!r})")
    if animate_to and kind != "output":
        raise ValueError(f"{path}: a {'sweep index' if kind == 'sweep' else 'single snapshot'} has no snapshots to "
                         f"animate (animate a run's file)")
    out = _open_output(path) if kind == "output" else None
    if animate_to:  # refused before anything is drawn
        _check_animation(out, animate_to)
    os.makedirs(out_dir, exist_ok=True)
    plt = _pyplot()
    written: List[str] = []

    def save(fig, name):   # aside, then renamed: a full disk leaves no truncated PNG (OSError names it)
        written.append(_durable.save_figure(fig, os.path.join(out_dir, name), dpi=100))

    base = os.path.basename(os.fspath(path).rstrip("/"))
    for ext in (".run", ".h5"):
        if base.endswith(ext):
            base = base[:-len(ext)]
    if kind == "sweep":
        save(sweep_grid(path), f"{base}_members.png")
        return written
    if kind == "snapshot":
        with _reading(path) as f:
            s = f["lattice"][...]
            t = float(f.attrs["time"])
            sc = _core.parse_stored_scene(_text(f.attrs["scene"]))
        fig, (ax0, ax1) = plt.subplots(1, 2, figsize=(11, 4), constrained_layout=True)
        lattice_image(s, ax=ax0, title=f"lattice at t = {t:g}")
        from types import SimpleNamespace

        channel = s.ndim == 3   # a flow run's: (station, z, x); the gradings of its last station
        gradings(SimpleNamespace(lattice=s[-1] if channel else s, scene=sc), depths, ax=ax1,
                 title=f"gradings{' at the last station' if channel else ''} at t = {t:g} (dotted: log-normal fits)")
        _fit_title(fig, f"{base}: snapshot of {sc.get('description') or 'a grainca run'}")
        save(fig, f"{base}.png")
        return written

    if _stations(out):
        _flow_figures(out, save, base)
    else:
        fig, ax = _axes(None, figsize=(6, 4))
        row_mean_map(out, ax=ax)
        _fit_title(fig, _title(out), fontsize=9)
        save(fig, f"{base}_row_mean.png")
        fig, ax = _axes(None, figsize=(6, 4))
        gradings(out, depths, ax=ax, title=f"gradings at t = {out.lattice_time:g} (dotted: log-normal fits)")
        _fit_title(fig, _title(out), fontsize=9)
        save(fig, f"{base}_gradings.png")
        if out.mean_size.shape[1] == 1:
            fig, ax = _axes(None, figsize=(6, 4))
            alpha_series(out, ax=ax)
            _fit_title(fig, _title(out), fontsize=9)
            save(fig, f"{base}_alpha.png")
    if has_events(out):  # a continuum has none, nor a scene with no rule on
        fig, ax = _axes(None, figsize=(6, 4))
        counters(out, ax=ax)
        _fit_title(fig, _title(out), fontsize=9)
        save(fig, f"{base}_counters.png")
    if len(out.snapshot_time):
        save(snapshots(out), f"{base}_snapshots.png")
    if animate_to:
        written.append(animate(out, os.path.join(out_dir, f"{base}.{animate_to}")))
    return written



def _flow_figures(out, save, base) -> None:
    """plot()'s own figures of a flow file (the counters and snapshots are every file's):
    the (x, z) maps at chosen times, the gradings along the channel (the basal row's and
    the column's; one panel for one-row stations) and the outflow's."""
    plt = _pyplot()
    save(station_maps(out), f"{base}_stations.png")
    one_row = np.shape(out.mean_size)[-1] == 1
    fig, axes = plt.subplots(1, 1 if one_row else 2, figsize=(6 if one_row else 11, 4), squeeze=False,
                             constrained_layout=True)
    station_gradings(out, ax=axes[0, 0], rows="base")
    if not one_row:
        station_gradings(out, ax=axes[0, 1], rows="column")
    _fit_title(fig, _title(out), fontsize=9)
    save(fig, f"{base}_gradings.png")
    fig, ax = _axes(None, figsize=(6, 4))
    outflow_gradings(out, ax=ax)
    _fit_title(fig, _title(out), fontsize=9)
    save(fig, f"{base}_outflow.png")
