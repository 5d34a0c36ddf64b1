"""python -m grainca plot and grainca.figures: the standard figures of every kind of
grainca file (finished, unfinished, a snapshot, a sweep's index), drawn from the
file's own data; an animation of the snapshots; anything else refused in one line."""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

import grainca
from grainca import analysis, figures
import _grainca_cli as cli
from _grainca_cli import HANG, ENV, one_error_line, run

h5py = pytest.importorskip("h5py")

FIXTURES = Path(__file__).resolve().parents[1] / "fixtures" / "v0.1.0"

SMALL = 'description = "plot test"\n' + cli.SMALL.replace("snapshots = [0.0, 1.0]", "snapshots = [0.0, 1.0, 2.0]")

# One row (N_z = 1), closed comminution: the alpha figure.
ONE_ROW = cli.ONE_ROW

SWEEP = '[sweep.vary]\n"segregation.k_s" = [0.1, 0.4]\n"mixing.D" = [0.001, 0.004, 0.01]\n' + SMALL.replace(
    'description = "plot test"\n', "")

PNG = b"\x89PNG\r\n\x1a\n"


def plot_cli(*args):
    """The command itself, as a user runs it."""
    return subprocess.run([sys.executable, "-m", "grainca", "plot", *map(str, args)], capture_output=True, text=True,
                          timeout=HANG, stdin=subprocess.DEVNULL, env=ENV)


@pytest.fixture
def plot(capsys):
    """python -m grainca plot ARGS in this process (no new interpreter, no new
    matplotlib import each time): (exit code, stdout, stderr)."""
    from grainca.__main__ import main

    def call(*args):
        try:
            code = main(["plot", *map(str, args)])
        except SystemExit as e:   # argparse's errors
            code = e.code
        out = capsys.readouterr()
        return SimpleNamespace(returncode=code, stdout=out.out, stderr=out.err)

    return call


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    d = tmp_path_factory.mktemp("plot")
    for name, text in (("small", SMALL), ("one_row", ONE_ROW)):
        (d / f"{name}.toml").write_text(text)
        r = run("run", d / f"{name}.toml", "-o", d / f"{name}.h5", "--threads", 1)
        assert r.returncode == 0, r.stderr
    (d / "sweep.toml").write_text(SWEEP)
    r = run("sweep", d / "sweep.toml", "-o", d / "sweep", "-q")
    assert r.returncode == 0, r.stderr
    return d


def test_a_finished_file_gets_every_figure(files, tmp_path):
    r = plot_cli(files / "small.h5", "-o", tmp_path)
    assert r.returncode == 0, r.stderr
    want = ["small_counters.png", "small_gradings.png", "small_row_mean.png", "small_snapshots.png"]
    assert sorted(p.name for p in tmp_path.iterdir()) == want   # no alpha: N_z = 10
    for name in want:
        assert (tmp_path / name).read_bytes()[:8] == PNG
        assert f"wrote {tmp_path / name}" in r.stdout


def test_the_figures_draw_the_files_data(files):
    out = grainca.open(files / "small.h5")
    ax = figures.row_mean_map(out)
    np.testing.assert_array_equal(ax.collections[0].get_array().reshape(len(out.z), len(out.time)), out.mean_size.T)
    ax = figures.gradings(out, depths=(0.05, 0.95))
    sizes = ax.lines[0].get_xdata()
    for line, row in zip([ax.lines[0], ax.lines[2]], (0, 9)):   # each grading, then its log-normal fit
        np.testing.assert_array_equal(line.get_ydata(), analysis.grading(out.lattice[row], sizes))
    fit = analysis.lognormal_fit(out.lattice[0])
    np.testing.assert_allclose(ax.lines[1].get_ydata(), fit.cdf(sizes))
    ax = figures.counters(out)
    assert [ln.get_label() for ln in ax.lines] == ["crushes", "segregation swaps", "mixing swaps"]
    c = out.counters["crushes"].astype(float)
    np.testing.assert_array_equal(ax.lines[0].get_ydata(), np.where(c > 0, c, np.nan))   # a log axis: no zeros
    fig = figures.snapshots(out)
    images = [a.images[0] for a in fig.axes if a.images]
    assert len(images) == 3
    np.testing.assert_array_equal(images[1].get_array(), np.log10(out.snapshot(1)))
    with pytest.raises(ValueError, match="depths must lie in"):
        figures.gradings(out, depths=(1.5,))


def test_alpha_against_time_for_one_row(files, tmp_path, plot):
    r = plot(files / "one_row.h5", "-o", tmp_path)
    assert r.returncode == 0, r.stderr
    assert (tmp_path / "one_row_alpha.png").read_bytes()[:8] == PNG
    out = grainca.open(files / "one_row.h5")
    ax = figures.alpha_series(out)
    alpha = ax.lines[0].get_ydata()
    assert len(alpha) == len(out.time) and np.all(np.isfinite(alpha[1:]))
    # The file's F at its bin edges 10^(-4 + k/8) is the grading of the final lattice
    # at those sizes, so the last point is analysis.fractal_dimension's fit on the
    # same 25 sizes (up to the rounding of the edges).
    assert alpha[-1] == pytest.approx(analysis.fractal_dimension(out.lattice, 1e-4, 1e-1, 25).alpha, rel=1e-9)
    with pytest.raises(ValueError, match="N_z = 1"):
        figures.alpha_series(grainca.open(files / "small.h5"))


def test_an_unfinished_run_and_a_snapshot_file(tmp_path, plot):
    shutil.copytree(FIXTURES / "interrupted.h5.run", tmp_path / "old.h5.run", copy_function=shutil.copyfile)
    for target in ("old.h5", "old.h5.run"):
        r = plot(tmp_path / target, "-o", tmp_path / target.replace(".", "_"))
        assert r.returncode == 0, r.stderr
        assert sorted(p.name for p in (tmp_path / target.replace(".", "_")).iterdir()) == [
            "old_counters.png", "old_gradings.png", "old_row_mean.png", "old_snapshots.png"]
    out = grainca.open(tmp_path / "old.h5")
    assert out.status == "checkpoint"
    fig = figures.snapshots(out)   # the snapshot taken so far, from the run directory (not NaN)
    data = [a.images[0].get_array() for a in fig.axes if a.images]
    assert len(data) == 1 and np.all(np.isfinite(data[0]))
    r = plot(tmp_path / "old.h5.run" / "snapshot_000000.h5", "-o", tmp_path / "snap")
    assert r.returncode == 0, r.stderr
    assert (tmp_path / "snap" / "snapshot_000000.png").read_bytes()[:8] == PNG


def test_a_sweep_index_gets_one_panel_per_member_on_the_grid(files, tmp_path, plot):
    r = plot(files / "sweep" / "index.h5", "-o", tmp_path)
    assert r.returncode == 0, r.stderr
    assert (tmp_path / "index_members.png").read_bytes()[:8] == PNG
    fig = figures.sweep_grid(files / "sweep" / "index.h5")
    panels = [a for a in fig.axes if a.collections and a.get_title().startswith("m0")]
    assert len(panels) == 6
    # Rows along mixing.D (the first key), columns along segregation.k_s.
    titles = [a.get_title() for a in panels]
    assert titles[0] == "m0000: D = 0.001, k_s = 0.1" and titles[5] == "m0005: D = 0.01, k_s = 0.4"
    with h5py.File(files / "sweep" / "index.h5", "r") as f:
        np.testing.assert_array_equal(panels[4].collections[0].get_array().reshape(10, -1), f["mean_size"][2, 0].T)


def test_animate_writes_a_gif_of_the_snapshots(files, tmp_path, plot):
    from PIL import Image, ImageSequence

    r = plot(files / "small.h5", "-o", tmp_path, "--animate")
    assert r.returncode == 0, r.stderr
    gif = tmp_path / "small.gif"
    assert gif.read_bytes()[:6] == b"GIF89a"
    with Image.open(gif) as im:
        assert sum(1 for _ in ImageSequence.Iterator(im)) == 3
    if shutil.which("ffmpeg") is None:
        r = plot(files / "small.h5", "-o", tmp_path, "--animate", "mp4")
        assert r.returncode == 2 and "ffmpeg" in one_error_line(r.stderr)
    r = plot(files / "one_row.h5", "-o", tmp_path, "--animate")
    assert r.returncode == 2 and "no snapshots" in one_error_line(r.stderr)


def test_what_is_not_a_grainca_file_is_refused_in_one_line(tmp_path, plot):
    (tmp_path / "notes.txt").write_text("not hdf5")
    with h5py.File(tmp_path / "other.h5", "w") as f:
        f["x"] = np.arange(3)
    cases = [(tmp_path / "notes.txt", "not an HDF5 file"), (tmp_path / "other.h5", "not one written by grainca"),
             (tmp_path / "missing.h5", "no grainca file"), (tmp_path, "a directory, not a grainca file")]
    for path, message in cases:
        r = plot(path, "-o", tmp_path / "figs")
        assert r.returncode == 2 and message in one_error_line(r.stderr), (path, r.stderr)
    assert not (tmp_path / "figs").exists()
    r = plot_cli(tmp_path / "notes.txt")   # the command itself: exit code 2, one line
    assert r.returncode == 2 and "not an HDF5 file" in one_error_line(r.stderr)
    r = plot(tmp_path / "other.h5", "--depths", "0.5,2")
    assert r.returncode == 2 and "depths" in one_error_line(r.stderr)
