"""Messages that help (did you mean, line and column, what to give instead), numbers as
they were written (shortest round-trip floats), times that are whole steps, and the
conventions of the files (CF: cfchecks and cf-xarray read them; [units])."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import grainca
from grainca import _core
import _grainca_cli as cli
from _grainca_cli import ENV, one_error_line, run

h5py = pytest.importorskip("h5py")
FIXTURES = Path(__file__).resolve().parents[1] / "fixtures" / "v0.1.0"


def scene_text(**over):
    """cli.SMALL with lines replaced: over = {"dt = 0.02": "dt = 0.3", ...}."""
    text = cli.SMALL
    for a, b in over.items():
        assert a in text
        text = text.replace(a, b)
    return text


def check(tmp_path, text, name="s.toml"):
    (tmp_path / name).write_text(text)
    return run("check", tmp_path / name)


# ---- did you mean ----------------------------------------------------------------

@pytest.mark.parametrize("edit,expect", [
    ({"k_s = 0.2": "k_S = 0.2"}, "unknown key segregation.k_S (did you mean segregation.k_s?)"),
    ({"[segregation]": "[segregaton]"}, "unknown table [segregaton] (did you mean [segregation]?)"),
    ({"[lattice]": "shema = 1\n[lattice]"}, "unknown key shema (did you mean schema?)"),
    ({"[lattice]": "colour = 1\n[lattice]"}, "unknown key colour"),
])
def test_unknown_scene_names_get_the_closest(tmp_path, edit, expect):
    r = check(tmp_path, scene_text(**edit))
    assert r.returncode == 2
    assert one_error_line(r.stderr).endswith(expect)
    with pytest.raises(ValueError, match=expect.replace("(", r"\(").replace(")", r"\)").replace("[", r"\[")
                       .replace("]", r"\]").replace("?", r"\?")):
        grainca.load_scene(tmp_path / "s.toml")


def test_options_and_commands_get_the_closest(tmp_path):
    (tmp_path / "s.toml").write_text(cli.SMALL)
    r = run("run", tmp_path / "s.toml", "-o", tmp_path / "o.h5", "--thread", "2")
    assert r.returncode == 2 and "unknown option --thread (did you mean --threads?)" in one_error_line(r.stderr)
    r = run("rnu", tmp_path / "s.toml")
    assert r.returncode == 2 and 'unknown command "rnu" (did you mean run?)' in one_error_line(r.stderr)
    r = subprocess.run([sys.executable, "-m", "grainca", "polt", "x.h5"], capture_output=True, text=True, env=ENV,
                       timeout=120)
    assert r.returncode == 2 and "did you mean plot?" in r.stderr


def test_a_toml_syntax_error_says_where(tmp_path):
    r = check(tmp_path, "schema = 1\n[lattice]\nnz = 3\nfoo bar\n", "syntax.toml")
    assert r.returncode == 2
    assert "syntax.toml: not valid TOML at line 4, column 4:" in one_error_line(r.stderr)


def test_a_sweep_file_is_not_a_scene_and_a_missing_scene_does_not_exist(tmp_path):
    (tmp_path / "sw.toml").write_text('[sweep.vary]\n"mixing.D" = [0.001, 0.01]\n' + cli.SMALL)
    r = run("check", tmp_path / "sw.toml")
    assert r.returncode == 2 and "a sweep file" in one_error_line(r.stderr) and "grainca sweep" in r.stderr
    r = subprocess.run([sys.executable, "-m", "grainca", tmp_path / "sw.toml", "-o", tmp_path / "o"],
                       capture_output=True, text=True, env=ENV, timeout=120)
    assert r.returncode == 2 and "a sweep file" in r.stderr
    r = run("check", tmp_path / "nope.toml")
    assert r.returncode == 2 and one_error_line(r.stderr).endswith(f"scene file {tmp_path / 'nope.toml'} does not exist")
    r = subprocess.run([sys.executable, "-m", "grainca", tmp_path / "nope.toml"], capture_output=True, text=True,
                       env=ENV, timeout=120)
    assert r.returncode == 2 and "does not exist" in r.stderr


def test_an_output_that_is_a_directory_is_refused_with_or_without_force(tmp_path):
    (tmp_path / "s.toml").write_text(cli.SMALL)
    for force in ((), ("--force",)):
        r = run("run", tmp_path / "s.toml", "-o", tmp_path, *force)
        assert r.returncode == 2
        msg = one_error_line(r.stderr)
        assert "is a directory; -o names the output file" in msg and "--force" not in msg


def test_help_of_info_and_check_says_only_what_applies():
    for command in ("info", "check"):
        r = run(command, "--help")
        assert r.returncode == 0
        assert "checkpoint" not in r.stdout and "SIGINT" not in r.stdout and "exit codes:" in r.stdout


# ---- whole steps ------------------------------------------------------------------

def test_an_end_between_two_steps_is_refused_with_the_nearest(tmp_path):
    r = check(tmp_path, scene_text(**{"dt = 0.02": "dt = 0.3", "end = 2.0": "end = 1.0",
                                      "snapshots = [0.0, 1.0]": "snapshots = [0.0, 0.9]"}))
    assert r.returncode == 2
    assert one_error_line(r.stderr).endswith("time.end = 1.0 is not a whole number of steps of time.dt = 0.3 "
                                             "(3.33333 steps): give time.end = 0.9 (3 steps) or 1.2 (4 steps)")
    r = check(tmp_path, scene_text(**{"dt = 0.02": "dt = 2.0", "end = 2.0": "end = 3.0",
                                      "snapshots = [0.0, 1.0]": "snapshots = [0.0]", "every = 0.1": "every = 2.0"}))
    assert "give time.end = 2 (1 step) or 4 (2 steps)" in one_error_line(r.stderr)
    r = check(tmp_path, scene_text(**{"dt = 0.02": "dt = 0.3", "end = 2.0": "end = 1.2"}))
    assert r.returncode == 2
    assert "output.snapshots holds 1.0, not a whole number of steps of time.dt = 0.3: give 0.9 (3 steps) or 1.2" \
        in one_error_line(r.stderr)
    with pytest.raises(ValueError, match="give time.end = 0.9"):
        grainca.validate_scene(grainca.load_scene(cli_scene(tmp_path)) | {"time": {"dt": 0.3, "end": 1.0}})
    # A cadence is rounded up to whole steps, and check says so.
    r = check(tmp_path, scene_text(**{"every = 0.1": "every = 0.05"}))
    assert r.returncode == 0
    assert "grainca: note: output.every = 0.05 is not a whole number of steps of time.dt = 0.02: it is taken as " \
           "0.06 (3 steps)" in r.stderr


def cli_scene(tmp_path):
    (tmp_path / "ok.toml").write_text(cli.SMALL)
    return tmp_path / "ok.toml"


def test_python_simulation_refuses_an_end_between_two_steps_as_the_executable_does(tmp_path):
    """One rule (the C++ parser's parse_new_scene) for grainca.Simulation, validate_scene
    and the executable: before, Simulation(dict) ran dt = 0.3, end = 1.0 to t = 1.2."""
    base = grainca.load_scene(cli_scene(tmp_path))
    odd = base | {"time": {"dt": 0.3, "end": 1.0}, "output": {"every": 0.3, "snapshots": [0.0, 0.9]}}
    with pytest.raises(ValueError, match=r"time.end = 1.0 is not a whole number of steps of time.dt = 0.3 "
                                         r"\(3.33333 steps\): give time.end = 0.9 \(3 steps\) or 1.2 \(4 steps\)"):
        grainca.Simulation(odd)
    with pytest.raises(ValueError, match="output.snapshots holds 1.0, not a whole number of steps"):
        grainca.Simulation(base | {"time": {"dt": 0.3, "end": 1.2}, "output": {"every": 0.3, "snapshots": [1.0]}})
    # A whole number of steps runs (0.9 / 0.3 is 2.9999999999999996 in floats: still 3 steps).
    sim = grainca.Simulation(odd | {"time": {"dt": 0.3, "end": 0.9}})
    sim.run()
    assert sim.steps == 3
    # A stored scene (one of grainca <= 0.2.0, which rounded such an end up) is read as stored.
    assert _core.parse_scene(odd, stored=True)["time"]["end"] == 1.0
    assert _core.Simulation(odd, None, 1, stored=True).steps == 0


def test_a_file_whose_scene_ends_between_two_steps_still_continues_from_python(tmp_path):
    """A file of grainca <= 0.2.0 whose time.end it rounded up (end = 1.0, dt = 0.3: run
    to 1.2): made here from a run to 1.2 by writing end = 1.0 into its scene, with the
    checksums an honest edit keeps true."""
    import zlib

    from grainca import io as grainca_io

    (tmp_path / "s.toml").write_text(scene_text(**{"dt = 0.02": "dt = 0.3", "end = 2.0": "end = 1.2",
                                                   "snapshots = [0.0, 1.0]": "snapshots = [0.0]",
                                                   "every = 0.1": "every = 0.3"}))
    assert run("run", tmp_path / "s.toml", "-o", tmp_path / "o.h5").returncode == 0
    with h5py.File(tmp_path / "o.h5", "r+") as f:
        f.attrs["scene"] = text = f.attrs["scene"].replace("end = 1.2", "end = 1.0")
        f.attrs["scene_crc32"] = np.uint32(zlib.crc32(text.encode()))
        f.attrs["strings_crc32"] = np.uint32(grainca_io.strings_crc32(f))
    out = grainca.open(tmp_path / "o.h5")
    assert out.scene["time"]["end"] == 1.0 and out.steps == 4
    sim = grainca.Simulation.from_checkpoint(tmp_path / "o.h5")
    assert (sim.steps, sim.time) == (4, 1.2)
    sim.run()                      # at its end already: the first step at or after 1.0
    assert sim.steps == 4
    with pytest.raises(ValueError, match="give time.end = 0.9"):
        grainca.Simulation(out.scene)   # as a new scene it is refused


def test_resume_end_between_two_steps_is_refused(tmp_path):
    (tmp_path / "s.toml").write_text(cli.SMALL)
    assert run("run", tmp_path / "s.toml", "-o", tmp_path / "o.h5").returncode == 0
    before = (tmp_path / "o.h5").read_bytes()
    r = run("resume", tmp_path / "o.h5", "--end", "2.01")
    assert r.returncode == 2 and "--end: time.end = 2.01 is not a whole number of steps" in one_error_line(r.stderr)
    assert (tmp_path / "o.h5").read_bytes() == before and not (tmp_path / "o.h5.run").exists()


def test_files_of_0_1_0_still_open_and_resume(tmp_path):
    import shutil

    shutil.copy(FIXTURES / "coupled.h5", tmp_path / "c.h5")
    out = grainca.open(tmp_path / "c.h5")
    assert "0.20000000000000001" in out.scene_text          # the old text, as 0.1.0 wrote it
    r = run("resume", tmp_path / "c.h5", "--end", "4.5")
    assert r.returncode == 0, r.stderr
    new = grainca.open(tmp_path / "c.h5")
    assert new.lattice_time == 4.5 and "beta = 0.2\n" in new.scene_text


# ---- numbers as written ------------------------------------------------------------

def test_scene_text_has_shortest_round_trip_floats(tmp_path):
    r = check(tmp_path, scene_text(**{"beta = 0.3": "beta = 0.2", "dt = 0.02": "dt = 0.1"}))
    assert r.returncode == 0, r.stderr
    assert "beta = 0.2\n" in r.stdout and "dt = 0.1\n" in r.stdout and "0000000" not in r.stdout
    text = _core.scene_text(grainca.load_scene(tmp_path / "s.toml"))
    assert text == r.stdout
    # Every float reads back as itself.
    assert _core.parse_scene(text) == grainca.load_scene(tmp_path / "s.toml")
    odd = {"lattice": {"nz": 2, "nx": 8}, "time": {"dt": 0.1, "end": 0.3}, "initial": {"kind": "powerlaw", "alpha": -1 / 3},
           "mixing": {"D": 1e-23}}
    assert _core.parse_scene(_core.scene_text(odd)) == _core.parse_scene(odd)


def test_a_file_with_the_old_text_is_the_same_scene(tmp_path):
    """python -m grainca compares the file's scene with the scene file as scenes, not text."""
    sc = tmp_path / "coupled.toml"
    sc.write_text((FIXTURES / "coupled.toml").read_text().replace(
        "[segregation]\nk_s = 1.0", '[segregation]\nk_s = 1.0\ndraws = "dense"\nsubstep_k = "lattice"') + "[rates]\ndraw_bits = 32\n")
    (tmp_path / "o").mkdir()
    import shutil

    shutil.copy(FIXTURES / "coupled.h5", tmp_path / "o" / "coupled.h5")
    r = subprocess.run([sys.executable, "-m", "grainca", sc, "-o", tmp_path / "o"], capture_output=True, text=True,
                       env=ENV, timeout=300)
    assert r.returncode == 0, r.stderr
    assert "is complete (the same scene); drawing it" in r.stdout


# ---- summaries, repr, imports ------------------------------------------------------

def test_run_resume_and_sweep_say_one_line_when_done_without_a_terminal(tmp_path):
    (tmp_path / "s.toml").write_text(cli.SMALL)
    r = run("run", tmp_path / "s.toml", "-o", tmp_path / "o.h5")   # stderr is a pipe
    assert r.returncode == 0
    lines = r.stderr.splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"grainca: wrote {tmp_path / 'o.h5'}: t = 2 after 100 steps (")
    assert "crushes" in lines[0] and "mixing swaps" in lines[0]
    r = run("resume", tmp_path / "o.h5", "--end", "2.2")
    assert r.returncode == 0 and r.stderr.splitlines()[-1].startswith(f"grainca: wrote {tmp_path / 'o.h5'}: t = 2.2")
    assert run("run", tmp_path / "s.toml", "-o", tmp_path / "q.h5", "-q").stderr == ""
    (tmp_path / "sw.toml").write_text('[sweep.vary]\n"mixing.D" = [0.001, 0.01]\n' + cli.SMALL)
    r = run("sweep", tmp_path / "sw.toml", "-o", tmp_path / "sw")
    assert r.returncode == 0 and r.stderr.splitlines() == [f"grainca: 2 of 2 members complete; index {tmp_path}/sw/index.h5"]


def test_the_repr_of_an_output_is_short(tmp_path):
    (tmp_path / "s.toml").write_text(cli.SMALL)
    out = grainca.run(tmp_path / "s.toml", tmp_path / "o.h5", progress=False)
    text = repr(out)
    assert text.startswith(f"<grainca.Output {str(tmp_path / 'o.h5')!r}>")
    assert len(text.splitlines()) <= 10 and f"mean_size {out.mean_size.shape}" in text and "[" not in text


def test_subpackages_are_reachable_from_the_package():
    code = ("import grainca, inspect; assert callable(grainca.continuum.solve); assert callable(grainca.advise); "
            "import grainca.advise as m; from grainca.advise import main; assert callable(grainca.advise); "
            "assert grainca.figures.plot and grainca.analysis.grading and grainca.reproduce")
    r = subprocess.run([sys.executable, "-W", "error", "-c", code], capture_output=True, text=True, env=ENV, timeout=120)
    assert r.returncode == 0, r.stderr


def test_python_m_grainca_advise_prints_no_warning(tmp_path):
    (tmp_path / "s.toml").write_text(cli.SMALL)
    r = subprocess.run([sys.executable, "-W", "error::RuntimeWarning", "-m", "grainca.advise", tmp_path / "s.toml",
                        "--tolerance", "0.05"], capture_output=True, text=True, env=ENV, timeout=300)
    assert r.returncode == 0, r.stderr
    assert "RuntimeWarning" not in r.stderr


# ---- conventions --------------------------------------------------------------------

# cfchecks reads CF's standard-name, area-type and region tables from the web; this file
# uses none of them, so empty tables (written here) stand in, and it runs offline.
TABLES = {"sn": ('<?xml version="1.0"?>\n<standard_name_table><version_number>1</version_number>'
                 '<last_modified>2020-01-01</last_modified></standard_name_table>\n'),
          "at": ('<?xml version="1.0"?>\n<standard_area_type_table><version_number>1</version_number>'
                 '<date>2020-01-01</date></standard_area_type_table>\n'),
          "rn": ('<?xml version="1.0"?>\n<standard_region_list><version_number>1</version_number>'
                 '<date>2020-01-01</date></standard_region_list>\n')}


def cfchecks(path: Path, tmp_path: Path) -> str:
    pytest.importorskip("cfchecker", reason="cfchecker (pip) with Debian's libudunits2 (tools/setup.sh)")
    for k, v in TABLES.items():
        (tmp_path / f"{k}.xml").write_text(v)
    nc = tmp_path / (path.stem + ".nc")       # cfchecks wants the .nc suffix
    nc.write_bytes(path.read_bytes())
    exe = Path(sys.executable).with_name("cfchecks")
    cmd = [str(exe)] if exe.exists() else [sys.executable, "-m", "cfchecker.cfchecks"]
    r = subprocess.run([*cmd, "-s", tmp_path / "sn.xml", "-a", tmp_path / "at.xml", "-r", tmp_path / "rn.xml", nc],
                       capture_output=True, text=True, timeout=600, env=ENV)
    return r.stdout + r.stderr


@pytest.mark.parametrize("units", ["", '[units]\nH = "0.2 m"\ntime = "10 s"\nsize = "5 mm"\n'])
def test_a_run_file_passes_cfchecks_and_cf_xarray(tmp_path, units):
    (tmp_path / "s.toml").write_text(cli.SMALL + units)
    r = run("run", tmp_path / "s.toml", "-o", tmp_path / "o.h5")
    assert r.returncode == 0, r.stderr
    report = cfchecks(tmp_path / "o.h5", tmp_path)
    assert "ERRORS detected: 0" in report and "WARNINGS given: 0" in report, report
    xr = pytest.importorskip("xarray")
    pytest.importorskip("cf_xarray")
    with xr.open_dataset(tmp_path / "o.h5", engine="h5netcdf") as ds:
        assert ds.cf["T"].name == "time" and ds.cf["Z"].name == "z" and ds.cf["X"].name == "x"
        assert ds["size"].attrs["bounds"] == "size_bounds"
        np.testing.assert_array_equal(ds["size_bounds"][1:, 0], ds["size"][:-1])
        assert ds["mean_size"].attrs["cell_methods"].startswith("area: mean")
        for name in ("step", "cycle", "crushes", "segregation_swaps", "mixing_swaps", "snapshot_step"):
            assert ds[name].attrs["units"] == "1"
        if units:
            assert (ds["z"].attrs["units"], ds["time"].attrs["units"], ds["mean_size"].attrs["units"]) == \
                ("0.2 m", "10 s", "5 mm")


def test_units_keep_the_bits_and_a_scene_without_them_its_text(tmp_path):
    (tmp_path / "a.toml").write_text(cli.SMALL)
    (tmp_path / "b.toml").write_text(cli.SMALL + '[units]\nH = "2 m"\n')
    for n in "ab":
        assert run("run", tmp_path / f"{n}.toml", "-o", tmp_path / f"{n}.h5").returncode == 0
    a, b = grainca.open(tmp_path / "a.h5"), grainca.open(tmp_path / "b.h5")
    np.testing.assert_array_equal(a.lattice, b.lattice)
    np.testing.assert_array_equal(a.mean_size, b.mean_size)
    assert "[units]" not in a.scene_text and '[units]\nH = "2 m"' in b.scene_text
    for bad, why in (('H = "-1 m"', "a positive number and a unit"), ("H = 2", "must be a string"),
                     ('mass = "kg"', "unknown key units.mass")):
        r = check(tmp_path, cli.SMALL + f"[units]\n{bad}\n")
        assert r.returncode == 2 and why in one_error_line(r.stderr)


def test_the_sweep_index_is_named_titled_and_has_units(tmp_path):
    (tmp_path / "sw.toml").write_text('description = "D against k_s"\n[sweep.vary]\n"mixing.D" = [0.001, 0.01]\n'
                                      '"segregation.k_s" = [0.1, 0.2]\n' + cli.SMALL)
    assert run("sweep", tmp_path / "sw.toml", "-o", tmp_path / "sw", "-q").returncode == 0
    xr = pytest.importorskip("xarray")
    with xr.open_dataset(tmp_path / "sw" / "index.h5", engine="h5netcdf") as ds:
        assert ds.attrs["title"] == "D against k_s"
        assert set(ds.mean_size.dims) == {"mixing_D", "segregation_k_s", "time", "z"}
        assert ds.segregation_k_s.attrs["key"] == "segregation.k_s"
        assert ds.mean_size.attrs["units"] == "1" and ds.crushes.attrs["units"] == "1"
        assert ds.mean_size.sel(segregation_k_s=0.2, mixing_D=0.01).shape == (ds.sizes["time"], ds.sizes["z"])
