"""A flow scene ([flow], docs/flow.md) from Python and from the executable: grainca.open
reads its station axis, its outflow and inflow tallies, and checks them (volume balances
bin by bin without comminution); a damaged flow file is one line naming it and the
problem; `grainca run`, `info`, `check`, a run stopped by SIGINT and resumed to the same
bits; a bad [flow] table is exit 2, one line naming the key, and no file; `python -m
grainca` runs a flow scene and draws it."""

from __future__ import annotations

import shutil
import signal
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import grainca
from _grainca_cli import FLOW, HANG, ENV, one_error_line, run, running, wait_event

h5py = pytest.importorskip("h5py")

# The same with crushing at the base: the balance no longer holds (sizes change), the
# tallies' counts still do.
CRUSHING = FLOW.replace("[segregation]", "[comminution]\nk_b = 2\nbeta = 0.3\n[segregation]")

NC, NZ, NX, NT = 3, 6, 24, 13   # a record every 5 steps, 0 to 60


def python(*args, timeout=HANG):
    return subprocess.run([sys.executable, *map(str, args)], capture_output=True, text=True, timeout=timeout,
                          stdin=subprocess.DEVNULL, env=ENV)


def run_scene(tmp: Path, text: str, name="flow", *extra) -> Path:
    (tmp / f"{name}.toml").write_text(text)
    out = tmp / f"{name}.h5"
    r = run("run", tmp / f"{name}.toml", "-o", out, "--threads", 1, *extra)
    assert r.returncode == 0, r.stderr
    return out


@pytest.fixture(scope="module")
def flow(tmp_path_factory) -> Path:
    """FLOW run by the executable, uninterrupted, on one thread."""
    return run_scene(tmp_path_factory.mktemp("flow"), FLOW)


# -- grainca.open ------------------------------------------------------------------

def test_open_gives_every_array_of_a_flow_file_its_station_axis(flow):
    out = grainca.open(flow)
    nb = len(out.size)
    assert out.stations == NC
    assert out.station.tolist() == [0.125, 0.375, 0.625]   # (c + 1/2) dx down the slope
    assert out.mean_size.shape == (NT, NC, NZ)
    assert out.grading.shape == (NT, NC, NZ, nb)
    assert out.outflow_grading.shape == out.inflow_grading.shape == (NT, NZ, nb)
    assert out.lattice_outflow_grading.shape == out.lattice_inflow_grading.shape == (NZ, nb)
    assert out.lattice.shape == (NC, NZ, NX)
    assert out.snapshot(1).shape == (NC, NZ, NX)
    assert out.snapshots.shape == (2, NC, NZ, NX)
    assert out.cdf().shape == (NT, NC, NZ, nb)
    # Each station's grading counts the N_x cells of every row, at every record.
    assert (out.grading.sum(axis=-1) == NX).all()
    assert np.allclose(out.cdf()[..., -1], 1.0)
    # The file ends on its lattice: the last record is every station's row means of it.
    assert np.allclose(out.mean_size[-1], out.lattice.mean(axis=-1), rtol=1e-14, atol=0)
    # The station axis is that of the file (as xarray reads it too).
    xr = pytest.importorskip("xarray")
    pytest.importorskip("h5netcdf")
    ds = out.to_xarray()
    assert ds["mean_size"].dims == ("time", "station", "z")
    assert ds["grading"].dims == ("time", "station", "z", "size")
    assert ds["outflow_grading"].dims == ("time", "z", "size")
    assert isinstance(ds, xr.Dataset) and np.array_equal(ds["station"].values, out.station)
    # The summaries say it is a channel.
    assert "3 stations of 6 x 24 cells" in repr(out)
    assert "3 stations of" in out._repr_html_()


def test_volume_balances_bin_by_bin_without_comminution(flow):
    """Cells of every bin in the stations plus the outflow are the initial cells plus
    the inflow, at every record, exactly (docs/flow.md, "Output")."""
    out = grainca.open(flow)
    in_stations = out.grading.sum(axis=(1, 2))            # (time, size)
    initial = in_stations[0]
    outflow = out.outflow_grading.sum(axis=1)            # (time, size), cumulative
    inflow = out.inflow_grading.sum(axis=1)
    assert (in_stations + outflow == initial + inflow).all()
    # Something moved, and the inflow's two sizes are in it: the balance is not 0 = 0.
    assert outflow[-1].sum() > 0 and inflow[-1].sum() == outflow[-1].sum()
    assert np.count_nonzero(inflow[-1]) == 2
    assert (np.diff(out.outflow_grading, axis=0) >= 0).all()
    # The deposit's grading: a CDF over the size bins at every record where some has left.
    F = out.outflow_cdf()
    assert F.shape == (NT, len(out.size))
    some = outflow.sum(axis=1) > 0
    assert np.isnan(F[~some]).all() and np.allclose(F[some, -1], 1.0)


def test_open_with_comminution_keeps_the_tallies_counts(tmp_path):
    out = grainca.open(run_scene(tmp_path, CRUSHING))
    assert out.crushes > 0
    # The inflow equals the outflow row by row (the same C_i(n) crosses every boundary).
    assert (out.inflow_grading.sum(axis=-1) == out.outflow_grading.sum(axis=-1)).all()
    assert (out.grading.sum(axis=-1) == NX).all()


def test_a_file_without_flow_reads_as_before(tmp_path):
    closed = FLOW.split("[flow]")[0] + "[output]\nevery = 0.05\n"
    out = grainca.open(run_scene(tmp_path, closed, "closed"))
    assert out.stations == 0 and out.station is None and out.outflow_grading is None
    assert out.mean_size.shape == (NT, NZ) and out.lattice.shape == (NZ, NX)
    with h5py.File(tmp_path / "closed.h5", "r") as f:
        assert "station" not in f and "outflow_grading" not in f and "stations" not in f.attrs
    with pytest.raises(ValueError, match="closed column"):
        out.outflow_cdf()


def test_an_unfinished_flow_run_reads_from_its_checkpoint(tmp_path):
    (tmp_path / "flow.toml").write_text(FLOW)
    out = tmp_path / "flow.h5"
    with running("run", tmp_path / "flow.toml", "-o", out, "--threads", 1, hold_at=25, json=True) as p:
        wait_event(p, "hold")
        p.send_signal(signal.SIGINT)
        assert p.wait(timeout=HANG) == 3
    o = grainca.open(out)
    assert o.status == "checkpoint" and o.steps == 25
    assert o.lattice.shape == (NC, NZ, NX)
    assert o.lattice_outflow_grading.sum() >= o.outflow_grading[-1].sum() > 0
    # Its figures: the snapshot taken so far is read from the run directory (all stations).
    figures = _figures()
    assert [Path(w).name for w in figures.plot(out, tmp_path / "figs")] == [
        "flow_stations.png", "flow_gradings.png", "flow_outflow.png", "flow_counters.png", "flow_snapshots.png"]
    fig = figures.snapshots(o)
    images = [a.images[0].get_array() for a in fig.axes if a.images]
    assert len(images) == 1 and images[0].shape == (NZ, NC * NX) and np.all(np.isfinite(images[0]))
    snap = tmp_path / "flow.h5.run" / "snapshot_000000.h5"
    assert [Path(w).name for w in figures.plot(snap, tmp_path / "snap")] == ["snapshot_000000.png"]


# -- damaged and edited flow files -------------------------------------------------

def _edited(flow: Path, tmp: Path, edit) -> Path:
    p = tmp / "edited.h5"
    shutil.copyfile(flow, p)
    with h5py.File(p, "r+") as f:
        edit(f)
        # An edit made with care: the strings' checksum made to match again (deleting a
        # dataset deletes its string attributes), so that what is tested is the check of
        # the flow data, not the checksum (tested in test_reliability.py).
        f.attrs.modify("strings_crc32", np.uint32(grainca.io.strings_crc32(f)))
    return p


def _move_one_cell(f):
    """One cell of station 1, row 0, record 2 moved to another size bin: every row still
    counts N_x cells, but volume no longer balances."""
    g = f["grading"][...]
    b = int(np.flatnonzero(g[2, 1, 0])[0])
    g[2, 1, 0, b] -= 1
    g[2, 1, 0, (b + 1) % g.shape[-1]] += 1
    f["grading"][...] = g


def _outflow_plus_one(f):
    g = f["outflow_grading"][...]
    g[-1, 0, 0] += 1
    f["outflow_grading"][...] = g


@pytest.mark.parametrize("edit, words", [
    (lambda f: f.attrs.modify("stations", np.int64(2)), "attribute stations does not match"),
    (lambda f: f.__delitem__("outflow_grading"), "dataset /outflow_grading is missing"),
    (lambda f: f.__delitem__("lattice_inflow_grading"), "dataset /lattice_inflow_grading is missing"),
    (_move_one_cell, "volume does not balance in size bin"),
    (_outflow_plus_one, "/outflow_grading of record 12 does not count the cells the flow moves"),
    (lambda f: f["station"].__setitem__(0, 0.0), "/station is not the stations' distances"),
])
def test_a_damaged_flow_file_is_one_line_naming_it(flow, tmp_path, edit, words):
    p = _edited(flow, tmp_path, edit)
    with pytest.raises(ValueError) as e:
        grainca.open(p)
    msg = str(e.value)
    assert msg.startswith(f"{p}: ") and "\n" not in msg and words in msg, msg
    # The Python front end says it in one line too, exit 2 (bad input).
    r = python("-m", "grainca", "plot", p, "-o", tmp_path / "figs")
    assert r.returncode == 2 and words in one_error_line(r.stderr), r.stderr


def test_a_truncated_flow_file_is_one_line_naming_it(flow, tmp_path):
    p = tmp_path / "cut.h5"
    p.write_bytes(flow.read_bytes()[: flow.stat().st_size // 2])
    with pytest.raises(ValueError) as e:
        grainca.open(p)
    assert str(e.value).startswith(f"{p}: ") and "\n" not in str(e.value)


def test_a_station_axis_in_a_closed_columns_file_is_refused(tmp_path):
    closed = FLOW.split("[flow]")[0] + "[output]\nevery = 0.05\n"
    src = run_scene(tmp_path, closed, "closed")
    p = _edited(src, tmp_path, lambda f: f.create_dataset("station", data=[0.5]))
    with pytest.raises(ValueError, match="a /station dimension in a file whose scene has no"):
        grainca.open(p)



# -- the executable --------------------------------------------------------------------

def _same_run(a: Path, b: Path) -> None:
    """Two finished flow files hold the same bits: every dataset and attribute, and the
    files themselves (the same write sequence, no timestamps)."""
    with h5py.File(a, "r") as f, h5py.File(b, "r") as g:
        assert sorted(f) == sorted(g) and sorted(f.attrs) == sorted(g.attrs)
        for k in f:
            x, y = f[k][...], g[k][...]
            assert x.dtype == y.dtype and x.shape == y.shape and x.tobytes() == y.tobytes(), k
        for k in f.attrs:
            assert np.array_equal(f.attrs[k], g.attrs[k]), k
    assert a.read_bytes() == b.read_bytes()


def test_run_info_and_check_of_a_flow_scene(flow):
    r = run("check", flow.with_suffix(".toml"))
    assert r.returncode == 0 and r.stderr == "", r.stderr
    r = run("info", flow)
    assert r.returncode == 0, r.stderr
    assert "3 stations" in r.stdout, r.stdout
    assert "advected" in r.stdout or "cells advected" in r.stdout, r.stdout


def test_a_flow_run_stopped_by_sigint_resumes_to_the_uninterrupted_bits(flow, tmp_path):
    (tmp_path / "flow.toml").write_text(FLOW)
    out = tmp_path / "flow.h5"
    # It holds at step 25 (between the checkpoints of steps 20 and 40, and between two
    # records) until told: SIGINT there is a checkpoint and exit 3, on a machine of any speed.
    with running("run", tmp_path / "flow.toml", "-o", out, "--threads", 1, hold_at=25, json=True) as p:
        wait_event(p, "hold", step=25)
        p.send_signal(signal.SIGINT)
        assert p.wait(timeout=HANG) == 3, p.stderr.read()
    assert not out.exists() and (tmp_path / "flow.h5.run" / "checkpoint.h5").is_file()
    assert grainca.open(out).steps == 25
    r = run("resume", out, "--threads", 2)   # another thread count: the same bits
    assert r.returncode == 0, r.stderr
    assert not (tmp_path / "flow.h5.run").exists()
    _same_run(out, flow)


BAD_FLOW = [
    ("stations = 3", "stations = 0", "flow.stations"),
    ("stations = 3", "stations = 2.5", "flow.stations"),
    ("dx = 0.25", "dx = 0", "flow.dx"),
    ("dx = 0.25", "dx = 0.25\nvelocity = -1.0", "flow.velocity"),
    ("dx = 0.25", "dx = 0.25\nvelocity = [1.0, 1.0]", "flow.velocity"),
    ("dx = 0.25", "dx = 0.25\nvelocity = 30.0", "time.dt"),    # u dt / dx = 1.2 > 1
    ('kind = "bidisperse"', 'kind = "array"', "flow.inflow.kind"),
    ("stations = 3", "statoins = 3", "statoins"),
    ("[output]", "[cycles]\ncount = 2\n[output]", "cycles"),
]


@pytest.mark.parametrize("old, new, key", BAD_FLOW)
def test_a_bad_flow_table_is_exit_2_one_line_naming_the_key_and_no_file(tmp_path, old, new, key):
    assert old in FLOW
    scene = tmp_path / "bad.toml"
    scene.write_text(FLOW.replace(old, new, 1))
    out = tmp_path / "bad.h5"
    for args in (("run", scene, "-o", out), ("check", scene)):
        r = run(*args)
        assert r.returncode == 2, (args, r.stdout, r.stderr)
        assert key in one_error_line(r.stderr)
    r = python("-m", "grainca", scene, "-o", tmp_path / "py")
    assert r.returncode == 2 and key in one_error_line(r.stderr), r.stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bad.toml"]   # no file, no run directory
    with pytest.raises(ValueError, match=key.replace(".", r"\.")):
        grainca.load_scene(scene)


def test_python_m_grainca_runs_a_flow_scene_to_the_executables_file_and_draws_it(flow, tmp_path):
    scene = flow.with_suffix(".toml")
    r = python("-m", "grainca", scene, "-o", tmp_path, "--threads", 2)
    assert r.returncode == 0, r.stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == ["flow.h5", "flow.png"]
    _same_run(tmp_path / "flow.h5", flow)
    assert "3 stations of 6 x 24 cells" in r.stdout
    out = grainca.open(flow)
    assert f"station 2 (x = 0.625): row mean size: bottom {out.mean_size[-1, 2, 0]:.4g}" in r.stdout
    assert (tmp_path / "flow.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    # Again: the file is complete, so it is drawn, not run again.
    r = python("-m", "grainca", scene, "-o", tmp_path)
    assert r.returncode == 0 and "is complete" in r.stdout, r.stderr


# -- figures -------------------------------------------------------------------------

# One-row stations (N_z = 1) and a one-station channel (N_c = 1), and both: the shapes
# whose figures have no height or no length to map.
ONE_ROW = (FLOW.replace("nz = 6", "nz = 1").replace("stations = 3", "stations = 5")
           .replace("snapshots = [0.0, 0.3]", "snapshots = [0.3]"))
ONE_STATION = FLOW.replace("stations = 3", "stations = 1")
ONE_CELL_ROW = ONE_ROW.replace("stations = 5", "stations = 1")


@pytest.fixture(scope="module")
def shapes(tmp_path_factory):
    d = tmp_path_factory.mktemp("shapes")
    return {name: run_scene(d, text, name) for name, text in
            (("flow", CRUSHING), ("one_row", ONE_ROW), ("one_station", ONE_STATION), ("one_cell_row", ONE_CELL_ROW))}


@pytest.fixture(autouse=True)
def _close_figures():
    """The figures a test draws into new axes are closed after it (pyplot keeps them, and
    warns, an error here, past 20 open in one process)."""
    yield
    if "matplotlib.pyplot" in sys.modules:
        sys.modules["matplotlib.pyplot"].close("all")


def _figures():
    from grainca import figures

    pytest.importorskip("matplotlib")
    return figures


@pytest.mark.parametrize("name", ["flow", "one_row", "one_station", "one_cell_row"])
def test_every_flow_figure_is_written_for_every_shape(shapes, name, tmp_path):
    figures = _figures()
    written = figures.plot(shapes[name], tmp_path)
    kinds = sorted(Path(w).stem[len(name) + 1:] for w in written)
    assert kinds == ["counters", "gradings", "outflow", "snapshots", "stations"]
    for w in written:
        assert Path(w).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    out = grainca.open(shapes[name])
    figures.overview(out, tmp_path / "overview.png")
    assert (tmp_path / "overview.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    # The map draws the file's row means: over (x, z), or as a line where a side is one.
    ax = figures.station_map(out)
    m = out.mean_size[-1]                      # (station, z)
    if out.stations > 1 and m.shape[1] > 1:
        np.testing.assert_array_equal(np.asarray(ax.collections[0].get_array()).reshape(m.shape[1], m.shape[0]), m.T)
    elif m.shape[1] == 1:
        np.testing.assert_array_equal(ax.lines[0].get_xdata(), out.station)
        np.testing.assert_array_equal(ax.lines[0].get_ydata(), m[:, 0])
    else:
        np.testing.assert_array_equal(ax.lines[0].get_xdata(), m[0])
        np.testing.assert_array_equal(ax.lines[0].get_ydata(), out.z)


def test_the_flow_figures_draw_the_files_gradings(shapes):
    figures = _figures()
    out = grainca.open(shapes["flow"])
    assert out.crushes > 0
    ax = figures.station_gradings(out)         # the basal row at every station (3 of them), then the inflow
    labels = [ln.get_label() for ln in ax.lines]
    assert labels == ["x = 0.125", "x = 0.375", "x = 0.625", "inflow"]
    edges = ax.lines[0].get_xdata()
    shown = np.isin(out.size, edges)
    for c in range(3):
        np.testing.assert_array_equal(ax.lines[c].get_ydata(), out.cdf()[-1, c, 0][shown])
    fed = out.inflow_grading[-1, 0]
    np.testing.assert_array_equal(ax.lines[3].get_ydata(), (np.cumsum(fed) / fed.sum())[shown])
    ax = figures.station_gradings(out, rows="column")
    col = out.grading[-1, 2].sum(axis=0)
    shown = np.isin(out.size, ax.lines[2].get_xdata())
    np.testing.assert_array_equal(ax.lines[2].get_ydata(), (np.cumsum(col) / col.sum())[shown])
    # The deposit: what left between records, then all of it (the outflow's CDF).
    ax = figures.outflow_gradings(out)
    assert ax.lines[-1].get_label().startswith("all by t = ")
    shown = np.isin(out.size, ax.lines[-1].get_xdata())
    np.testing.assert_array_equal(ax.lines[-1].get_ydata(), out.outflow_cdf()[-1][shown])
    tally = out.outflow_grading.sum(axis=1)
    left = tally[-1] - tally[9]                # the last interval: records 9 to 12
    np.testing.assert_array_equal(ax.lines[-2].get_ydata(), (np.cumsum(left) / left.sum())[shown])
    # A closed column's file has none of these.
    closed = FLOW.split("[flow]")[0] + "[output]\nevery = 0.05\n"
    with pytest.raises(ValueError, match="closed column"):
        figures.station_map(grainca.open(run_scene(shapes["flow"].parent, closed, "closed")))


def test_the_snapshots_of_a_channel_are_its_stations_side_by_side(shapes):
    figures = _figures()
    out = grainca.open(shapes["flow"])
    fig = figures.snapshots(out)
    images = [a.images[0].get_array() for a in fig.axes if a.images]
    assert len(images) == 2
    s = out.snapshot(1)
    np.testing.assert_array_equal(images[1], np.log10(np.concatenate([s[0], s[1], s[2]], axis=1)))


def test_the_continuum_front_end_writes_a_flow_scene_in_the_channels_layout(flow, tmp_path):
    r = python("-m", "grainca", flow.with_suffix(".toml"), "--model", "continuum", "-o", tmp_path / "c")
    assert r.returncode == 0, r.stderr
    assert "station 0 (x = 0.125): row mean size" in r.stdout and "station 2 (x = 0.625)" in r.stdout, r.stdout
    data = tmp_path / "c" / "flow.h5"
    out, ca = grainca.open(data), grainca.open(flow)
    assert out.model == "continuum" and out.stations == NC
    # The layout of the engine's file of the same scene: every dataset, the same shapes.
    with h5py.File(data, "r") as f, h5py.File(flow, "r") as g:
        assert {k: f[k].shape for k in ("mean_size", "grading", "station", "outflow_grading", "inflow_grading",
                                        "lattice_outflow_grading", "lattice_inflow_grading", "lattice", "size")} == \
            {k: g[k].shape for k in ("mean_size", "grading", "station", "outflow_grading", "inflow_grading",
                                     "lattice_outflow_grading", "lattice_inflow_grading", "lattice", "size")}
        assert f.attrs["stations"] == g.attrs["stations"] == NC
    assert np.array_equal(out.station, ca.station) and np.array_equal(out.time, ca.time)
    # Expected cells: every row of every station holds N_x, each row's outflow is its inflow,
    # and as many cells have left each row as the CA's (C_i(n), exact in both).
    assert np.allclose(out.grading.sum(axis=-1), NX, rtol=1e-12)
    assert np.allclose(out.outflow_grading.sum(axis=-1), ca.outflow_grading.sum(axis=-1), rtol=1e-12)
    assert (tmp_path / "c" / "flow.png").stat().st_size > 0
    info = run("info", data)
    assert info.returncode == 0 and "on 3 stations of 6 rows" in info.stdout, info.stdout + info.stderr
    p = python("-m", "grainca", "plot", data, "-o", tmp_path / "figs")
    assert p.returncode == 0, p.stderr
    assert {"flow_stations.png", "flow_gradings.png", "flow_outflow.png"} <= {x.name for x in (tmp_path / "figs").iterdir()}
    # A tally edited to decrease is damage, named.
    bad = tmp_path / "bad.h5"
    shutil.copy(data, bad)
    with h5py.File(bad, "r+") as f:
        f["outflow_grading"][-1] = 0.0
    with pytest.raises(ValueError, match="bad.h5: a continuum channel's /outflow_grading or /inflow_grading "
                                         "decreases"):
        grainca.open(bad)
