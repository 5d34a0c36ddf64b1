"""Sweeps of flow scenes ([flow], docs/flow.md and docs/sweeps.md): each member runs as a
channel of stations, byte for byte as a plain `grainca run` of its scene, from the
executable and from grainca.sweep; an interrupted channel member resumes to the same
bytes; the index gains a `station` dimension, each member's station distances and the
deposit (outflow_grading); members of different station counts are refused in one
line; sweep_grid draws a channel's members."""

from __future__ import annotations

import shutil
import signal
from pathlib import Path

import numpy as np
import pytest

import grainca
from _grainca_cli import FLOW, HANG, assert_identical, hold_env, one_error_line, run, running, wait_for

h5py = pytest.importorskip("h5py")
xr = pytest.importorskip("xarray")
pytest.importorskip("h5netcdf")

NC, NZ = 3, 6   # FLOW's stations and rows

# flow.dx changes every station's distance (and the time a grain takes to leave);
# the seed only the draws.
# (After the scene: FLOW opens with a top-level key, which a table above would take.)
PRODUCT = FLOW + '[sweep.vary]\n"flow.dx" = [0.25, 0.5]\n"lattice.seed" = [5, 6]\n'
MEMBERS = [(dx, seed) for dx in (0.25, 0.5) for seed in (5, 6)]   # row-major: the seed fastest


def write(path: Path, text: str) -> Path:
    path.write_text(text)
    return path


def plain_run(scene: Path, out: Path) -> Path:
    out.parent.mkdir(exist_ok=True)
    r = run("run", scene, "-o", out, "--threads", 2, "--quiet")
    assert r.returncode == 0, r.stderr
    return out


@pytest.fixture(scope="module")
def swept(tmp_path_factory):
    """The product sweep run by the executable, and each member run plainly (on two
    threads, the sweep on one) from its scene file."""
    d = tmp_path_factory.mktemp("flow_sweep")
    sweep = write(d / "sweep.toml", PRODUCT)
    r = run("sweep", sweep, "-o", d / "exe", "--threads", 1, "--quiet")
    assert r.returncode == 0 and r.stderr == "", r.stderr
    for k in range(4):
        plain_run(d / "exe" / f"m{k:04d}.toml", d / "plain" / f"m{k:04d}.h5")
    return d


def test_each_channel_member_is_the_plain_run_of_its_scene(swept):
    for k in range(4):
        assert_identical(swept / "exe" / f"m{k:04d}.h5", swept / "plain" / f"m{k:04d}.h5")
        assert grainca.open(swept / "exe" / f"m{k:04d}.h5").stations == NC


def test_the_index_of_channels_has_a_station_dimension_their_distances_and_the_deposit(swept):
    exe = swept / "exe"
    with xr.open_dataset(exe / "index.h5", engine="h5netcdf") as ds:
        first = grainca.open(exe / "m0000.h5")
        nt, nb = len(first.time), len(first.size)
        assert dict(ds.sizes) == {"flow_dx": 2, "lattice_seed": 2, "time": nt, "station": NC, "z": NZ, "size": nb}
        assert ds.mean_size.dims == ("flow_dx", "lattice_seed", "time", "station", "z")
        assert ds.station_distance.dims == ("flow_dx", "lattice_seed", "station")
        assert ds.outflow_grading.dims == ("flow_dx", "lattice_seed", "time", "z", "size")
        assert ds.station.values.tolist() == list(range(NC)) and ds.station.dtype == np.int64
        assert np.array_equal(ds["size"].values, first.size)
        for k, (dx, seed) in enumerate(MEMBERS):
            m = ds.sel(flow_dx=dx, lattice_seed=seed)
            out = grainca.open(exe / f"m{k:04d}.h5")
            assert str(m.name.values) == f"m{k:04d}" and int(m.status) == 1
            # Exactly the file's /station, (c + 1/2) dx.
            assert m.station_distance.values.tobytes() == out.station.tobytes()
            assert m.mean_size.values.tobytes() == out.mean_size.tobytes()
            assert np.array_equal(m.outflow_grading.values, out.outflow_grading)
            for c in ("segregation_swaps", "mixing_swaps"):
                assert np.array_equal(m[c].values, out.counters[c]), c
        # Something has left the channel, and the members differ.
        assert ds.outflow_grading.isel(time=-1).sum() > 0
        assert not np.array_equal(ds.mean_size.isel(lattice_seed=0), ds.mean_size.isel(lattice_seed=1))
        assert ds.station_distance.sel(flow_dx=0.5).values[0].tolist() == [0.25, 0.75, 1.25]


def test_python_sweep_of_channels_equals_the_executable(swept, tmp_path):
    res = grainca.sweep(swept / "sweep.toml", tmp_path / "py", threads=2)
    assert res.failed == [] and sorted(res.ran) == [f"m{k:04d}" for k in range(4)]
    for k in range(4):
        assert_identical(tmp_path / "py" / f"m{k:04d}.h5", swept / "exe" / f"m{k:04d}.h5")
    # The index is written from the directory alone: the same bytes.
    assert (tmp_path / "py" / "index.h5").read_bytes() == (swept / "exe" / "index.h5").read_bytes()
    ds = res.to_xarray()
    assert ds.mean_size.dims[-2:] == ("station", "z")


def test_an_interrupted_channel_member_resumes_to_the_plain_runs_bytes(swept, tmp_path):
    sweep = write(tmp_path / "sweep.toml", PRODUCT)
    d = tmp_path / "exe"
    held = tmp_path / "held.json"
    # m0001 holds at step 25 (of 60), after its checkpoint of step 20, and says so.
    with running("sweep", sweep, "-o", d, "--threads", 1, "--quiet", env=hold_env(25, "m0001.h5", held)) as p:
        assert wait_for(held, p), p.communicate()
        p.send_signal(signal.SIGINT)
        _, err = p.communicate(timeout=HANG)
    assert p.returncode == 3, err
    assert err.splitlines()[-1].startswith("grainca: interrupted member m0001 at step 25 "), err
    assert (d / "m0001.h5.run" / "checkpoint.h5").is_file() and not (d / "m0002.h5").exists()
    r = run("sweep", sweep, "-o", d, "--threads", 2, "--progress")
    assert r.returncode == 0, r.stderr
    assert "grainca: member m0001 (flow.dx = 0.25, lattice.seed = 6): resuming at step 25" in r.stderr, r.stderr
    for k in range(4):
        assert_identical(d / f"m{k:04d}.h5", swept / "plain" / f"m{k:04d}.h5")
    assert (d / "index.h5").read_bytes() == (swept / "exe" / "index.h5").read_bytes()


def test_members_of_different_station_counts_are_refused_in_one_line(tmp_path):
    sweep = write(tmp_path / "stations.toml", FLOW + '[sweep.vary]\n"flow.stations" = [3, 4]\n')
    d = tmp_path / "d"
    message = ("member m0000 (flow.stations = 3) is a channel of 3 stations but member m0001 (flow.stations = 4) is "
               "a channel of 4 stations: one sweep's members have one station count (sweep the others apart)")
    for extra in ((), ("--plan",)):
        r = run("sweep", sweep, "-o", d, *extra)
        assert r.returncode == 2 and one_error_line(r.stderr) == message, r.stderr
        assert not d.exists()   # refused before anything is written
    with pytest.raises(ValueError) as e:
        grainca.sweep(sweep, d)
    assert str(e.value) == message and not d.exists()
    # An invalid member (a negative speed) does not count: the valid ones agree.
    ok = write(tmp_path / "ok.toml", FLOW + '[sweep.vary]\n"flow.dx" = [0.25, -1.0]\n')
    r = run("sweep", ok, "-o", tmp_path / "ok", "--quiet")
    assert r.returncode == 2, r.stderr
    assert (tmp_path / "ok" / "m0000.h5").is_file() and not (tmp_path / "ok" / "m0001.h5").exists()
    with xr.open_dataset(tmp_path / "ok" / "index.h5", engine="h5netcdf") as ds:
        assert ds.status.values.tolist() == [1, 0]
        assert np.isnan(ds.station_distance.values[1]).all() and np.isnan(ds.mean_size.values[1]).all()
        assert ds.station_distance.values[0].tolist() == [0.125, 0.375, 0.625]


def test_channels_whose_records_differ_keep_their_final_means_per_station(tmp_path):
    sweep = write(tmp_path / "zip.toml", FLOW + '[sweep]\nmode = "zip"\n[sweep.vary]\n"time.end" = [0.3, 0.6]\n'
                  '"lattice.seed" = [5, 6]\n')
    r = run("sweep", sweep, "-o", tmp_path / "d", "--quiet")
    assert r.returncode == 0, r.stderr
    with xr.open_dataset(tmp_path / "d" / "index.h5", engine="h5netcdf") as ds:
        assert "mean_size" not in ds and "outflow_grading" not in ds
        assert ds.final_mean_size.dims == ("member", "station", "z")
        assert ds.station_distance.dims == ("member", "station")
        for k in range(2):
            out = grainca.open(tmp_path / "d" / f"m{k:04d}.h5")
            assert ds.final_mean_size.values[k].tobytes() == out.mean_size[-1].tobytes()


@pytest.mark.parametrize("stations_of_one_row", [False, True])
def test_sweep_grid_draws_each_channel_member(swept, tmp_path, stations_of_one_row):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.collections import QuadMesh

    from grainca import figures

    index = swept / "exe" / "index.h5"
    if stations_of_one_row:
        text = PRODUCT.replace("nz = 6", "nz = 1")
        r = run("sweep", write(tmp_path / "one_row.toml", text), "-o", tmp_path / "d", "--quiet")
        assert r.returncode == 0, r.stderr
        index = tmp_path / "d" / "index.h5"
    fig = figures.sweep_grid(index, tmp_path / "grid.png")
    panels = [ax for ax in fig.axes if ax.get_title().startswith("m00")]
    assert len(panels) == 4
    with h5py.File(index, "r") as f:
        distance, final = f["station_distance"][...], f["mean_size"][...][:, :, -1]
    for k, ax in enumerate(panels):
        i, j = divmod(k, 2)
        if stations_of_one_row:
            (line,) = ax.get_lines()
            assert np.array_equal(line.get_xdata(), distance[i, j])
            assert np.array_equal(line.get_ydata(), final[i, j, :, 0])
        else:
            (mesh,) = [c for c in ax.collections if isinstance(c, QuadMesh)]
            # The map over (distance, z): the last record's row means, station by station.
            assert np.array_equal(np.asarray(mesh.get_array()).reshape(NZ, NC), final[i, j].T)
        assert ax.get_xlabel() in ("", "x / H, down the slope")
    assert (tmp_path / "grid.png").stat().st_size > 0
    plt.close(fig)
    # `python -m grainca plot` draws an index of channels too.
    import subprocess
    import sys

    p = subprocess.run([sys.executable, "-m", "grainca", "plot", str(index), "-o", str(tmp_path / "figs")],
                       capture_output=True, text=True, timeout=HANG, stdin=subprocess.DEVNULL)
    assert p.returncode == 0, p.stderr
    assert any(f.suffix == ".png" for f in (tmp_path / "figs").iterdir())
