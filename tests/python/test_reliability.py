"""What a full disk, a damaged byte, a second writer or a hostile scene does
(docs/output.md, "Reliability"): never a lost or silently changed run, never a
crash or a hang. Each test here failed on b99dc05 (grainca 0.1.0 before issue 11),
but for two guards that say so in their docstrings.
"""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
import zlib
from pathlib import Path

import numpy as np
import pytest

import grainca
from _grainca_cli import HANG, ENV, one_error_line, run, running, wait_event, RECORDED

h5py = pytest.importorskip("h5py")

SCENE = RECORDED

DATA = ("time", "step", "cycle", "mean_size", "grading", "size", "z", "x", "lattice", "snapshot_time",
        "snapshot_step", "snapshots", "crushes", "segregation_swaps", "mixing_swaps")


def data(path):
    with h5py.File(path, "r") as f:
        return {k: f[k][...] for k in DATA}


def assert_same_data(path, ref):
    got = data(path)
    for k in DATA:
        assert got[k].dtype == ref[k].dtype and got[k].tobytes() == ref[k].tobytes(), k


@pytest.fixture
def reference(tmp_path):
    (tmp_path / "s.toml").write_text(SCENE)
    r = run("run", tmp_path / "s.toml", "-o", tmp_path / "ref.h5", "-q")
    assert r.returncode == 0, r.stderr
    return tmp_path / "s.toml", tmp_path / "ref.h5", data(tmp_path / "ref.h5")


# ---- a full disk ------------------------------------------------------------------

# small_disk: conftest.py

def test_a_full_disk_never_loses_a_run(reference, small_disk, tmp_path):
    """At every size from too small for the run directory to just too small for
    the output: exit 1 (never 0 with a bad file, never a signal), no OUT.h5 or
    OUT.h5.part, every checkpoint and snapshot in the run directory readable; and
    once there is space, resume gives the uninterrupted run's data bit for bit."""
    scene, ref_path, ref = reference
    full = ref_path.stat().st_size
    sizes = sorted({8, 12, 16, 24, 32, 48, 64, 96, 128, 160, 200, 256, 320, 400}
                   | {int(full / 1024 * f) for f in (0.5, 0.8, 1.0, 1.2, 1.6, 2.4, 2.6, 2.8, 3.0, 3.2, 3.5)})
    outcomes, failed_on = {}, set()
    for kib in ["full"] + sizes:
        disk = small_disk(16 if kib == "full" else kib)
        if kib == "full":  # not a byte free: even scene.toml cannot be written
            fd = os.open(disk / "filler", os.O_WRONLY | os.O_CREAT)
            with pytest.raises(OSError):
                while True:
                    os.write(fd, b"x" * 4096)
            os.close(fd)
        out = disk / "o.h5"
        r = run("run", scene, "-o", out, "-q")
        outcomes[kib] = r.returncode
        assert r.returncode in (0, 1), f"{kib} KiB: exit {r.returncode}: {r.stderr}"
        assert not (disk / "o.h5.part").exists(), kib
        if r.returncode == 0:
            assert_same_data(out, ref)
            assert not (disk / "o.h5.run").exists()
            continue
        assert "No space left on device" in r.stderr, r.stderr
        msg = one_error_line(r.stderr)
        assert not out.exists(), kib
        failed_on.add(next(n for n in ("scene.toml", "checkpoint.h5", "snapshot_", "o.h5.part") if n in msg))
        rundir = disk / "o.h5.run"
        if rundir.exists():
            for p in rundir.iterdir():
                assert not p.name.endswith(".tmp"), f"{kib} KiB: {p.name} left behind"
                if p.suffix == ".h5":
                    with h5py.File(p, "r") as f:  # whole, checksums and all
                        for k in f:
                            f[k][...]
            info = run("info", out)
            assert info.returncode == 0, f"{kib} KiB: {info.stderr}"
        # Space again: the run directory moved to a roomy disk, and resumed (or run
        # again, if not even the run directory could be made).
        room = tmp_path / f"room{kib}"
        room.mkdir()
        if rundir.exists():
            shutil.copytree(rundir, room / "o.h5.run")
            r = run("resume", room / "o.h5", "-q")
        else:
            r = run("run", scene, "-o", room / "o.h5", "-q")
        assert r.returncode == 0, f"{kib} KiB: {r.stderr}"
        assert_same_data(room / "o.h5", ref)
    # Every write path met the full disk, and the larger disks were enough.
    assert failed_on == {"scene.toml", "checkpoint.h5", "snapshot_", "o.h5.part"}, (failed_on, outcomes)
    assert 0 in outcomes.values(), outcomes


# ---- damaged bytes ----------------------------------------------------------------

def flip_chunk_byte(path, name, chunk=0):
    """Flips one byte in the middle of the stored data of a chunk of dataset `name`."""
    with h5py.File(path, "r") as f:
        info = f[name].id.get_chunk_info(chunk)
    with open(path, "r+b") as fh:
        fh.seek(info.byte_offset + info.size // 2)
        b = fh.read(1)
        fh.seek(-1, 1)
        fh.write(bytes([b[0] ^ 0x10]))


def refused(path, what):
    """Every reader refuses the file, by name: info, grainca.open, from_checkpoint, resume --end."""
    before = Path(path).read_bytes()
    r = run("info", path)
    assert r.returncode == 2 and what in one_error_line(r.stderr), r.stderr
    with pytest.raises(ValueError, match=what):
        grainca.open(path)
    with pytest.raises(ValueError, match=what):
        grainca.Simulation.from_checkpoint(path)
    r = run("resume", path, "--end", "3", "-q")
    assert r.returncode == 2 and what in one_error_line(r.stderr), r.stderr
    assert Path(path).read_bytes() == before and not Path(f"{path}.run").exists()


@pytest.mark.parametrize("name", ["mean_size", "grading", "step", "time", "crushes", "lattice", "size"])
def test_a_flipped_byte_in_any_dataset_is_refused_by_name(reference, tmp_path, name):
    _, ref_path, _ = reference
    p = tmp_path / "d.h5"
    shutil.copy(ref_path, p)
    flip_chunk_byte(p, name)
    refused(p, name)


def test_an_edited_attribute_is_refused(reference, tmp_path):
    """Attributes are cross-checked with the data: steps against the last record,
    lattice_time against steps * dt, the counters against the series."""
    _, ref_path, _ = reference
    for attr, change, what in [("steps", lambda v: v + 100, "steps"),
                               ("lattice_time", lambda v: v + 0.5, "lattice_time"),
                               ("crushes", lambda v: v + np.uint64(1), "counters"),
                               ("mixing_swaps", lambda v: v - np.uint64(1), "counters")]:
        p = tmp_path / f"{attr}.h5"
        shutil.copy(ref_path, p)
        with h5py.File(p, "r+") as f:
            f.attrs[attr] = change(f.attrs[attr])
        refused(p, what)


def test_a_flipped_byte_in_an_attribute_is_refused(reference, tmp_path):
    """In the object header (HDF5's metadata checksum) and in the scene text (its
    CRC-32: a string is kept in HDF5's global heap, which has no checksum)."""
    _, ref_path, _ = reference
    raw = ref_path.read_bytes()
    # The scene's text: one digit of a number changed, still a valid canonical scene.
    # (The text has shortest round-trip floats since issue 25: "k_s = 0.05", made 0.06.)
    k = raw.index(b"k_s = 0.05\n")
    p = tmp_path / "scene.h5"
    p.write_bytes(raw[:k + 9] + b"6" + raw[k + 10:])
    refused(p, "checksum")   # scene_crc32 or strings_crc32, whichever a reader checks first
    # The name of the root attribute "lattice_time" in the root's object header.
    k = raw.index(b"lattice_time")
    p = tmp_path / "header.h5"
    p.write_bytes(raw[:k + 3] + bytes([raw[k + 3] ^ 1]) + raw[k + 4:])
    r = run("info", p)
    assert r.returncode == 2 and "checksum" in one_error_line(r.stderr), r.stderr
    with pytest.raises(ValueError):
        grainca.open(p)
    # Any other string attribute (global heap too): one letter of a dataset's long_name.
    with h5py.File(ref_path, "r") as f:
        name = f["mean_size"].attrs["long_name"].encode()
    assert raw.count(name) == 1
    k = raw.index(name)
    p = tmp_path / "long_name.h5"
    p.write_bytes(raw[:k] + bytes([raw[k] ^ 0x20]) + raw[k + 1:])
    refused(p, "strings_crc32")


def test_a_scene_that_does_not_fit_its_lattice_is_refused(reference, tmp_path):
    _, ref_path, _ = reference
    p = tmp_path / "nx.h5"
    shutil.copy(ref_path, p)
    with h5py.File(p, "r+") as f:
        text = f.attrs["scene"].replace("nx = 400", "nx = 401")
        f.attrs["scene"] = text
        f.attrs["scene_crc32"] = np.uint32(zlib.crc32(text.encode()))
        f.attrs["strings_crc32"] = np.uint32(grainca.io.strings_crc32(f))
    refused(p, "nx")


LONGER = SCENE.replace("end = 1.5", "end = 6.0")


@pytest.mark.process
def test_a_damaged_checkpoint_falls_back_to_the_previous_one(tmp_path):
    """A flipped byte in the newest checkpoint's /mean_size (or an edited steps):
    resume warns, takes checkpoint_prev.h5 and still ends on the uninterrupted bits."""
    (tmp_path / "s.toml").write_text(LONGER)
    r = run("run", tmp_path / "s.toml", "-o", tmp_path / "ref.h5", "-q")
    assert r.returncode == 0, r.stderr
    ref = data(tmp_path / "ref.h5")
    rundir = tmp_path / "o.h5.run"
    # Held at step 100: checkpoint.h5 is step 90's, checkpoint_prev.h5 step 60's.
    with running("run", tmp_path / "s.toml", "-o", tmp_path / "o.h5", hold_at=100, json=True) as p:
        wait_event(p, "hold", 100)
        shutil.copytree(rundir, tmp_path / "frozen.run")
    for damage in ("byte", "steps"):
        case = tmp_path / damage
        case.mkdir()
        shutil.copytree(tmp_path / "frozen.run", case / "o.h5.run")
        ck = case / "o.h5.run" / "checkpoint.h5"
        if damage == "byte":
            flip_chunk_byte(ck, "mean_size")
        else:
            with h5py.File(ck, "r+") as f:
                f.attrs["steps"] = f.attrs["steps"] + 100
        r = run("info", case / "o.h5")
        assert r.returncode == 0 and "showing the previous checkpoint" in r.stdout, r.stdout + r.stderr
        with pytest.warns(grainca.io.CheckpointWarning, match="showing the previous checkpoint"):
            assert grainca.open(case / "o.h5").path.endswith("checkpoint_prev.h5")
        r = run("resume", case / "o.h5", "-q")
        assert r.returncode == 0, r.stderr
        assert "warning" in r.stderr and "checkpoint_prev.h5" in r.stderr, r.stderr
        assert_same_data(case / "o.h5", ref)


def test_files_of_0_1_0_have_no_checksums_and_still_open():
    """0.1.0 wrote contiguous datasets without Fletcher-32 and no scene_crc32: they
    are read with the cross-checks only (tests/python/test_fixtures.py resumes them).
    A guard (it held on b99dc05 too)."""
    fixture = Path(__file__).resolve().parents[1] / "fixtures" / "v0.1.0" / "coupled.h5"
    with h5py.File(fixture, "r") as f:
        assert not f["mean_size"].fletcher32 and "scene_crc32" not in f.attrs
    assert grainca.open(fixture).status == "complete"


# ---- a second writer --------------------------------------------------------------

@pytest.mark.process
def test_force_never_takes_a_live_runs_lock(tmp_path):
    (tmp_path / "s.toml").write_text(SCENE.replace("end = 1.5", "end = 500.0"))
    out = tmp_path / "o.h5"
    with running("run", tmp_path / "s.toml", "-o", out, hold_at=40, json=True) as p:
        wait_event(p, "hold", 40)  # after the checkpoint of step 30
        r = run("run", tmp_path / "s.toml", "-o", out, "--force", "-q")
        assert r.returncode == 2 and "being run by another grainca" in one_error_line(r.stderr), r.stderr
        assert p.poll() is None, "the live run was disturbed"
        p.send_signal(signal.SIGTERM)
        _, err = p.communicate(timeout=HANG)
        assert p.returncode == 3, err
    # Once no process holds it, --force discards it as before.
    assert (tmp_path / "o.h5.run").exists()
    (tmp_path / "short.toml").write_text(SCENE)
    r = run("run", tmp_path / "short.toml", "-o", out, "--force", "-q")
    assert r.returncode == 0, r.stderr
    assert not (tmp_path / "o.h5.run").exists() and grainca.open(out).time[-1] == pytest.approx(1.5)


# ---- hostile scenes ---------------------------------------------------------------

def in_subprocess(code):
    """Runs Python code in a child, so that a crash is a failed test, not a dead suite."""
    return subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=HANG, env=ENV)


def test_deeply_nested_values_are_refused(tmp_path):
    deep = tmp_path / "deep.toml"
    deep.write_text("[lattice]\nnz = " + "[" * 100000 + "]" * 100000 + "\n")
    r = run("check", deep)
    assert r.returncode == 2 and "nested more than" in one_error_line(r.stderr), r.stderr
    r = run("run", deep, "-o", tmp_path / "o.h5")
    assert r.returncode == 2 and "nested more than" in one_error_line(r.stderr), r.stderr
    assert not (tmp_path / "o.h5.run").exists()
    # Inline tables and dotted keys nest tables just as deep.
    for name, text in [("inline", "x = " + "{a = " * 100000 + "1" + "}" * 100000),
                       ("dotted", "a" + ".a" * 100000 + " = 1"), ("header", "[a" + ".a" * 100000 + "]")]:
        (tmp_path / f"{name}.toml").write_text(text + "\n")
        r = run("check", tmp_path / f"{name}.toml")
        assert r.returncode == 2 and "nested more than" in one_error_line(r.stderr), (name, r.stderr)
    code = f"""
import grainca
nested = []
for _ in range(100000):
    nested = [nested]
for load in (lambda: grainca.load_scene({str(deep)!r}),
             lambda: grainca._core.parse_scene(open({str(deep)!r}).read()),
             lambda: grainca.Simulation({{"lattice": {{"nz": nested}}}}),
             lambda: grainca._core.parse_scene({{"lattice": {{"nz": nested}}}})):
    try:
        load()
    except ValueError as e:
        assert "nested more than" in str(e), e
    else:
        raise SystemExit("accepted")
print("refused")
"""
    r = in_subprocess(code)
    assert r.returncode == 0 and "refused" in r.stdout, r.stderr[-2000:]


def test_a_scene_that_is_not_a_regular_file_is_refused_at_once(tmp_path):
    fifo = tmp_path / "fifo.toml"
    os.mkfifo(fifo)
    for path in ("/dev/zero", fifo, tmp_path):
        r = run("check", path, timeout=HANG)
        assert r.returncode == 2 and "not a regular file" in one_error_line(r.stderr), r.stderr
        with pytest.raises(ValueError, match="not a regular file"):
            grainca.load_scene(path)


def test_a_scene_file_too_large_is_refused(tmp_path):
    big = tmp_path / "big.toml"
    with open(big, "wb") as f:
        f.truncate(65 << 20)  # sparse: no disk used
    r = run("check", big)
    assert r.returncode == 2 and "at most 64 MiB" in one_error_line(r.stderr), r.stderr
    with pytest.raises(ValueError, match="at most 64 MiB"):  # scene text, as a file's attribute gives it
        grainca._core.parse_scene(" " * (65 << 20))


BASE = """
[lattice]
nz = 4
nx = 8
seed = {seed}
[time]
dt = 0.1
end = 1.0
[initial]
kind = "powerlaw"
[comminution]
k_b = {k_b}
"""


@pytest.mark.parametrize("key, seed, k_b, written", [
    ("lattice.seed", "18446744073709551615", "1", "18446744073709551615"),
    ("lattice.seed", "0x1_0000_0000_0000_0000", "1", "0x1_0000_0000_0000_0000"),
    ("lattice.seed", "-9223372036854775809", "1", "-9223372036854775809"),
    ("comminution.k_b", "1", "99999999999999999999999", "99999999999999999999999"),
])
def test_integers_beyond_64_bits_are_refused_as_written(tmp_path, key, seed, k_b, written):
    p = tmp_path / "s.toml"
    p.write_text(BASE.format(seed=seed, k_b=k_b))
    r = run("check", p)
    msg = one_error_line(r.stderr)
    assert r.returncode == 2 and key in msg and written in msg, r.stderr
    with pytest.raises(ValueError, match=written):
        grainca.load_scene(p)
    # The largest that fits is taken as written.
    p.write_text(BASE.format(seed="9223372036854775807", k_b="1"))
    assert grainca.load_scene(p)["lattice"]["seed"] == 9223372036854775807


def test_nz_beyond_64_bits_is_reported_as_written(tmp_path):
    p = tmp_path / "s.toml"
    p.write_text(BASE.format(seed=1, k_b=1).replace("nz = 4", "nz = 9223372036854775808"))
    r = run("check", p)
    assert r.returncode == 2 and "(got 9223372036854775808)" in one_error_line(r.stderr), r.stderr


def test_bidisperse_small_above_large_is_refused():
    scene = {"lattice": {"nz": 4, "nx": 8}, "time": {"dt": 0.1, "end": 1.0},
             "initial": {"kind": "bidisperse", "small": 2.0, "large": 1.0}}
    with pytest.raises(ValueError, match="initial.small must be <= initial.large"):
        grainca.validate_scene(scene)


# ---- a refused resume -------------------------------------------------------------

# Crushing makes fines, and segregation's rate grows with s / sbar: with the literal
# conversion the run is possible to t = 0.2 and impossible later (p > 1 at step 85).
TOO_FAST_LATER = """
[lattice]
nz = 20
nx = 200
seed = 1
[time]
dt = 0.01
end = 0.2
[initial]
kind = "powerlaw"
alpha = -2
[comminution]
k_b = 50
beta = 0.3
[segregation]
k_s = 0.4
substeps = "off"   # the strict mode: refuse when c outgrows dt instead of sub-stepping
[rates]
conversion = "literal"
"""


def test_a_refused_resume_changes_nothing(tmp_path):
    (tmp_path / "s.toml").write_text(TOO_FAST_LATER)
    out = tmp_path / "d.h5"
    r = run("run", tmp_path / "s.toml", "-o", out, "-q")
    assert r.returncode == 0, r.stderr
    before = out.read_bytes()
    r = run("resume", out, "--end", "5", "-q")
    assert r.returncode == 2 and "segregation" in one_error_line(r.stderr), r.stderr
    assert out.read_bytes() == before and not (tmp_path / "d.h5.run").exists()
    r = run("resume", out, "-q")
    assert r.returncode == 0 and "already complete" in r.stderr, r.stderr
    r = run("info", out)
    assert r.returncode == 0 and "unfinished" not in r.stdout


# ---- smaller cases ----------------------------------------------------------------

@pytest.mark.process
def test_sigterm_from_the_first_instant_is_a_checkpoint(tmp_path):
    """A SIGTERM as soon as the process catches it (before the scene is even read)
    is exit 3 with a resumable run, or, if it lands while the scene is being read,
    exit 3 with nothing written (the same command then runs it). A regression guard,
    not a fix: this held on b99dc05 too. Before main() runs, while the loader maps
    grainca's 40 shared libraries (17 to 90 ms on the loaded test machine), a SIGTERM
    still kills it."""
    (tmp_path / "s.toml").write_text(SCENE)
    with running("run", tmp_path / "s.toml", "-o", tmp_path / "o.h5", "-q") as p:
        status = Path(f"/proc/{p.pid}/status")
        # Wait until the process catches SIGTERM (bit 15 of SigCgt), then send it.
        for _ in range(100000):
            caught = [ln for ln in status.read_text().splitlines() if ln.startswith("SigCgt:")]
            if caught and int(caught[0].split()[1], 16) & (1 << (signal.SIGTERM - 1)):
                break
        p.send_signal(signal.SIGTERM)
        _, err = p.communicate(timeout=HANG)
    assert p.returncode in (3, 0), err  # 0: it finished before the signal arrived
    if p.returncode == 3 and "nothing was written" in err:
        assert not (tmp_path / "o.h5.run").exists(), err
        r = run("run", tmp_path / "s.toml", "-o", tmp_path / "o.h5", "-q")
        assert r.returncode == 0, r.stderr
    elif p.returncode == 3:
        r = run("resume", tmp_path / "o.h5", "-q")
        assert r.returncode == 0, r.stderr


@pytest.mark.process
def test_a_series_too_large_for_memory_is_warned_of(tmp_path):
    (tmp_path / "s.toml").write_text("""
[lattice]
nz = 2000
nx = 2
[time]
dt = 0.01
end = 100000.0
[initial]
kind = "powerlaw"
[mixing]
D = 0.001
[output]
every = 0.01
""")
    with running("run", tmp_path / "s.toml", "-o", tmp_path / "o.h5", "-q") as p:
        line = p.stderr.readline()
        assert line.startswith("grainca: warning: [output] every gives 10000002 records"), line
        assert "GB of memory" in line


def test_python_run_and_threads_refuse_bad_values():
    sim = grainca.Simulation({"lattice": {"nz": 4, "nx": 8}, "time": {"dt": 0.1, "end": 1.0},
                              "initial": {"kind": "powerlaw"}, "mixing": {"D": 0.01}}, threads=1)
    with pytest.raises(ValueError, match="until"):
        sim.run(until=-1)
    for n in (2**70, 0, True):
        with pytest.raises(ValueError, match="threads"):
            grainca.Simulation(sim.scene, threads=n)
        with pytest.raises(ValueError, match="threads"):
            sim.threads = n
