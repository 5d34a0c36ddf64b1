"""Every standard figure of every kind of grainca file: one row, many rows, cycles, an
unfinished run, a continuum solution, a snapshot file, a sweep's index and flow scenes
(a channel, one-row stations, one station). Each figure
`python -m grainca plot` writes is checked as a reader sees it: every panel holds drawn
data (non-background pixels inside its axes), every title lies inside the figure (its
extent from matplotlib's renderer), no row is drawn twice, and whole-number axes (cycles)
have whole-number ticks."""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import grainca
from grainca import figures
import _grainca_cli as cli
from _grainca_cli import ENV, run

pytest.importorskip("h5py")
matplotlib = pytest.importorskip("matplotlib")

FIXTURES = Path(__file__).resolve().parents[1] / "fixtures" / "v0.1.0"

# A description long enough that a title with it (and an unfinished run's status) is
# wider than a 6-inch figure at 9 points.
LONG_DESCRIPTION = "a deliberately long description of a quick look at crushing, sorting and stirring"

MANY_ROWS = f'description = "{LONG_DESCRIPTION}"\n' + cli.SMALL
ONE_ROW = cli.ONE_ROW
CYCLES = """
[lattice]
nz = 1
nx = 2000
seed = 4
[time]
dt = 0.1
[initial]
kind = "powerlaw"
alpha = -2
[comminution]
beta = 0.3
[cycles]
count = 4
"""
# The continuum can solve this one (row-mean segregation, mixing, no crushing).
CONTINUUM = """
description = "continuum of a bidisperse mixture"
[lattice]
nz = 20
nx = 200
seed = 1
[time]
dt = 0.01
end = 0.5
[initial]
kind = "bidisperse"
[segregation]
k_s = 1.0
[mixing]
D = 0.01
"""
# A flow scene ([flow], docs/flow.md) with crushing, its one-row stations (N_z = 1) and
# its one-station channel (N_c = 1): the figures of a channel, and those with no height
# or no length to map.
FLOW = cli.FLOW.replace("[segregation]", "[comminution]\nk_b = 2\nbeta = 0.3\n[segregation]")
FLOW_ONE_ROW = FLOW.replace("nz = 6", "nz = 1").replace("stations = 3", "stations = 5")
FLOW_ONE_STATION = FLOW.replace("stations = 3", "stations = 1")
SWEEP = '[sweep.vary]\n"segregation.k_s" = [0.1, 0.4]\n"mixing.D" = [0.001, 0.01]\n' + cli.SMALL


@pytest.fixture(scope="module")
def kinds(tmp_path_factory):
    """One file of each kind, by name: the path `python -m grainca plot` is given."""
    d = tmp_path_factory.mktemp("kinds")
    paths = {}
    for name, text in (("many_rows", MANY_ROWS), ("one_row", ONE_ROW), ("cycles", CYCLES), ("flow", FLOW),
                       ("flow_one_row", FLOW_ONE_ROW), ("flow_one_station", FLOW_ONE_STATION)):
        (d / f"{name}.toml").write_text(text)
        r = run("run", d / f"{name}.toml", "-o", d / f"{name}.h5", "--threads", 1)
        assert r.returncode == 0, r.stderr
        paths[name] = d / f"{name}.h5"
    shutil.copytree(FIXTURES / "interrupted.h5.run", d / "unfinished.h5.run")
    paths["unfinished"] = d / "unfinished.h5"
    paths["snapshot"] = d / "unfinished.h5.run" / "snapshot_000000.h5"
    (d / "continuum.toml").write_text(CONTINUUM)
    r = subprocess.run([sys.executable, "-m", "grainca", d / "continuum.toml", "--model", "continuum", "-o", d / "c"],
                       capture_output=True, text=True, timeout=600, env=ENV, stdin=subprocess.DEVNULL)
    assert r.returncode == 0, r.stderr
    paths["continuum"] = d / "c" / "continuum.h5"
    (d / "sweep.toml").write_text(SWEEP)
    r = run("sweep", d / "sweep.toml", "-o", d / "sweep", "-q")
    assert r.returncode == 0, r.stderr
    paths["sweep index"] = d / "sweep" / "index.h5"
    return paths


@pytest.fixture
def saved(monkeypatch):
    """Every figure saved meanwhile, with the path it was saved to (before it is closed)."""
    from matplotlib.figure import Figure

    got = []
    original = Figure.savefig

    def savefig(self, path, *a, **kw):
        original(self, path, *a, **kw)
        got.append((Path(path), check_figure(self, Path(path))))   # before it is closed: the renderer is its own

    monkeypatch.setattr(Figure, "savefig", savefig)
    return got


def data_axes(fig):
    """The panels that show data: visible axes that are not colour bars."""
    return [ax for ax in fig.axes if ax.get_visible() and ax.get_label() != "<colorbar>"]


def inked_fraction(png, box, scale):
    """The fraction of pixels inside `box` (display units, shrunk past the spines) that
    are not the background."""
    h = png.shape[0]
    x0, x1 = int(box.x0 * scale) + 4, int(box.x1 * scale) - 4
    y0, y1 = h - int(box.y1 * scale) + 4, h - int(box.y0 * scale) - 4
    inside = png[y0:y1, x0:x1, :3]
    return float(np.mean(np.any(inside < 0.97, axis=2))) if inside.size else 0.0


def check_figure(fig, path):
    from matplotlib.image import imread

    png = imread(path)
    renderer = fig.canvas.get_renderer()
    scale = png.shape[1] / fig.bbox.width
    problems = []
    texts = [t for t in [fig._suptitle] if t is not None and t.get_text()]
    texts += [ax.title for ax in data_axes(fig) if ax.title.get_text()]
    for t in texts:
        e = t.get_window_extent(renderer)
        if e.x0 < -0.5 or e.x1 > fig.bbox.width + 0.5 or e.y1 > fig.bbox.height + 0.5:
            problems.append(f"title {t.get_text()!r} runs outside the figure ({e.x0:.0f}..{e.x1:.0f} of "
                            f"{fig.bbox.width:.0f})")
    for ax in data_axes(fig):
        empty_panel = any(t.get_text().startswith("not complete") for t in ax.texts)
        ink = inked_fraction(png, ax.get_window_extent(renderer), scale)
        if not empty_panel and ink < 0.002:
            problems.append(f"panel {ax.get_title()!r} is empty ({ink:.2%} of its pixels drawn)")
        legend = ax.get_legend()
        if legend is not None:
            labels = [t.get_text() for t in legend.get_texts()]
            if len(set(labels)) != len(labels):
                problems.append(f"panel {ax.get_title()!r} draws one thing twice: legend {labels}")
        if ax.get_xlabel() in ("cycle", "record"):
            lo, hi = ax.get_xlim()
            ticks = [x for x in ax.get_xticks() if lo <= x <= hi]
            if any(x != round(x) for x in ticks):
                problems.append(f"panel {ax.get_title()!r}: {ax.get_xlabel()} ticks at {ticks}")
    return problems


EXPECTED = {
    "many_rows": ["counters", "gradings", "row_mean", "snapshots"],
    "one_row": ["alpha", "counters", "gradings", "row_mean"],
    "cycles": ["alpha", "counters", "gradings", "row_mean"],
    "unfinished": ["counters", "gradings", "row_mean", "snapshots"],
    "continuum": ["gradings", "row_mean"],     # no events in a continuum: no counters figure
    "flow": ["counters", "gradings", "outflow", "snapshots", "stations"],
    "flow_one_row": ["counters", "gradings", "outflow", "snapshots", "stations"],
    "flow_one_station": ["counters", "gradings", "outflow", "snapshots", "stations"],
    "snapshot": [""],
    "sweep index": ["members"],
}


@pytest.mark.parametrize("kind", list(EXPECTED))
def test_every_figure_of_every_kind_is_drawn_and_titled_in_full(kinds, kind, tmp_path, saved):
    written = figures.plot(kinds[kind], tmp_path)
    base = Path(kinds[kind]).stem
    assert sorted(Path(w).stem[len(base) + 1:] for w in written) == EXPECTED[kind]
    assert len(saved) == len(written)
    problems = {str(p.name): found for p, found in saved}
    assert not any(problems.values()), problems


def test_one_row_is_drawn_against_time_and_once(kinds):
    out = grainca.open(kinds["one_row"])
    ax = figures.row_mean_map(out)
    np.testing.assert_array_equal(ax.lines[0].get_ydata(), out.mean_size[:, 0])
    ax = figures.gradings(out)
    assert [t.get_text() for t in ax.get_legend().get_texts()] == ["z = 0.5"]


def test_log_scales_where_the_values_span_decades(kinds):
    out = grainca.open(kinds["many_rows"])
    ax = figures.counters(out)
    assert ax.get_yscale() == "log"
    m = out.mean_size
    ax = figures.row_mean_map(out)
    from matplotlib.colors import LogNorm

    assert isinstance(ax.collections[0].norm, LogNorm) == (m.max() > 10 * m.min())
    # The size axis starts where F reaches 0.001 in the rows drawn, not at the smallest cell.
    ax = figures.gradings(out)
    rows = figures._rows_at(figures.DEPTHS, out.lattice.shape[0])
    assert ax.get_xlim()[0] == pytest.approx(np.quantile(out.lattice[rows], 1e-3))


def test_a_continuum_file_is_titled_and_drawn_as_one(kinds):
    out = grainca.open(kinds["continuum"])
    assert out.model == "continuum" and out.form == "ca"
    assert "continuum, form ca, 20 rows" in figures._title(out)
    ax = figures.gradings(out)
    assert "log-normal" not in ax.get_title()
    lo, hi = ax.get_xlim()
    assert hi / lo < 1e4      # the bins holding the mixture, not the twelve decades of the file's bins


def test_continuum_forms_write_files_of_their_own(kinds, tmp_path):
    scene = kinds["continuum"].parent.parent / "continuum.toml"
    for form in ("ca", "paper"):
        r = subprocess.run([sys.executable, "-m", "grainca", scene, "--model", "continuum", "--form", form, "-o",
                            tmp_path], capture_output=True, text=True, timeout=600, env=ENV, stdin=subprocess.DEVNULL)
        assert r.returncode == 0, r.stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == ["continuum.h5", "continuum.png", "continuum_paper.h5",
                                                          "continuum_paper.png"]
    assert grainca.open(tmp_path / "continuum_paper.h5").form == "paper"


def test_grainca_info_describes_a_continuum_file(kinds):
    r = run("info", kinds["continuum"])
    assert r.returncode == 0, r.stderr
    assert "model: continuum" in r.stdout and "scene:\n" in r.stdout
    r = run("resume", kinds["continuum"], "--end", "1")
    assert r.returncode == 2 and "a continuum solution" in cli.one_error_line(r.stderr)


def test_units_label_the_axes(tmp_path):
    (tmp_path / "u.toml").write_text(cli.SMALL + '[units]\nH = "0.2 m"\ntime = "10 s"\nsize = "5 mm"\n')
    r = run("run", tmp_path / "u.toml", "-o", tmp_path / "u.h5")
    assert r.returncode == 0, r.stderr
    out = grainca.open(tmp_path / "u.h5")
    ax = figures.row_mean_map(out)
    assert (ax.get_xlabel(), ax.get_ylabel()) == ("t (s)", "z (m)")
    np.testing.assert_allclose(ax.get_xlim()[1], out.time[-1] * 10, rtol=0.1)
    assert figures.gradings(out).get_xlabel() == "s (mm)"


def test_a_continuum_of_two_sizes_is_drawn_as_steps_at_its_sizes(kinds):
    # The continuum of a bidisperse scene without comminution holds two exact sizes: F is 0 below the
    # small, the row's small fraction from the small to below the large, and 1 from the large up (it was
    # drawn as slopes through the record's bin edges). Each line's steps are at the two sizes and its
    # middle level is the record's F at the bin edge just above the small size.
    out = grainca.open(kinds["continuum"])
    small, large = out.scene["initial"]["small"], out.scene["initial"]["large"]
    ax = figures.gradings(out)
    F = out.cdf()[-1]
    edges = np.asarray(out.size)
    above_small = np.searchsorted(edges, small)
    rows = figures._rows_at(figures.DEPTHS, F.shape[0])
    assert len(ax.lines) == len(rows)
    for line, i in zip(ax.lines, rows):
        assert line.get_drawstyle() == "steps-post"
        x, y = np.asarray(line.get_xdata()), np.asarray(line.get_ydata())
        np.testing.assert_array_equal(x[1:3], [small, large])
        np.testing.assert_array_equal(y, [0.0, F[i, above_small], 1.0, 1.0])
        assert 0 < F[i, above_small] < 1


def test_a_continuum_with_comminution_is_drawn_through_its_record():
    # A log grid of classes (comminution) has no steps to draw: the line goes through the record.
    from grainca.continuum.classes import point_sizes

    sc = {"lattice": {"nz": 4, "nx": 100}, "time": {"dt": 0.01, "end": 0.1}, "initial": {"kind": "bidisperse"}}
    assert point_sizes(grainca.scene.validate_scene(sc), comminution=True) is None
    np.testing.assert_array_equal(point_sizes(grainca.scene.validate_scene(sc), comminution=False), [0.5, 1.0])
