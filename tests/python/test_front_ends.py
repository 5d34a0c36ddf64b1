"""One output format from every front end: `python -m grainca SCENE` and grainca.run
write the file `grainca run` writes, byte for byte; Ctrl-C in Python is a checkpoint
and a clean stop that grainca.resume (or the executable) finishes; progress for
programs (--progress-format json); each command's own --help; the CF attributes that
netCDF tools read (ncdump, xarray) without a bit of the data changing; _repr_html_."""

from __future__ import annotations

import json
import os
import re
import shutil
import signal
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

import grainca
import _grainca_cli as cli
from _grainca_cli import HANG, ENV, assert_identical, hold_env, one_error_line, run, running, wait_for

h5py = pytest.importorskip("h5py")

# All three rules and two snapshots on 10 x 64 cells, 100 steps: milliseconds.
SMALL = 'description = "front-end test"\n' + cli.SMALL

LONG = cli.LONG

FIXTURES = Path(__file__).resolve().parents[1] / "fixtures" / "v0.1.0"


def python(*args, timeout=HANG, cwd=None):
    return subprocess.run([sys.executable, *map(str, args)], capture_output=True, text=True, timeout=timeout,
                          stdin=subprocess.DEVNULL, env=ENV, cwd=cwd)


@pytest.fixture(scope="module")
def small(tmp_path_factory):
    """SMALL run by the executable: the file every front end must write."""
    d = tmp_path_factory.mktemp("small")
    (d / "small.toml").write_text(SMALL)
    r = run("run", d / "small.toml", "-o", d / "exe.h5", "--threads", 1)
    assert r.returncode == 0, r.stderr
    return d


def test_python_m_grainca_writes_the_executables_file_and_a_figure(small, tmp_path):
    r = python("-m", "grainca", small / "small.toml", "-o", tmp_path / "out", "--threads", 2)
    assert r.returncode == 0, r.stderr
    assert r.stderr == ""  # not a terminal: no progress bar
    assert sorted(p.name for p in (tmp_path / "out").iterdir()) == ["small.h5", "small.png"]
    assert_identical(tmp_path / "out" / "small.h5", small / "exe.h5")   # other thread count, same bytes
    assert (tmp_path / "out" / "small.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert f"wrote {tmp_path / 'out' / 'small.h5'}" in r.stdout
    # The same command again: the file is complete, so it is drawn, not run again.
    before = (tmp_path / "out" / "small.h5").stat().st_mtime_ns
    r = python("-m", "grainca", small / "small.toml", "-o", tmp_path / "out")
    assert r.returncode == 0 and "is complete" in r.stdout, r.stdout + r.stderr
    assert (tmp_path / "out" / "small.h5").stat().st_mtime_ns == before
    # Another scene under the same name is refused, in one line, and nothing changes.
    (tmp_path / "small.toml").write_text(SMALL.replace("seed = 3", "seed = 4"))
    r = python("-m", "grainca", tmp_path / "small.toml", "-o", tmp_path / "out")
    assert r.returncode == 2 and "lattice.seed differs" in one_error_line(r.stderr)
    assert (tmp_path / "out" / "small.h5").stat().st_mtime_ns == before


def test_python_m_grainca_says_the_rules_and_the_row_means(small, tmp_path):
    """Its summary names the rules the scene switches on (what the engine's registry runs,
    grainca.scene.rules_on) and the last record's row means, one row's as one number."""
    r = python("-m", "grainca", small / "small.toml", "-o", tmp_path / "out")
    assert r.returncode == 0, r.stderr
    assert re.search(r"cells, rules: (.*?), dt = ", r.stdout).group(1) == "comminution, segregation, mixing"
    out = grainca.open(tmp_path / "out" / "small.h5")
    m = out.mean_size[-1]
    assert f"row mean size: bottom {m[0]:.4g}, middle {m[m.size // 2]:.4g}, top {m[-1]:.4g}" in r.stdout
    (tmp_path / "one.toml").write_text(cli.ONE_ROW)
    r = python("-m", "grainca", tmp_path / "one.toml", "-o", tmp_path / "out")
    assert r.returncode == 0, r.stderr
    assert re.search(r"cells, rules: (.*?), dt = ", r.stdout).group(1) == "comminution", r.stdout
    m = grainca.open(tmp_path / "out" / "one.h5").mean_size[-1]
    assert m.size == 1 and f"mean size {m[0]:.4g} (one row)" in r.stdout and "bottom" not in r.stdout, r.stdout


def test_python_m_grainca_bad_scene_exits_2_in_one_line(tmp_path):
    (tmp_path / "bad.toml").write_text(SMALL.replace("k_s = 0.2", "k_s = -1"))
    r = python("-m", "grainca", tmp_path / "bad.toml", "-o", tmp_path / "out")
    assert r.returncode == 2 and one_error_line(r.stderr) == "segregation.k_s must be >= 0 (got -1)"
    assert not (tmp_path / "out" / "bad.h5").exists()


def test_grainca_run_of_a_dict_is_the_executables_file(small, tmp_path):
    scene = grainca.load_scene(small / "small.toml")   # a dict: written to a scene file of its own
    out = grainca.run(scene, tmp_path / "d.h5", threads=1, progress=False)
    assert isinstance(out, grainca.Output) and out.status == "complete" and out.path == str(tmp_path / "d.h5")
    assert_identical(tmp_path / "d.h5", small / "exe.h5")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["d.h5"]   # no run directory, no scene file left
    # Bad input is a ValueError with the executable's message; nothing is written.
    with pytest.raises(ValueError, match="exists"):
        grainca.run(small / "small.toml", tmp_path / "d.h5")
    with pytest.raises(ValueError, match=r"segregation\.k_s must be >= 0 \(got -1\)"):
        grainca.run(dict(scene, segregation={"k_s": -1}), tmp_path / "bad.h5")
    with pytest.raises(ValueError, match="threads"):
        grainca.run(scene, tmp_path / "t.h5", threads=0)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["d.h5"]
    # force replaces; resume of a finished file runs it further.
    grainca.run(small / "small.toml", tmp_path / "d.h5", force=True, progress=False)
    assert_identical(tmp_path / "d.h5", small / "exe.h5")
    assert grainca.resume(tmp_path / "d.h5", end=2.5, progress=False).time[-1] == pytest.approx(2.5)


INTERRUPTED_SCRIPT = """
import sys
import grainca
try:
    grainca.run(sys.argv[1], sys.argv[2], threads=1)
except KeyboardInterrupt as e:
    print("KeyboardInterrupt:", e)
    sys.exit(3)
print("finished")
"""


@pytest.mark.process
def test_ctrl_c_in_python_is_a_checkpoint_and_resume_finishes_it(tmp_path):
    (tmp_path / "long.toml").write_text(LONG)
    r = run("run", tmp_path / "long.toml", "-o", tmp_path / "full.h5", "--threads", 1)
    assert r.returncode == 0, r.stderr
    (tmp_path / "script.py").write_text(INTERRUPTED_SCRIPT)
    out = tmp_path / "cut.h5"
    # The signal goes to the Python process only (as a notebook's interrupt does):
    # grainca.run must pass it on to the executable.
    # The executable holds at step 150 (t = 1.5, mid-run) and says so in a file, since
    # grainca.run reads its stderr.
    held = tmp_path / "held.json"
    proc = subprocess.Popen([sys.executable, tmp_path / "script.py", tmp_path / "long.toml", out],
                            env=hold_env(150, notify=held), stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            stdin=subprocess.DEVNULL, text=True, start_new_session=True)
    with running(popen=proc):
        if not wait_for(held, proc):
            pytest.fail("the run ended before it could be interrupted: " + proc.communicate()[1])
        proc.send_signal(signal.SIGINT)
        stdout, stderr = proc.communicate(timeout=HANG)
    assert proc.returncode == 3, stdout + stderr
    assert "KeyboardInterrupt" in stdout and "grainca.resume(" in stdout
    assert not out.exists() and (tmp_path / "cut.h5.run" / "checkpoint.h5").exists()
    assert grainca.open(out).status == "checkpoint" and grainca.open(out).steps == 150
    # python -m grainca, given the same unfinished run, resumes it (the same command continues).
    (tmp_path / "dir").mkdir()
    shutil.copytree(tmp_path / "cut.h5.run", tmp_path / "dir" / "long.h5.run")
    r = python("-m", "grainca", tmp_path / "long.toml", "-o", tmp_path / "dir", "--threads", 1)
    assert r.returncode == 0 and "resuming the unfinished run" in r.stdout, r.stdout + r.stderr
    assert_identical(tmp_path / "dir" / "long.h5", tmp_path / "full.h5")
    # Resumable from Python (or the executable): the file an uninterrupted run writes.
    done = grainca.resume(out, threads=2, progress=False)
    assert done.status == "complete"
    assert_identical(out, tmp_path / "full.h5")


def test_json_progress_lines_for_programs(small, tmp_path):
    r = run("run", small / "small.toml", "-o", tmp_path / "p.h5", "--progress-format", "json", "--threads", 1)
    assert r.returncode == 0, r.stderr
    lines = [json.loads(x) for x in r.stderr.splitlines()]   # every line is one JSON object
    substeps = grainca.open(tmp_path / "p.h5").segregation_substeps
    assert lines and lines[-1] == {"step": 100, "end_step": 100, "time": 2.0, "cycles_done": 0, "cycles": None,
                                   "cells": 640, "segregation_substeps": substeps}
    assert [x["step"] for x in lines] == sorted(x["step"] for x in lines)
    assert_identical(tmp_path / "p.h5", small / "exe.h5")
    r = run("run", small / "small.toml", "-o", tmp_path / "q.h5", "--progress-format", "yaml")
    assert r.returncode == 2 and "--progress-format is line or json" in one_error_line(r.stderr)


def test_a_progress_bar_when_asked(small, tmp_path, capsys):
    grainca.run(small / "small.toml", tmp_path / "b.h5", threads=1, progress=True)
    err = capsys.readouterr().err
    assert "b.h5" in err and "100/100" in err   # tqdm's bar, to the last step
    sim = grainca.Simulation(small / "small.toml", threads=1)
    sim.run(steps=40, progress=True)
    sim.run(until=1.0, progress=True)
    err = capsys.readouterr().err
    assert "40/40" in err and "50/50" in err and sim.steps == 50
    plain = grainca.Simulation(small / "small.toml", threads=1).run(until=1.0)
    np.testing.assert_array_equal(sim.lattice, plain.lattice)   # a bar changes nothing


def test_each_command_has_its_own_help():
    r = run("run", "--help")
    assert r.returncode == 0, r.stderr
    assert r.stdout.startswith("usage:\n  grainca run SCENE.toml -o OUT.h5")
    assert "  grainca resume OUT.h5 [" not in r.stdout and "--plan" not in r.stdout and "--end" not in r.stdout
    assert "-q, --quiet" in r.stdout and "--progress-format" in r.stdout and "exit codes" in r.stdout
    r = run("resume", "--help")
    assert r.returncode == 0 and "--end T" in r.stdout and "--force" not in r.stdout
    r = run("--help")
    assert r.returncode == 0
    usage = r.stdout.split("\n\n")[0]
    for line in usage.splitlines()[1:]:
        if line.split()[1] in ("run", "resume", "sweep"):
            assert "--quiet" in line, line
    r = run("frobnicate", "--help")
    assert r.returncode == 2 and "unknown command" in one_error_line(r.stderr)


# CF attributes: what a netCDF tool reads to label the axes.
# The time axis is named by cartesian_axis (CF's axis T needs a calendar date, which a
# model time has not), and only on time, so that one variable is the time axis.
CF = {"time": ("1", None), "snapshot_time": ("1", None), "z": ("1", "Z"), "x": ("1", "X"), "size": ("1", None)}


def test_cf_attributes_in_ncdump_and_xarray(small):
    ncdump = shutil.which("ncdump")
    if ncdump is None:
        pytest.fail("ncdump is missing (tools/setup.sh installs Debian's netcdf-bin)")
    r = subprocess.run([ncdump, "-h", str(small / "exe.h5")], capture_output=True, text=True, timeout=HANG)
    assert r.returncode == 0, r.stderr
    head = r.stdout
    assert ':Conventions = "CF-1.8"' in head
    for name, (units, axis) in CF.items():
        assert f'{name}:units = "{units}"' in head, name
        assert f"{name}:long_name = " in head, name
        if axis:
            assert f'{name}:axis = "{axis}"' in head, name
    assert 'z:positive = "up"' in head and 'time:cartesian_axis = "T"' in head
    for name in ("mean_size", "grading", "lattice", "snapshots"):
        assert f'{name}:units = "1"' in head, name
    xr = pytest.importorskip("xarray")
    pytest.importorskip("h5netcdf")
    with xr.open_dataset(small / "exe.h5", engine="h5netcdf") as ds:
        assert ds.attrs["Conventions"] == "CF-1.8"
        for name, (units, axis) in CF.items():
            assert ds[name].attrs["units"] == units and ds[name].attrs.get("axis") == axis, name
        assert ds.time.dtype == np.float64      # "1" is not a time unit: not decoded as dates


def test_cf_attributes_of_a_sweep_index(tmp_path):
    (tmp_path / "sweep.toml").write_text('[sweep.vary]\n"lattice.seed" = [1, 2]\n' + SMALL.replace(
        'description = "front-end test"\n', ""))
    r = run("sweep", tmp_path / "sweep.toml", "-o", tmp_path / "d", "-q")
    assert r.returncode == 0, r.stderr
    with h5py.File(tmp_path / "d" / "index.h5", "r") as f:
        assert f.attrs["Conventions"] == "CF-1.8"
        assert f["time"].attrs["units"] == "1" and f["time"].attrs["cartesian_axis"] == "T"
        assert f["z"].attrs["units"] == "1" and f["z"].attrs["axis"] == "Z"


def test_the_attributes_change_no_data_bit():
    """The 0.1.0 fixture's scene, run now in the draw layout 0.1.0 had (segregation.draws
    = "dense" and rates.draw_bits = 32; a new scene's defaults are the event layout and 16
    bits, other bits), gives its datasets bit for bit: the new attributes are only attributes."""
    import tempfile

    with tempfile.TemporaryDirectory() as d:
        text = (FIXTURES / "coupled.toml").read_text()
        assert "[segregation]\n" in text and "draws" not in text and "[rates]" not in text
        (Path(d) / "dense.toml").write_text(text.replace("[segregation]\n", "[segregation]\ndraws = \"dense\"\n") +
                                            "\n[rates]\ndraw_bits = 32\n")
        r = run("run", Path(d) / "dense.toml", "-o", Path(d) / "now.h5", "--threads", 2)
        assert r.returncode == 0, r.stderr
        with h5py.File(Path(d) / "now.h5", "r") as new, h5py.File(FIXTURES / "coupled.h5", "r") as old:
            assert "Conventions" in new.attrs and "Conventions" not in old.attrs   # so the test can tell
            for k in old:   # (a newer file may hold more datasets; these must be the same)
                assert new[k].dtype == old[k].dtype and new[k][...].tobytes() == old[k][...].tobytes(), k
            assert new.attrs["format_version"] == old.attrs["format_version"] == 1


def test_html_reprs(small):
    out = grainca.open(small / "exe.h5")
    html = out._repr_html_()
    assert "<table" in html and "front-end test" in html and "10 &times; 64" in html and "complete" in html
    sim = grainca.Simulation(small / "small.toml", threads=1)
    sim.run(steps=5)
    html = sim._repr_html_()
    assert "<table" in html and "comminution" in html and ">5<" in html
