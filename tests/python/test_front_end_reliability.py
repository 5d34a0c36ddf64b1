"""What the Python front ends do when things go wrong (docs/output.md, "Reliability"):
`python -m grainca` (a run, plot, fit, --model continuum), grainca.run, grainca.open and
the continuum's writer. A signal is a checkpoint and exit 3, as for the executable; a
full disk is one line, exit 1, and no half-written file; a damaged or hostile file is one
line (ValueError naming the file), never a traceback, a hang or a crash. Each test failed
on 2626d87 (the commit before issue 24's Python half), which its docstring says how.
"""

from __future__ import annotations

import errno
import os
import shutil
import signal
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import grainca
import _grainca_cli as cli
from _grainca_cli import ENV, HANG, assert_identical, hold_env, one_error_line, run, running, wait_for

h5py = pytest.importorskip("h5py")

HOLD_STEP = 50   # the signal tests hold the run there (GRAINCA_HOLD_AT_STEP), half-way to SMALL's end

# Two sizes, segregation and mixing, records and a snapshot: a fraction of a second, and
# a continuum can solve it.
SMALL = """
description = "front-end reliability"
[lattice]
nz = 8
nx = 200
seed = 7
[time]
dt = 0.01
end = 1.0
[initial]
kind = "bidisperse"
small = 0.5
large = 1.0
[segregation]
k_s = 0.5
[mixing]
D = 0.002
[output]
every = 0.1
snapshots = [0.5]
"""

PNG_END = b"IEND\xaeB`\x82"   # the last chunk of every whole PNG


def python(*args, timeout=HANG, env=ENV, **kw):
    return subprocess.run([sys.executable, *map(str, args)], capture_output=True, text=True, timeout=timeout,
                          stdin=subprocess.DEVNULL, env=env, **kw)


def no_traceback(stderr: str) -> None:
    assert "Traceback" not in stderr and "Error:" not in stderr.replace("grainca: error:", ""), stderr


@pytest.fixture(scope="module")
def small(tmp_path_factory):
    d = tmp_path_factory.mktemp("small")
    (d / "small.toml").write_text(SMALL)
    r = run("run", d / "small.toml", "-o", d / "small.h5", "--threads", 1)
    assert r.returncode == 0, r.stderr
    return d / "small.toml", d / "small.h5"


def interrupted_then_resumed(out: Path, ref: Path) -> None:
    """The checkpoint is of the step the run was held at when the signal came (nothing
    lost), no process holds the run any more, and resuming it gives the uninterrupted
    run's bytes."""
    ck = grainca.open(out)
    assert ck.status == "checkpoint" and ck.steps == HOLD_STEP, ck.steps
    r = run("resume", out, "--threads", 1)
    assert r.returncode == 0, r.stderr   # exit 2 "being run by another grainca process" if a child kept it
    assert_identical(out, ref)


def _default_signals():
    # An ignored signal is inherited across exec: under `nohup` (or a CI runner that ignores
    # SIGHUP) the front end would rightly keep ignoring SIGHUP, and the test of its own
    # handling would wait for an exit that never comes. Start it as a shell would.
    for sig in (signal.SIGHUP, signal.SIGTERM, signal.SIGINT):
        signal.signal(sig, signal.SIG_DFL)


def started(argv, tmp_path, env=ENV):
    """A Python front end started with `argv`, whose executable holds at HOLD_STEP and says
    so in a file (GRAINCA_HOLD_NOTIFY): the front end reads the executable's stderr itself."""
    notify = tmp_path / "held.json"
    proc = subprocess.Popen([sys.executable, *map(str, argv)], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            stdin=subprocess.DEVNULL, text=True, env=hold_env(HOLD_STEP, notify=notify, env=env),
                            start_new_session=True, preexec_fn=_default_signals)
    return proc, notify


# ---- signals ----------------------------------------------------------------------

@pytest.mark.process
@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGHUP])
def test_sigterm_or_sighup_to_python_m_grainca_is_a_checkpoint_and_exit_3(small, tmp_path, sig):
    """On 2626d87 Python died of the signal (143, 129) and its child, re-parented,
    kept the lock until SIGPIPE killed it: no checkpoint of the step it was at."""
    scene, ref = small
    out = tmp_path / "o" / "small.h5"
    proc, held = started(["-m", "grainca", scene, "-o", out.parent, "--threads", "1"], tmp_path)
    with running(popen=proc):
        assert wait_for(held, proc), proc.communicate()
        proc.send_signal(sig)
        stdout, stderr = proc.communicate(timeout=HANG)
    assert proc.returncode == 3, stdout + stderr
    no_traceback(stderr)
    assert stderr.splitlines()[-1].startswith("grainca: interrupted; checkpoint written; the same command "
                                              "continues: python -m grainca"), stderr
    interrupted_then_resumed(out, ref)


SCRIPT = """
import signal, sys
import grainca
if sys.argv[3] == "own":
    signal.signal(signal.SIGTERM, lambda signum, frame: print("own handler", signum, flush=True))
try:
    grainca.run(sys.argv[1], sys.argv[2], threads=1, progress=False)
except KeyboardInterrupt as e:
    print("KeyboardInterrupt:", e)
    sys.exit(5)
print("finished")
"""


@pytest.mark.process
@pytest.mark.parametrize("handler", ["default", "own"])
def test_sigterm_to_a_script_in_grainca_run_waits_for_the_checkpoint(small, tmp_path, handler):
    """A script in grainca.run: the signal is passed on, and once the executable has
    written its checkpoint the script exits 3, or, with a SIGTERM handler of its own,
    that handler runs and grainca.run raises KeyboardInterrupt (the run did not finish).
    On 2626d87 the script died of SIGTERM (143), or with its own handler waited while
    the executable, never told, held for ever."""
    scene, ref = small
    (tmp_path / "script.py").write_text(SCRIPT)
    out = tmp_path / "cut.h5"
    proc, held = started([tmp_path / "script.py", scene, out, handler], tmp_path)
    with running(popen=proc):
        assert wait_for(held, proc), proc.communicate()
        proc.send_signal(signal.SIGTERM)
        stdout, stderr = proc.communicate(timeout=HANG)
    no_traceback(stderr)
    if handler == "default":
        assert proc.returncode == 3, stdout + stderr
        assert stderr.strip().splitlines() == [f"grainca: {out}: interrupted by SIGTERM; a checkpoint was written: "
                                               f"grainca.resume({str(out)!r}) continues"], stderr
    else:
        assert proc.returncode == 5, stdout + stderr
        assert stdout.splitlines()[0] == f"own handler {int(signal.SIGTERM)}", stdout
        assert stdout.splitlines()[1].startswith(f"KeyboardInterrupt: {out}: interrupted by SIGTERM"), stdout
    interrupted_then_resumed(out, ref)


BLOCK_IMPORT = """
import signal, sys

class Block:
    # stops the first import of grainca._core until SIGINT arrives: Python is then
    # importing the package that `python -m grainca` starts with
    def find_spec(self, name, path=None, target=None):
        if name == "grainca._core":
            sys.meta_path.remove(self)
            print("importing grainca._core", file=sys.stderr, flush=True)
            signal.pause()
        return None

sys.meta_path.insert(0, Block())
"""


@pytest.mark.process
def test_ctrl_c_while_python_m_grainca_imports_is_one_line(tmp_path, small):
    """On 2626d87: a KeyboardInterrupt traceback through runpy and the package's imports."""
    (tmp_path / "hook").mkdir()
    (tmp_path / "hook" / "sitecustomize.py").write_text(BLOCK_IMPORT)
    env = dict(ENV, PYTHONPATH=os.pathsep.join([str(tmp_path / "hook")] + [p for p in [ENV.get("PYTHONPATH")] if p]))
    proc = subprocess.Popen([sys.executable, "-m", "grainca", "plot", small[1], "-o", tmp_path / "figs"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, stdin=subprocess.DEVNULL, text=True,
                            env=env, start_new_session=True)
    with running(popen=proc):
        assert proc.stderr.readline() == "importing grainca._core\n"
        proc.send_signal(signal.SIGINT)
        stdout, stderr = proc.communicate(timeout=HANG)
    assert stderr == "grainca: interrupted\n" and stdout == ""
    assert proc.returncode in (130, -signal.SIGINT)   # Python ends by SIGINT after an uncaught KeyboardInterrupt
    assert not (tmp_path / "figs").exists()


# ---- a full disk ------------------------------------------------------------------

def whole_files_only(d: Path) -> None:
    """No temporary file left, and every PNG whole (its IEND chunk at the end)."""
    for p in d.rglob("*"):
        assert ".part" not in p.name, f"{p.name} left behind"
        if p.suffix == ".png":
            data = p.read_bytes()
            assert data[:8] == b"\x89PNG\r\n\x1a\n" and data.endswith(PNG_END), f"{p.name} is not whole"


def disk_full(stderr: str) -> str:
    """The one line of a write that met a full disk: "cannot write FILE: No space left on device"."""
    msg = one_error_line(stderr)
    assert msg.startswith("cannot write ") and "No space left on device" in msg, msg
    return msg


def sizes_around(*kib: float):
    """tmpfs sizes (KiB) for files of these sizes written in turn: nothing free, half of
    each file's room, just short of and just past each one's end, and room for all."""
    ends = np.cumsum(kib)
    starts = np.concatenate([[0.0], ends[:-1]])
    steps = [4, int(2 * ends[-1]) + 64]
    for a, b in zip(starts, ends):
        steps += [int((a + b) / 2), int(b * 0.97), int(b * 1.03) + 8]
    return sorted({max(4, s) for s in steps})


def test_the_continuum_on_a_full_disk_is_one_line_and_no_half_file(small, tmp_path, small_disk):
    """python -m grainca SCENE --model continuum (ContinuumResult.write, then the figure).
    On 2626d87 HDF5 met the full disk inside h5py: "Can't decrement id ref count", then
    a segmentation fault (exit 139)."""
    scene, _ = small
    roomy = tmp_path / "roomy"
    r = python("-m", "grainca", scene, "--model", "continuum", "-o", roomy)
    assert r.returncode == 0, r.stderr
    h5, png = (roomy / "small.h5").stat().st_size, (roomy / "small.png").stat().st_size
    failed_on, outcomes = set(), {}
    h5, png = h5 / 1024, png / 1024
    for kib in sorted({4, int(h5 / 2), int(h5 + png / 2), int(2 * (h5 + png)) + 64}):
        disk = small_disk(kib)
        r = python("-m", "grainca", scene, "--model", "continuum", "-o", disk)
        outcomes[kib] = r.returncode
        assert r.returncode in (0, 1), f"{kib} KiB: exit {r.returncode}: {r.stderr}"
        no_traceback(r.stderr)
        whole_files_only(disk)
        if (disk / "small.h5").exists():   # whole, and the roomy disk's file byte for byte
            assert (disk / "small.h5").read_bytes() == (roomy / "small.h5").read_bytes()
        if r.returncode == 1:
            msg = disk_full(r.stderr)
            failed_on.add("small.png" if "small.png" in msg else "small.h5")
            assert "small.h5" in msg or (disk / "small.h5").exists(), msg
    assert failed_on == {"small.h5", "small.png"} and 0 in outcomes.values(), outcomes


def test_continuum_result_write_on_a_full_disk_raises_oserror_naming_the_file(small, tmp_path, small_disk):
    """In a child process, as on 2626d87 it died of a segmentation fault."""
    scene, _ = small
    code = f"""
import errno, sys
from grainca import continuum
res = continuum.solve({str(scene)!r}, [0.0, 0.5, 1.0])
try:
    res.write(sys.argv[1])
except OSError as e:
    print("OSError", e.errno == errno.ENOSPC, e)
else:
    print("written")
"""
    outcomes = set()
    for kib in (4, 16, 32, 400):
        disk = small_disk(kib)
        r = python("-c", code, disk / "c.h5")
        assert r.returncode == 0, f"{kib} KiB: exit {r.returncode}: {r.stderr}"
        no_traceback(r.stderr)
        whole_files_only(disk)
        if r.stdout.startswith("OSError"):
            assert r.stdout.startswith(f"OSError True [Errno {errno.ENOSPC}] cannot write {disk / 'c.h5'}: "), r.stdout
            assert not (disk / "c.h5").exists()
        else:
            assert grainca.open(disk / "c.h5").status == "complete"
        outcomes.add(r.stdout.split()[0])
    assert outcomes == {"OSError", "written"}


def test_plot_on_a_full_disk_is_one_line_and_no_half_png(small, tmp_path, small_disk, capsys):
    """On 2626d87 a 51-line traceback, and a truncated PNG left."""
    from grainca.__main__ import main

    _, h5 = small
    assert main(["plot", str(h5), "-o", str(tmp_path / "roomy")]) == 0
    pngs = sorted((tmp_path / "roomy").iterdir())
    capsys.readouterr()
    outcomes = {}
    for kib in sizes_around(*(p.stat().st_size / 1024 for p in pngs)):
        disk = small_disk(kib)
        code = main(["plot", str(h5), "-o", str(disk)])
        err = capsys.readouterr().err
        outcomes[kib] = code
        assert code in (0, 1), f"{kib} KiB: exit {code}: {err}"
        whole_files_only(disk)
        if code == 1:
            disk_full(err)
        else:
            assert sorted(p.name for p in disk.iterdir()) == [p.name for p in pngs]
    assert set(outcomes.values()) == {0, 1}, outcomes


def test_python_m_grainca_on_a_full_disk_keeps_the_run_and_leaves_no_half_png(small, tmp_path, small_disk, capsys):
    """The run's file fits but its figure does not: one line (the file is complete, and how
    to draw it), exit 1. On 2626d87 a 48-line traceback while drawing, and a truncated PNG."""
    from grainca.__main__ import main

    scene, h5 = small
    assert main([str(scene), "-o", str(tmp_path / "roomy"), "--threads", "1"]) == 0
    png = (tmp_path / "roomy" / "small.png").stat().st_size
    capsys.readouterr()
    outcomes, failed_on_png = {}, False
    for kib in sizes_around(h5.stat().st_size / 1024, png / 1024):
        disk = small_disk(kib)
        code = main([str(scene), "-o", str(disk), "--threads", "1"])
        err = capsys.readouterr().err
        outcomes[kib] = code
        assert code in (0, 1), f"{kib} KiB: exit {code}: {err}"
        no_traceback(err)
        whole_files_only(disk)
        if (disk / "small.h5").exists():
            assert_identical(disk / "small.h5", h5)
        if code == 1:   # the executable's own line (it held before), or the figure's
            msg = one_error_line(err)
            assert "No space left on device" in msg, msg
            if "small.png" in msg:
                assert msg.startswith(f"cannot write {disk / 'small.png'}: ") and \
                    f"{disk / 'small.h5'} is complete" in msg, msg
                failed_on_png = True
    assert set(outcomes.values()) == {0, 1} and failed_on_png, outcomes


@pytest.fixture(scope="module")
def fitted(small):
    """A quick fit (the continuum, no CA check) of SMALL's own file."""
    scene, h5 = small
    return grainca.fit(scene, h5, {"segregation.k_s": (0.1, 2.0)}, model="continuum", check_seeds=0)


def test_a_fit_written_on_a_full_disk_leaves_no_half_file(fitted, tmp_path, small_disk):
    """FitResult.write_scene and .figure: OSError naming the file, nothing half-written.
    On 2626d87 a truncated PNG, or a .toml.part, was left."""
    fitted.write_scene(tmp_path / "f.toml")
    fitted.figure(tmp_path / "f.png")
    need = (tmp_path / "f.png").stat().st_size / 1024
    outcomes = set()
    for kib in sorted({4, 8, int(need * 0.3), int(need * 0.7), int(need * 1.5) + 16}):
        disk = small_disk(kib)
        for write, name in ((fitted.write_scene, "f.toml"), (fitted.figure, "f.png")):
            try:
                write(disk / name)
                outcomes.add("written")
            except OSError as e:
                assert e.errno == errno.ENOSPC and e.strerror.startswith(f"cannot write {disk / name}: "), e
                assert not (disk / name).exists()
                outcomes.add("refused")
            whole_files_only(disk)
    assert outcomes == {"written", "refused"}


def test_python_m_grainca_fit_on_a_full_disk_is_one_line_and_writes_none_of_its_files(small, tmp_path,
                                                                                       small_disk):
    """The fitted scene fits on the disk, the figure does not: none of the three files is
    left (they are renamed into place together). On 2626d87 a traceback, exit 1, and the
    .toml written beside a truncated or empty PNG."""
    scene, h5 = small
    disk = small_disk(16)
    r = python("-m", "grainca", "fit", scene, h5, "--param", "segregation.k_s=0.1:2", "--model", "continuum",
               "--check-seeds", "0", "-o", disk)
    assert r.returncode == 1, r.stdout + r.stderr
    no_traceback(r.stderr)
    assert disk_full(r.stderr).startswith(f"cannot write {disk}/small_fit.png"), r.stderr
    assert list(disk.iterdir()) == []


# ---- damaged and hostile files ------------------------------------------------------

def flip_chunk_byte(path, name, chunk=0):
    """Flips one byte in the middle of the stored data of a chunk of dataset `name`."""
    with h5py.File(path, "r") as f:
        info = f[name].id.get_chunk_info(chunk)
    with open(path, "r+b") as fh:
        fh.seek(info.byte_offset + info.size // 2)
        b = fh.read(1)
        fh.seek(-1, 1)
        fh.write(bytes([b[0] ^ 0x10]))


def test_a_damaged_snapshot_is_a_valueerror_naming_file_and_dataset(small, tmp_path, capsys):
    """/snapshots is read only when asked for (out.snapshot(k), the figures). On 2626d87
    a bare h5py OSError ("filter returned failure during read") naming neither, and
    plot printed a traceback."""
    from grainca.__main__ import main

    _, h5 = small
    p = tmp_path / "d.h5"
    shutil.copy(h5, p)
    flip_chunk_byte(p, "snapshots")
    out = grainca.open(p)          # the series and lattice are whole
    for read in (lambda: out.snapshot(0), lambda: out.snapshots):
        with pytest.raises(ValueError, match=rf"^{p}: dataset /snapshots cannot be read, damaged"):
            read()
    assert main(["plot", str(p), "-o", str(tmp_path / "figs")]) == 2
    assert one_error_line(capsys.readouterr().err).startswith(f"{p}: dataset /snapshots cannot be read, damaged")


@pytest.fixture(scope="module")
def two_checkpoints(tmp_path_factory):
    """A run directory with checkpoint.h5 (step 40) and checkpoint_prev.h5 (step 20), its
    run held at step 50 while it is copied."""
    d = tmp_path_factory.mktemp("ck")
    (d / "s.toml").write_text(SMALL + "checkpoint_every = 0.2\n")
    with running("run", d / "s.toml", "-o", d / "o.h5", "--threads", 1, hold_at=HOLD_STEP, json=True) as p:
        cli.wait_event(p, "hold", HOLD_STEP)
        shutil.copytree(d / "o.h5.run", d / "frozen.run")
    return d / "frozen.run"


@pytest.mark.process
def test_open_and_plot_warn_when_they_show_the_previous_checkpoint(two_checkpoints, tmp_path, capsys):
    """grainca info's words: "CK cannot be read; showing the previous checkpoint". On
    2626d87 grainca.open and plot fell back without a word."""
    from grainca.__main__ import main

    shutil.copytree(two_checkpoints, tmp_path / "o.h5.run")
    ck = tmp_path / "o.h5.run" / "checkpoint.h5"
    flip_chunk_byte(ck, "mean_size")
    info = run("info", tmp_path / "o.h5")
    assert f"({ck} cannot be read; showing the previous checkpoint)" in info.stdout, info.stdout
    with pytest.warns(grainca.io.CheckpointWarning, match=rf"^{ck} cannot be read; showing the previous checkpoint "
                                                           rf"\(.*/mean_size"):
        out = grainca.open(tmp_path / "o.h5")
    assert out.path.endswith("checkpoint_prev.h5")
    assert main(["plot", str(tmp_path / "o.h5"), "-o", str(tmp_path / "figs")]) == 0
    err = capsys.readouterr().err.splitlines()
    assert len(err) == 1 and err[0].startswith(f"grainca: warning: {ck} cannot be read; showing the previous "
                                               "checkpoint ("), err


HANG_GUARD = 120   # seconds: on 2626d87 these hung for ever; the guard makes that a failure (never a wait)


def test_a_fifo_is_refused_by_open_plot_and_fit_not_waited_on(small, tmp_path):
    """Opening a FIFO waits for a writer: on 2626d87 grainca.open, plot and fit hung."""
    scene, _ = small
    for name in ("f.h5", "f.npz"):
        os.mkfifo(tmp_path / name)
    code = "import sys, grainca\ntry:\n    grainca.open(sys.argv[1])\nexcept ValueError as e:\n    print(e)\n"
    r = python("-c", code, tmp_path / "f.h5", timeout=HANG_GUARD)
    assert r.stdout.strip() == f"{tmp_path / 'f.h5'}: not a regular file (a FIFO), so not a grainca file", r
    r = python("-m", "grainca", "plot", tmp_path / "f.h5", "-o", tmp_path / "figs", timeout=HANG_GUARD)
    assert r.returncode == 2 and "not a regular file (a FIFO)" in one_error_line(r.stderr), r.stderr
    for name in ("f.h5", "f.npz"):
        r = python("-m", "grainca", "fit", scene, tmp_path / name, "--param", "segregation.k_s=0.1:2", "-o",
                   tmp_path / "fit", timeout=HANG_GUARD)
        assert r.returncode == 2 and "not a regular file (a FIFO)" in one_error_line(r.stderr), r.stderr
    assert not (tmp_path / "figs").exists() and not (tmp_path / "fit").exists()


def with_series_declared(src: Path, dst: Path, records: int) -> None:
    """`src` rewritten so that every per-record dataset (time, step, cycle, the counters,
    mean_size, grading) declares `records` records (chunked, only the real ones stored),
    its checksums made right again: a file that passes every check but its sizes."""
    series = ("time", "step", "cycle", "mean_size", "grading",
              *(c["name"] for c in grainca.io.COUNTERS if not c["only_with_table"]))  # its scene has no [flow]
    shutil.copy(src, dst)
    with h5py.File(dst, "r+") as f:
        for name in series:
            old = f[name]
            data, attrs = old[...], {k: old.attrs[k] for k in old.attrs if k not in ("DIMENSION_LIST", "CLASS",
                                                                                       "NAME", "REFERENCE_LIST")}
            del f[name]
            d = f.create_dataset(name, shape=(records,) + data.shape[1:], dtype=data.dtype,
                                 chunks=(min(records, 16),) + data.shape[1:], fletcher32=True)
            d[:data.shape[0]] = data
            for k, v in attrs.items():
                d.attrs[k] = v
        f.attrs["strings_crc32"] = np.uint32(grainca.io.strings_crc32(f))


def test_a_file_declaring_2_40_records_is_refused_before_it_is_read(small, tmp_path):
    """On 2626d87: MemoryError from grainca.open, tracebacks from plot and fit."""
    scene, h5 = small
    p = tmp_path / "huge.h5"
    with_series_declared(h5, p, 2**40)
    with pytest.raises(ValueError, match=rf"^{p}: dataset /time declares 1099511627776 values \(8,796,093,022,208 "
                                         r"bytes\) but the file stores"):
        grainca.open(p)
    r = python("-m", "grainca", "plot", p, "-o", tmp_path / "figs")
    assert r.returncode == 2 and "dataset /time declares 1099511627776 values" in one_error_line(r.stderr), r.stderr
    r = python("-m", "grainca", "fit", scene, p, "--param", "segregation.k_s=0.1:2", "-o", tmp_path / "fit")
    assert r.returncode == 2 and "dataset /time declares 1099511627776 values" in one_error_line(r.stderr), r.stderr
    # the same rewrite with the true number of records is a file grainca reads as before
    with_series_declared(h5, tmp_path / "same.h5", grainca.open(h5).time.size)
    assert grainca.open(tmp_path / "same.h5").mean_size.tobytes() == grainca.open(h5).mean_size.tobytes()


# ---- smaller cases ------------------------------------------------------------------

SCENE = {"lattice": {"nz": 4, "nx": 8}, "time": {"dt": 0.1, "end": 1.0}, "initial": {"kind": "powerlaw"},
         "mixing": {"D": 0.01}}


@pytest.mark.parametrize("scene, key", [
    (dict(SCENE, mixing={"D\udc80": 0.01}), r"mixing\.'D\\udc80': a key"),
    (dict(SCENE, **{"mi\udc80": {"D": 0.01}}), r"^'mi\\udc80': a key"),
    (dict(SCENE, description="a\udc80"), r"^description: its value"),
])
def test_a_lone_surrogate_in_a_scene_dict_is_a_valueerror_naming_the_key(scene, key):
    """On 2626d87 a pybind11 RuntimeError ("Unable to cast Python instance of type str")."""
    for build in (grainca.validate_scene, lambda sc: grainca.Simulation(sc, threads=1)):
        with pytest.raises(ValueError, match=key + r".* is not UTF-8 text"):
            build(scene)


def test_simulation_run_refuses_steps_cycles_and_times_beyond_their_bounds():
    """On 2626d87 steps=2**70 was a TypeError from pybind11, cycles=2**70 too, and until=1e300
    reached the engine (a double cast to an int64)."""
    sim = grainca.Simulation(SCENE, threads=1)
    for kw, match in (({"steps": 2**70}, r"steps = .* beyond the bound of 2\^52 steps"),
                      ({"steps": 2**52 + 1}, r"beyond the bound of 2\^52 steps"),
                      ({"until": 1e300}, r"until = 1e\+300 is beyond the bound of 2\^52 steps"),
                      ({"cycles": 2**70}, r"cycles must be an integer from 0 to 2\^32")):
        with pytest.raises(ValueError, match=match):
            sim.run(**kw)
        with pytest.raises(ValueError, match=match):
            sim.run(progress=True, **kw)
    assert sim.steps == 0
    sim.run(steps=3)
    assert sim.steps == 3


@pytest.mark.parametrize("kw, match", [
    ({"s_floor": 0}, r"s_floor = 0.0 must lie in \(0, 1\)"),
    ({"s_floor": 1.5}, r"s_floor = 1.5 must lie in \(0, 1\)"),
    ({"nz": 2**40}, r"nz = 1099511627776 must be a whole number from 1 to 2147483648"),
    ({"nz": 1.5}, r"nz = 1.5 must be a whole number"),
    ({"nz": True}, r"nz = True must be a whole number"),
    ({"quad": -3}, r"quad = -3 must be a whole number from 1 to 256"),
    ({"quad": 2.5}, r"quad = 2.5 must be a whole number"),
    ({"classes_per_decade": 1e9}, r"classes_per_decade = 1e\+09 over 20 decades makes 2e\+10 size classes, "
                                  r"more than 100000"),
    ({"dt": 1e-300}, r"dt = 1e-300 takes 1e\+300 splitting steps to t = 1, more than 1e\+07"),
    ({"nz": 2**30}, r"times, nz and the size classes need .* GiB for the result, more than the .* GiB of memory"),
])
def test_continuum_solve_refuses_each_argument_beyond_its_bound(kw, match):
    """On 2626d87: s_floor=0 a ZeroDivisionError, nz=2**40 and classes_per_decade=1e9 a
    MemoryError, nz=1.5 and quad=-3 accepted, dt=1e-300 a solve that never ends (so this
    runs in a child: the guard turns a hang into a failure)."""
    sc = dict(SCENE, comminution={"k_b": 1.0, "beta": 0.3})
    code = (f"import grainca.continuum as c\ntry:\n    c.solve({sc!r}, [0.0, 1.0], **{kw!r})\n"
            f"except ValueError as e:\n    print('ValueError', e)\nelse:\n    print('solved')\n")
    r = python("-c", code, timeout=HANG_GUARD)
    assert r.returncode == 0, r.stderr
    assert r.stdout.startswith("ValueError "), r.stdout
    import re
    assert re.search(match, r.stdout), r.stdout


def test_fit_refuses_complex_observations(small):
    """On 2626d87 they were cast to their real part, with only a ComplexWarning."""
    scene, h5 = small
    out = grainca.open(h5)
    obs = {"time": out.time, "z": out.z, "mean_size": out.mean_size * (1 + 1e-3j)}
    with pytest.raises(ValueError, match="observed: mean_size holds complex numbers; observations are real"):
        grainca.fit(scene, obs, {"segregation.k_s": (0.1, 2.0)}, model="continuum", check_seeds=0)


def test_an_npz_that_is_not_one_is_named_so(small, tmp_path):
    """On 2626d87 a text file named .npz was said to hold "pickled (object) data", and an
    .npz member declaring 2^40 values was read into a MemoryError."""
    import io as bytes_io
    import zipfile

    scene, _ = small
    (tmp_path / "text.npz").write_text("time,z,mean_size\n0,0.5,1\n")
    header = bytes_io.BytesIO()
    np.lib.format.write_array_header_1_0(header, {"descr": "<f8", "fortran_order": False, "shape": (2**40,)})
    with zipfile.ZipFile(tmp_path / "huge.npz", "w") as z:
        z.writestr("time.npy", header.getvalue() + bytes(64))
    for name, message in (("text.npz", "not an .npz file (an .npz is a zip archive of .npy arrays"),
                          ("huge.npz", "array time.npy declares 1099511627776 values")):
        with pytest.raises(ValueError, match=re_escape(f"{tmp_path / name}: ") + ".*" + re_escape(message)):
            grainca.fit(scene, tmp_path / name, {"segregation.k_s": (0.1, 2.0)})


def re_escape(s):
    import re

    return re.escape(s)


# ---- fit: linear in the observations -------------------------------------------------

def test_a_ca_fit_keeps_its_runs_in_the_models_size_not_the_datas():
    """The residuals of a CA fit with more observations than CA values (here 150 times x
    400 heights of a 6-row, 30-step run) are kept in as many numbers as the CA values
    they are read from, with the same sums of squares, differences and slopes, so the
    runs a fit keeps cost memory in proportion to the model. On 2626d87 every run kept
    its residuals and its prediction at every observation (there was no reduction)."""
    from grainca import fitting

    sc = grainca.validate_scene(dict(SCENE, lattice={"nz": 6, "nx": 64, "seed": 3}, time={"dt": 0.1, "end": 3.0},
                                     initial={"kind": "bidisperse", "small": 0.5, "large": 1.0},
                                     segregation={"k_s": 0.5}))
    rng = np.random.default_rng(1)
    t = np.sort(rng.uniform(0, 3.0, 150))
    z = np.sort(rng.uniform(0, 1, 400))
    obs = fitting.as_observation({"time": t, "z": z, "mean_size": rng.uniform(0.5, 1.0, (t.size, z.size))})
    model = fitting.CAModel(obs, True, False, 1)
    wt = np.full(obs.mean_size.size, 0.3)
    red = model.reductions(sc, [("mean_size", obs.mean_size.ravel(), wt)])["mean_size"]
    assert red.count == 150 * 400 and red.size == 31 * 6   # steps 0..30 around the times, x 6 rows
    full = []
    for k_s in (0.3, 0.5, 0.9):
        p, _ = model.predict(dict(sc, segregation={"k_s": k_s}), [1])
        r, r_red = (p.ravel() - obs.mean_size.ravel()) * wt, red.residual(p)
        assert r_red.size == red.size
        assert r_red @ r_red + red.c0 == pytest.approx(r @ r, rel=1e-12)
        full.append((r, r_red))
    (a, ar), (b, br), (c, cr) = full
    assert (a - b) @ (c - b) == pytest.approx((ar - br) @ (cr - br), rel=1e-9)
    # per-point weights are not separable along time and height: those residuals stay whole
    assert model.reductions(sc, [("mean_size", obs.mean_size.ravel(), rng.uniform(0.1, 1.0, wt.size))]) == {}


def test_the_reduction_changes_a_ca_fit_in_nothing_but_memory(monkeypatch):
    """A CA fit to row means at 3000 times between 101 steps, with its runs' residuals
    reduced (the default) and kept whole: the same runs, the same costs, the same
    coefficient (to rounding). On 2626d87 there was no reduction to switch off."""
    from grainca import fitting

    sc = dict(SCENE, lattice={"nz": 6, "nx": 200, "seed": 3}, time={"dt": 0.01, "end": 1.0},
              initial={"kind": "bidisperse", "small": 0.5, "large": 1.0}, segregation={"k_s": 0.5})
    on_grid = grainca.observe(sc, np.linspace(0, 1.0, 101))
    t = np.linspace(0, 1.0, 3001)
    dense = {"time": t, "z": on_grid["z"],
             "mean_size": np.array([np.interp(t, on_grid["time"], col) for col in on_grid["mean_size"].T]).T}
    kw = dict(model="ca", bootstrap=0, scan=2, max_evaluations=8)
    a = grainca.fit(sc, dense, {"segregation.k_s": (0.1, 2.0)}, **kw)
    monkeypatch.setattr(fitting.CAModel, "reductions", lambda self, scene, blocks: {})
    b = grainca.fit(sc, dense, {"segregation.k_s": (0.1, 2.0)}, **kw)
    # each record's values are a dict (pytest.approx compares numbers, not dicts of them)
    assert [sorted(h["values"]) for h in a.history] == [sorted(h["values"]) for h in b.history]
    flat = lambda r: [h["values"][k] for h in r.history for k in sorted(h["values"])]   # noqa: E731
    assert flat(a) == pytest.approx(flat(b), rel=1e-9)
    assert [h["cost"] for h in a.history] == pytest.approx([h["cost"] for h in b.history], rel=1e-9)
    assert a.values["segregation.k_s"] == pytest.approx(b.values["segregation.k_s"], rel=1e-9)
    assert a.uncertainty["segregation.k_s"] == pytest.approx(b.uncertainty["segregation.k_s"], rel=1e-6)


@pytest.mark.parametrize("signature", [b"FRHP", b"BTHD", b"BTLF"])
def test_damaged_link_storage_is_a_valueerror_naming_the_file(small, tmp_path, signature, capsys):
    """A flipped byte in the root group's link storage (its fractal heap header FRHP, its
    name index's B-tree header BTHD or leaf BTLF: the file has more datasets than HDF5
    keeps in the group's header). h5py raises RuntimeError ("Link iteration failed",
    "Unable to get group info"); on 2626d87 grainca.open let it through, and plot
    printed a traceback."""
    from grainca.__main__ import main

    _, h5 = small
    raw = h5.read_bytes()
    assert raw.count(signature) == 1, "the root's link storage is not where this test looks"
    k = raw.index(signature) + 12
    p = tmp_path / "links.h5"
    p.write_bytes(raw[:k] + bytes([raw[k] ^ 0x10]) + raw[k + 1:])
    with pytest.raises(ValueError, match=rf"^{p}: "):
        grainca.open(p)
    assert main(["plot", str(p), "-o", str(tmp_path / "figs")]) == 2
    assert one_error_line(capsys.readouterr().err).startswith(f"{p}: ")
