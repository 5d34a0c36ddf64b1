"""No bad input gets through: the same bad scenes and bad files, from Python and from
the executable. The executable exits with code 2 and one line naming the problem,
the same message Python raises; it dumps no core, and leaves no output behind."""

from __future__ import annotations

import shutil
import subprocess
import zlib

import numpy as np
import pytest

import grainca
import grainca.io as grainca_io
from _grainca_cli import one_error_line, run, tree

h5py = pytest.importorskip("h5py")

GOOD = """
[lattice]
nz = 6
nx = 20
seed = 2
[time]
dt = 0.05
end = 1.0
[initial]
kind = "powerlaw"
[comminution]
beta = 0.3
[mixing]
D = 0.001
[output]
snapshots = [0.5]
"""


def edit(old: str, new: str) -> str:
    assert old in GOOD
    return GOOD.replace(old, new)


# (id, scene text, what the message must name)
BAD_SCENES = [
    ("empty file", "", "missing table [lattice]"),
    ("not TOML", "[lattice\nnz = 3", "not valid TOML"),
    ("binary junk", "\x00\x01\x02garbage\xff", "not valid TOML"),
    ("missing table", GOOD.replace("[time]\ndt = 0.05\nend = 1.0\n", ""), "missing table [time]"),
    ("missing time.end", edit("end = 1.0\n", ""), "time.end is required"),
    ("wrong type", edit("nz = 6", 'nz = "six"'), "lattice.nz must be an integer"),
    ("float for integer", edit("nz = 6", "nz = 6.0"), "lattice.nz must be an integer"),
    ("table as value", edit("seed = 2", "seed = {a = 1}"), "lattice.seed must be an integer"),
    ("unknown key", edit("seed = 2", "seed = 2\nsede = 3"), "unknown key lattice.sede"),
    ("unknown table", GOOD + "\n[mixingg]\nD = 1\n", "unknown table [mixingg]"),
    ("nz = 0", edit("nz = 6", "nz = 0"), "lattice.nz must be in 1.."),
    ("negative nx", edit("nx = 20", "nx = -20"), "lattice.nx must be in 1.."),
    ("negative rate", edit("beta = 0.3", "beta = 0.3\nk_b = -1"), "comminution.k_b must be >= 0"),
    ("negative dt", edit("dt = 0.05", "dt = -0.05"), "time.dt must be > 0"),
    ("NaN", edit("dt = 0.05", "dt = nan"), "time.dt must be finite"),
    ("infinity", edit("end = 1.0", "end = inf"), "time.end must be finite"),
    ("NaN in a list", edit("snapshots = [0.5]", "snapshots = [0.5, nan]"), "output.snapshots must hold finite"),
    ("negative snapshot", edit("snapshots = [0.5]", "snapshots = [-1.0]"), "output.snapshots must hold times >= 0"),
    ("bad choice", edit('kind = "powerlaw"', 'kind = "fractal"'), "initial.kind must be one of"),
    ("fraction above 1", edit('kind = "powerlaw"', 'kind = "bidisperse"\nfraction_small = 1.5'),
     "initial.fraction_small must be <= 1"),
    ("wrong schema", "schema = 2\n" + GOOD, "schema must be the integer 1"),
    ("probability above 1 (literal, comminution)",
     edit("beta = 0.3", "beta = 0.3\nk_b = 30") + '[rates]\nconversion = "literal"\n',
     "comminution: with rates.conversion = \"literal\", p = k_b*|gdot|*dt = 1.5 > 1; the largest admissible time.dt"),
    ("probability above 1 (literal, mixing)",
     edit("D = 0.001", "D = 1.0") + '[rates]\nconversion = "literal"\n', "mixing: with rates.conversion = \"literal\""),
    ("segregation too fast for dt (strict)", edit("[mixing]\nD = 0.001", "[segregation]\nk_s = 50\nsubsteps = \"off\""),
     "segregation"),
    ("c_max out of range", edit("[mixing]\nD = 0.001", "[segregation]\nc_max = 2.5"), "segregation.c_max must be <= 2"),
    ("probability one (literal, mixing)", edit("D = 0.001", "D = 0.5555555555555555") + '[rates]\nconversion = "literal"\n',
     "p = D*dt/dz^2 = 1 must be < 1"),
    ("cycles with mixing", GOOD + "[cycles]\ncount = 3\n", "[cycles] is for closed systems"),
    ("array without lattice", edit('kind = "powerlaw"', 'kind = "array"'), "initial.kind = \"array\" needs a lattice"),
    ("shear profile length", GOOD + "[shear]\nprofile = [1.0, 2.0]\n", "shear.profile must hold lattice.nz = 6"),
]


@pytest.mark.parametrize("name,text,expect", BAD_SCENES, ids=[b[0] for b in BAD_SCENES])
def test_bad_scene_python_and_executable_agree(tmp_path, name, text, expect):
    scene = tmp_path / "bad.toml"
    scene.write_bytes(text.encode("utf-8", "surrogateescape"))
    with pytest.raises(ValueError) as e:
        grainca.Simulation(scene)
    message = str(e.value)
    assert expect in message
    before = tree(tmp_path)
    for args in (("run", scene, "-o", tmp_path / "out.h5"), ("check", scene)):
        r = run(*args)
        assert r.returncode == 2, (args, r.stderr)
        assert one_error_line(r.stderr) == message
        assert tree(tmp_path) == before  # no output, no run directory, nothing changed


def test_good_scene_is_good_on_both_sides(tmp_path):
    scene = tmp_path / "good.toml"
    scene.write_text(GOOD)
    r = run("check", scene)
    assert r.returncode == 0, r.stderr
    assert grainca._core.parse_scene(r.stdout) == grainca.validate_scene(scene)


@pytest.mark.parametrize("args,expect", [
    (("frobnicate",), "unknown command"),
    (("run",), "run needs one scene file"),
    (("run", "GOOD"), "run needs an output file"),
    (("run", "GOOD", "-o", "OUT", "--threads", "0"), "--threads needs a whole number"),
    (("run", "GOOD", "-o", "OUT", "--threads", "two"), "--threads needs a whole number"),
    (("run", "GOOD", "-o", "OUT", "--bogus"), "unknown option --bogus"),
    (("run", "GOOD", "-o", "OUT", "--end", "3"), "--end is for resume"),
    (("run", "MISSING", "-o", "OUT"), "missing.toml does not exist"),
    (("run", "GOOD", "-o", "NODIR/out.h5"), "does not exist"),
    (("resume", "OUT", "--end", "nan"), "--end needs a finite number"),
    (("resume", "OUT"), "nothing to resume"),
    (("info", "OUT"), "no such file"),
    # each command takes its own options, and says whose an option of another one is
    (("resume", "OUT", "-o", "OUT"), "-o is for run and sweep, not resume (see grainca resume --help)"),
    (("check", "GOOD", "--threads", "2"), "--threads is for run, resume and sweep, not check"),
    (("sweep", "GOOD", "-o", "OUT", "--force"), "--force is for run, not sweep"),
    (("-q", "run", "GOOD", "-o", "OUT"), "-q goes after the command: grainca run ... -q"),
    (("run", "GOOD", "GOOD", "-o", "OUT"), "run takes one scene file, not also"),
    (("sweep", "GOOD", "-o", "OUT", "--plan", "--index-only"), "--plan excludes --index-only"),
    (("run", "GOOD", "-o", "OUT", "--progress-format", "yaml"), "--progress-format is line or json"),
    (("run", "GOOD", "-o", "OUT", "--checkpoint-interval", "-1"), "--checkpoint-interval must be >= 0"),
    (("run", "GOOD", "-o", "OUT", "--threads"), "--threads"),
    ((), "no command"),
])
def test_bad_command_lines(tmp_path, args, expect):
    (tmp_path / "good.toml").write_text(GOOD)
    subst = {"GOOD": tmp_path / "good.toml", "MISSING": tmp_path / "missing.toml", "OUT": tmp_path / "out.h5",
             "NODIR/out.h5": tmp_path / "nodir" / "out.h5"}
    before = tree(tmp_path)
    r = run(*[subst.get(a, a) for a in args])
    assert r.returncode == 2, r.stderr
    assert expect in one_error_line(r.stderr)
    assert tree(tmp_path) == before


# ---- bad files ---------------------------------------------------------------

@pytest.fixture(scope="module")
def good_file(tmp_path_factory):
    d = tmp_path_factory.mktemp("good")
    (d / "good.toml").write_text(GOOD)
    r = run("run", d / "good.toml", "-o", d / "good.h5")
    assert r.returncode == 0, r.stderr
    (d / "other.toml").write_text(GOOD.replace("seed = 2", "seed = 3"))
    assert run("run", d / "other.toml", "-o", d / "other.h5").returncode == 0
    return d


def as_checkpoint(src, dst):
    shutil.copyfile(src, dst)
    with h5py.File(dst, "r+") as f:
        f.attrs["status"] = "checkpoint"
        if "strings_crc32" in f.attrs:  # an honest edit keeps the string checksum true
            f.attrs["strings_crc32"] = np.uint32(grainca_io.strings_crc32(f))


def make_bad(kind, good, d):
    """Lays out a bad file `d/bad.h5` (or its run directory); returns what the message must name."""
    bad = d / "bad.h5"
    if kind == "empty file":
        bad.write_bytes(b"")
        return "empty file"
    if kind == "random bytes":
        bad.write_bytes(np.random.default_rng(5).bytes(3000))
        return "not an HDF5 file"
    if kind == "truncated HDF5":
        data = (good / "good.h5").read_bytes()
        bad.write_bytes(data[: len(data) // 2])
        return "truncated or corrupt"
    if kind == "HDF5 from elsewhere":
        with h5py.File(bad, "w") as f:
            f["x"] = np.arange(3)
        return "not one written by grainca"
    if kind == "corrupt lattice":
        shutil.copyfile(good / "good.h5", bad)
        with h5py.File(bad, "r") as f:
            info = f["lattice"].id.get_chunk_info(0)
        raw = bytearray(bad.read_bytes())
        raw[info.byte_offset + info.size // 2] ^= 0xFF
        bad.write_bytes(bytes(raw))
        return "/lattice cannot be read"
    if kind == "scene edited in the file":
        shutil.copyfile(good / "good.h5", bad)
        with h5py.File(bad, "r+") as f:
            f.attrs["scene"] = text = f.attrs["scene"].replace("nx = 20", "nx = 21")
            # Its checksum too (test_reliability.py shows an edit without it refused).
            f.attrs["scene_crc32"] = np.uint32(zlib.crc32(text.encode()))
            f.attrs["strings_crc32"] = np.uint32(grainca_io.strings_crc32(f))
        return "/lattice is 6 x 20, which does not fit the scene"
    if kind == "checkpoint from another scene":
        run_dir = d / "bad.h5.run"
        run_dir.mkdir()
        (run_dir / "scene.toml").write_text(grainca._core.scene_text(GOOD))
        as_checkpoint(good / "other.h5", run_dir / "checkpoint.h5")
        return "is from another scene than"
    if kind == "truncated checkpoints":
        run_dir = d / "bad.h5.run"
        run_dir.mkdir()
        (run_dir / "scene.toml").write_text(grainca._core.scene_text(GOOD))
        as_checkpoint(good / "good.h5", run_dir / "checkpoint.h5")
        for name in ("checkpoint.h5", "checkpoint_prev.h5"):
            data = (run_dir / "checkpoint.h5").read_bytes() if name == "checkpoint.h5" else data
            (run_dir / name).write_bytes(data[:1500])
        return "truncated or corrupt"
    raise AssertionError(kind)


BAD_FILES = ["empty file", "random bytes", "truncated HDF5", "HDF5 from elsewhere", "corrupt lattice",
             "scene edited in the file", "checkpoint from another scene", "truncated checkpoints"]


@pytest.mark.parametrize("kind", BAD_FILES)
def test_bad_file_resume_and_info_exit_2_and_change_nothing(good_file, tmp_path, kind):
    expect = make_bad(kind, good_file, tmp_path)
    before = tree(tmp_path)
    for args in (("resume", tmp_path / "bad.h5"), ("resume", tmp_path / "bad.h5", "--end", 5),
                 ("info", tmp_path / "bad.h5")):
        r = run(*args)
        if kind == "checkpoint from another scene" and args[0] == "info":
            continue  # info shows what the run directory holds; it does not judge it
        assert r.returncode == 2, (args, r.stdout, r.stderr)
        assert expect in one_error_line(r.stderr), args
        assert tree(tmp_path) == before, args


@pytest.mark.parametrize("kind", BAD_FILES)
def test_bad_file_python_raises(good_file, tmp_path, kind):
    make_bad(kind, good_file, tmp_path)
    before = tree(tmp_path)
    with pytest.raises(ValueError):
        sim = grainca.Simulation.from_checkpoint(tmp_path / "bad.h5")
        # A file h5py can read but whose scene does not fit: refused by the scene check
        # or by the engine's lattice check (the executable's own checks are stricter).
        sim.run(steps=1)
        pytest.fail("accepted")
    assert tree(tmp_path) == before


def test_run_over_existing_run_directory_is_refused(good_file, tmp_path):
    (tmp_path / "out.h5.run").mkdir()
    (tmp_path / "out.h5.run" / "scene.toml").write_text("precious")
    before = tree(tmp_path)
    r = run("run", good_file / "good.toml", "-o", tmp_path / "out.h5")
    assert r.returncode == 2 and "unfinished run" in one_error_line(r.stderr)
    assert tree(tmp_path) == before
    # --force with a bad scene still changes nothing.
    (tmp_path / "bad.toml").write_text(GOOD.replace("nz = 6", "nz = 0"))
    before = tree(tmp_path)
    r = run("run", tmp_path / "bad.toml", "-o", tmp_path / "out.h5", "--force")
    assert r.returncode == 2 and tree(tmp_path) == before


def test_segregation_too_fast_mid_run_leaves_nothing(tmp_path):
    # Strict fixed steps: crushing makes some cells ever smaller than their row mean, until
    # segregation's c = rate*dt passes 2 partway through the run: bad input found late.
    text = """
[lattice]
nz = 16
nx = 200
seed = 1
[time]
dt = 0.05
end = 200.0
[initial]
kind = "powerlaw"
[comminution]
beta = 0.5
[segregation]
k_s = 0.5
"""
    (tmp_path / "s.toml").write_text(text + 'substeps = "off"\n')
    before = tree(tmp_path)
    r = run("run", tmp_path / "s.toml", "-o", tmp_path / "out.h5")
    assert r.returncode == 2, r.stderr
    assert "segregation" in one_error_line(r.stderr)
    assert tree(tmp_path) == before
    # By default the same run splits those steps into sub-steps and finishes.
    (tmp_path / "s.toml").write_text(text)
    r = run("run", tmp_path / "s.toml", "-o", tmp_path / "out.h5")
    assert r.returncode == 0, r.stderr
    out = grainca.open(tmp_path / "out.h5")
    assert out.time[-1] == 200.0 and out.segregation_substeps > out.steps
