"""The executable and engine through damage, races, hostile input and large schedules
(issue 24, docs/output.md "Reliability"): a damaged latest checkpoint never stops a
resume, two runs of one output started at once leave one winner and nothing stale,
damage is reported as bad input by every reader, the sweep index is checksummed, the
scene parser is linear and interruptible, hostile files are refused before anything is
allocated, and memory follows what is written. Each test failed on 2626d87 (say the
docstrings where one is a guard instead).
"""

from __future__ import annotations

import os
import shutil
import signal
import struct
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import grainca
from _grainca_cli import ENV, HANG, exe, one_error_line, run, running, start, wait_event, RECORDED

h5py = pytest.importorskip("h5py")

SCENE = RECORDED

LONGER = SCENE.replace("end = 1.5", "end = 3.0")


@pytest.fixture
def reference(tmp_path):
    (tmp_path / "s.toml").write_text(SCENE)
    r = run("run", tmp_path / "s.toml", "-o", tmp_path / "ref.h5", "-q")
    assert r.returncode == 0, r.stderr
    return tmp_path / "s.toml", tmp_path / "ref.h5"


def flip(path, at, xor=0x55):
    with open(path, "r+b") as f:
        f.seek(at)
        b = f.read(1)
        f.seek(at)
        f.write(bytes([b[0] ^ xor]))


def flip_chunk_byte(path, name, chunk=0):
    with h5py.File(path, "r") as f:
        info = f[name].id.get_chunk_info(chunk)
    flip(path, info.byte_offset + info.size // 2, 0x10)


def collections(raw: bytes):
    """The global heap collections of a file: (offset, size, [(index, object offset, size)])."""
    out = []
    at = raw.find(b"GCOL\x01")
    while at >= 0:
        size = struct.unpack_from("<Q", raw, at + 8)[0]
        objs, p = [], at + 16
        while p + 16 <= at + size:
            idx, n = struct.unpack_from("<H", raw, p)[0], struct.unpack_from("<Q", raw, p + 8)[0]
            objs.append((idx, p, n))
            if idx == 0:
                break
            p += 16 + ((n + 7) & ~7)
        out.append((at, size, objs))
        at = raw.find(b"GCOL\x01", at + size)
    return out


# ---- 1. a damaged latest checkpoint ------------------------------------------------

def test_any_flipped_byte_of_the_latest_checkpoint_resumes_to_the_same_bits(tmp_path):
    """40 byte flips over the first 4 KiB of an interrupted run's checkpoint.h5 (its
    superblock, object headers and string heap) and 20 over the rest: every resume
    exits 0 and ends byte for byte on the uninterrupted run, with at most one line on
    stderr, the fallback warning. On 2626d87, 9 of 40 stopped with exit 1 and 2 with a
    segmentation fault (a damaged size in the string heap)."""
    (tmp_path / "s.toml").write_text(LONGER)
    r = run("run", tmp_path / "s.toml", "-o", tmp_path / "ref.h5", "-q")
    assert r.returncode == 0, r.stderr
    ref = (tmp_path / "ref.h5").read_bytes()
    # Held at step 100, then stopped: checkpoint.h5 is step 100's, checkpoint_prev.h5 step 90's.
    with running("run", tmp_path / "s.toml", "-o", tmp_path / "o.h5", hold_at=100, json=True) as p:
        wait_event(p, "hold", 100)
        p.send_signal(signal.SIGTERM)
        p.communicate(timeout=HANG)
        assert p.returncode == 3
    frozen = tmp_path / "o.h5.run"
    size = (frozen / "checkpoint.h5").stat().st_size
    positions = [int(k * 4096 / 40) + 7 for k in range(40)] + [4096 + int(k * (size - 4096) / 20) for k in range(20)]
    warned = 0
    for at in positions:
        case = tmp_path / f"at{at}"
        shutil.copytree(frozen, case / "o.h5.run")
        flip(case / "o.h5.run" / "checkpoint.h5", at, 213)
        r = run("resume", case / "o.h5", "-q")
        assert r.returncode == 0, f"byte {at}: exit {r.returncode}: {r.stderr}"
        lines = r.stderr.splitlines()
        assert len(lines) <= 1, (at, r.stderr)
        if lines:
            assert lines[0].startswith("grainca: warning: ") and "using the previous checkpoint" in lines[0], lines
            warned += 1
        assert (case / "o.h5").read_bytes() == ref, f"byte {at}: not the uninterrupted run's bytes"
        shutil.rmtree(case)
    assert warned >= 20, warned  # most flips are damage the fallback has to pass


def test_a_fallback_drops_the_damaged_checkpoint(tmp_path):
    """After a resume from checkpoint_prev.h5 the damaged checkpoint.h5 is gone, so the
    next checkpoint keeps the good one as the previous (on 2626d87 the damaged file
    became checkpoint_prev.h5 at the next checkpoint: one more fault and nothing
    readable was left)."""
    (tmp_path / "s.toml").write_text(LONGER)
    with running("run", tmp_path / "s.toml", "-o", tmp_path / "o.h5", hold_at=100, json=True) as p:
        wait_event(p, "hold", 100)
        p.send_signal(signal.SIGTERM)
        p.communicate(timeout=HANG)
    rundir = tmp_path / "o.h5.run"
    flip_chunk_byte(rundir / "checkpoint.h5", "mean_size")  # step 100's; checkpoint_prev.h5 is 90's
    # Resumed from step 90, held at 120 just after the checkpoint there.
    with running("resume", tmp_path / "o.h5", hold_at=120, json=True) as p:
        wait_event(p, "hold", 120)
        with h5py.File(rundir / "checkpoint_prev.h5", "r") as f:
            assert int(f.attrs["steps"]) == 90
            f["mean_size"][...]  # whole: its checksums hold
        with h5py.File(rundir / "checkpoint.h5", "r") as f:
            assert int(f.attrs["steps"]) == 120


# ---- 2. two runs of one output at once ---------------------------------------------

@pytest.mark.process
def test_two_runs_of_one_output_started_at_once_leave_one_winner(reference, tmp_path):
    """20 pairs of `grainca run` to one output, started together: one exits 0 and writes
    the reference bytes, the other exits 2 with one line, and no temporary or run
    directory is left. On 2626d87 the loser exited 1, sometimes both did, and
    OUT.h5.run.tmp/ was left behind."""
    scene, ref = reference
    want = ref.read_bytes()
    for k in range(20):
        out = tmp_path / f"o{k}.h5"
        with running("run", scene, "-o", out, "-q") as a, running("run", scene, "-o", out, "-q") as b:
            results = [(p, *p.communicate(timeout=HANG)) for p in (a, b)]
        codes = sorted(p.returncode for p, _, _ in results)
        assert codes == [0, 2], [(p.returncode, err) for p, _, err in results]
        loser = next(err for p, _, err in results if p.returncode == 2)
        one_error_line(loser)
        assert out.read_bytes() == want
    left = sorted(p.name for p in tmp_path.iterdir() if ".run" in p.name or ".tmp" in p.name)
    assert not left, left


# ---- 5. damage reported by every reader --------------------------------------------

def test_info_reads_every_snapshot(reference, tmp_path):
    """A flipped byte in a chunk of /snapshots of a finished file: info and resume --end
    exit 2 naming the dataset (on 2626d87 info exited 0 and said nothing)."""
    _, ref = reference
    p = tmp_path / "snap.h5"
    shutil.copy(ref, p)
    flip_chunk_byte(p, "snapshots")
    for cmd in (["info", p], ["resume", p, "--end", "3", "-q"]):
        r = run(*cmd)
        assert r.returncode == 2 and "snapshots" in one_error_line(r.stderr), (cmd, r.stderr)


def test_a_damaged_snapshot_file_of_an_unfinished_run_is_reported_by_info(tmp_path):
    (tmp_path / "s.toml").write_text(LONGER)
    with running("run", tmp_path / "s.toml", "-o", tmp_path / "o.h5", hold_at=100, json=True) as p:
        wait_event(p, "hold", 100)
        p.send_signal(signal.SIGTERM)
        p.communicate(timeout=HANG)
    snap = tmp_path / "o.h5.run" / "snapshot_000000.h5"
    flip_chunk_byte(snap, "lattice")
    r = run("info", tmp_path / "o.h5")
    assert r.returncode == 2 and "snapshot_000000.h5" in one_error_line(r.stderr), r.stderr


def test_object_header_damage_is_bad_input(reference, tmp_path):
    """A flipped byte inside each object header (HDF5's checksummed metadata): info
    and resume --end exit 2, with one line (on 2626d87, exit 1: an I/O error)."""
    _, ref = reference
    raw = ref.read_bytes()
    headers = [k for k in range(len(raw)) if raw.startswith(b"OHDR", k)]
    assert len(headers) > 10
    for at in headers:
        p = tmp_path / "h.h5"
        p.write_bytes(raw[:at + 9] + bytes([raw[at + 9] ^ 0x40]) + raw[at + 10:])
        for cmd in (["info", p], ["resume", p, "--end", "3", "-q"]):
            r = run(*cmd)
            assert r.returncode == 2, (at, cmd, r.returncode, r.stderr)
            one_error_line(r.stderr)
        assert not (tmp_path / "h.h5.run").exists()


def test_the_string_heap_is_checked_before_hdf5_reads_it(reference, tmp_path):
    """A flipped byte in the size of an object of HDF5's global heap (where string
    attributes live, without a checksum) crashed info on 2626d87 (HDF5 1.10.8 read past
    the heap); a larger size of its free space was accepted by info while grainca.open
    (HDF5 2.0) refused every string; a smaller one makes HDF5 1.10.8 (and 2.0) loop
    for ever. Now info and resume refuse all three, exit 2 naming the heap, and
    grainca.open refuses the first two too. (Python's own reads of the third are
    HDF5 2.0's: not called here.)"""
    _, ref = reference
    raw = ref.read_bytes()
    (at, size, objs), = collections(raw)[:1]
    free = [o for o in objs if o[0] == 0]
    assert free and len(objs) > 3
    smaller = free[0][1] + 8 + max(k for k in range(8) if (free[0][2] >> (8 * k)) & 0xFF)  # its top nonzero byte
    cases = {"object size": (objs[1][1] + 13, 0x04, True), "larger free space": (free[0][1] + 13, 0x04, True),
             "smaller free space": (smaller, raw[smaller] & -raw[smaller], False)}  # its lowest set bit off
    for what, (pos, xor, python_too) in cases.items():
        p = tmp_path / f"{what.replace(' ', '_')}.h5"
        p.write_bytes(raw[:pos] + bytes([raw[pos] ^ xor]) + raw[pos + 1:])
        for cmd in (["info", p], ["resume", p, "--end", "3", "-q"]):
            r = run(*cmd)
            assert r.returncode == 2 and "global heap" in one_error_line(r.stderr), (what, cmd, r.returncode, r.stderr)
        if python_too:
            with pytest.raises(ValueError):
                grainca.open(p)


# ---- 6. the sweep index ------------------------------------------------------------

SWEEP = """
[sweep.vary]
"mixing.D" = [0.001, 0.002, 0.004]

[lattice]
nz = 8
nx = 64
[time]
dt = 0.01
end = 0.5
[initial]
kind = "powerlaw"
[mixing]
D = 0.001
"""


@pytest.fixture
def swept(tmp_path):
    (tmp_path / "sw.toml").write_text(SWEEP)
    r = run("sweep", tmp_path / "sw.toml", "-o", tmp_path / "out", "-q")
    assert r.returncode == 0, r.stderr
    return tmp_path / "sw.toml", tmp_path / "out"


def test_the_sweep_index_carries_a_checksum_of_its_strings(swept, tmp_path):
    """A flipped letter of a member's name in index.h5: plot exits 2 with one line,
    grainca.io.check_sweep_index raises (on 2626d87 the index had no checksum, xarray
    read the wrong name and plot exited 0)."""
    _, out = swept
    index = out / "index.h5"
    with h5py.File(index, "r") as f:
        assert int(f.attrs["strings_crc32"]) == grainca.io.strings_crc32(f)
    raw = index.read_bytes()
    at = raw.index(b"m0002")
    p = tmp_path / "index.h5"
    p.write_bytes(raw[:at + 4] + b"7" + raw[at + 5:])
    with pytest.raises(ValueError, match="strings_crc32"):
        grainca.io.check_sweep_index(p)
    r = subprocess.run([sys.executable, "-m", "grainca", "plot", str(p), "-o", str(tmp_path / "fig")],
                       capture_output=True, text=True, timeout=HANG, env=ENV)
    assert r.returncode == 2 and "strings_crc32" in r.stderr and len(r.stderr.splitlines()) == 1, r.stderr


def test_an_index_of_0_2_0_still_reads():
    """Indexes written by grainca 0.2.0 have no strings_crc32: they are read as before.
    A guard (it held on 2626d87 too)."""
    fixture = Path(__file__).resolve().parents[1] / "fixtures" / "v0.2.0" / "index.h5"
    with h5py.File(fixture, "r") as f:
        assert "strings_crc32" not in f.attrs
    assert grainca.io.check_sweep_index(fixture) == str(fixture)
    pytest.importorskip("xarray")
    import xarray as xr

    with xr.open_dataset(fixture, engine="h5netcdf") as ds:
        assert list(ds["name"].values.ravel()) == ["m0000", "m0001"]


def test_a_rerun_of_a_sweep_with_a_damaged_member_says_so(swept):
    """A flipped byte in a complete member's data: the rerun exits 2 naming the member
    and its file, the index records it as not complete (on 2626d87: exit 0, silent)."""
    sw, out = swept
    flip_chunk_byte(out / "m0001.h5", "lattice")
    r = run("sweep", sw, "-o", out, "-q")
    assert r.returncode == 2, r.stderr
    lines = r.stderr.splitlines()
    assert len(lines) == 1 and "member m0001" in lines[0] and "m0001.h5" in lines[0], r.stderr
    with h5py.File(out / "index.h5", "r") as f:
        assert list(f["status"][...]) == [1, 0, 1]


# ---- 7. the scene parser -----------------------------------------------------------

def numbers_scene(n: int) -> str:
    # dt = 1e-6: each snapshot a whole step (issue 25 refuses one between two steps)
    return ("[lattice]\nnz = 4\nnx = 8\n[time]\ndt = 1e-6\nend = 1.0\n[initial]\nkind = \"powerlaw\"\n"
            "[output]\nsnapshots = [" + ", ".join(f"{k * 1e-6:.6f}" for k in range(n)) + "]\n")


def test_a_million_numbers_on_one_line_parse(tmp_path):
    """output.snapshots with 10^6 numbers on one line: `check` exits 0 (HANG only guards
    a hang). On 2626d87 toml11 read each value's whole line: 10^5 numbers took 17 s, so
    10^6 about half an hour."""
    p = tmp_path / "big.toml"
    p.write_text(numbers_scene(10 ** 6))
    r = run("check", p)
    assert r.returncode == 0, r.stderr[-500:]
    import tomllib

    snapshots = tomllib.loads(r.stdout)["output"]["snapshots"]  # the canonical scene it printed
    assert len(snapshots) == 10 ** 6 and snapshots[-1] == pytest.approx(0.999999)


@pytest.mark.process
def test_a_signal_stops_a_long_parse(tmp_path):
    """SIGTERM while 10^6 numbers are read: `check` and `run` exit 3 at once with one
    line, nothing written (on 2626d87 the signal waited for the parse). The signal is
    sent once the reading thread exists, so it lands during the reading."""
    p = tmp_path / "big.toml"
    p.write_text(numbers_scene(10 ** 6))
    for cmd in (["check", p], ["run", p, "-o", tmp_path / "o.h5"]):
        with running(*cmd) as proc:
            status = Path(f"/proc/{proc.pid}/status")
            while proc.poll() is None:  # the reading thread is the program's second (it has no other yet)
                threads = [ln for ln in status.read_text().splitlines() if ln.startswith("Threads:")]
                if threads and int(threads[0].split()[1]) >= 2:
                    break
            proc.send_signal(signal.SIGTERM)
            _, err = proc.communicate(timeout=HANG)
        assert proc.returncode == 3, err
        assert err.strip().startswith("grainca: interrupted while reading") and "nothing was written" in err, err
        assert not (tmp_path / "o.h5.run").exists() and not (tmp_path / "o.h5").exists()


def test_keys_and_strings_in_messages_are_escaped_and_short(tmp_path):
    """A key with a NUL is shown with it escaped (2626d87: `unknown key mixing.D`), a
    5 MB unknown key in a short line (2626d87: 5 MB), a NUL in the description is
    refused (2626d87 cut the title attribute at it), text that is not UTF-8 is refused
    naming where."""
    base = "[lattice]\nnz = 4\nnx = 8\n[time]\ndt = 0.1\nend = 1.0\n[initial]\nkind = \"powerlaw\"\n"
    cases = [
        (base + '[mixing]\n"D\\u0000x" = 1\n', 'unknown key mixing."D\\u0000x"'),
        (base + "[mixing]\n" + "k" * 5_000_000 + " = 1\n", "(5000000 bytes)"),
        ('description = "a\\u0000b"\n' + base, "U+0000"),
        (base.encode().replace(b"powerlaw", b"power\xfflaw").decode("latin-1"), "not valid UTF-8 (byte 0xff at line 8"),
    ]
    for k, (text, want) in enumerate(cases):
        p = tmp_path / f"s{k}.toml"
        p.write_bytes(text.encode("latin-1") if k == 3 else text.encode())
        r = run("check", p)
        msg = one_error_line(r.stderr)
        assert r.returncode == 2 and want in msg and len(msg) < 300, (k, msg[:300])


# ---- 8. hostile files --------------------------------------------------------------

def test_a_file_declaring_more_than_it_holds_is_refused(reference, tmp_path):
    """A valid file whose /time declares 2^40 records: info and resume exit 2 with one
    line before allocating it (on 2626d87: `out of memory`, exit 1)."""
    _, ref = reference
    p = tmp_path / "huge.h5"
    shutil.copy(ref, p)
    with h5py.File(p, "r+") as f:
        f["time"].resize((2 ** 40,))
    for cmd in (["info", p], ["resume", p, "--end", "3", "-q"]):
        r = run(*cmd)
        assert r.returncode == 2 and "more than a file of" in one_error_line(r.stderr), (cmd, r.stderr)


def test_a_fifo_named_h5_is_refused_at_once(tmp_path):
    """info and resume refuse a FIFO without opening it (a guard: this held on 2626d87
    too; the HANG timeout turns a blocked open into a failure)."""
    fifo = tmp_path / "f.h5"
    os.mkfifo(fifo)
    for cmd in (["info", fifo], ["resume", fifo, "--end", "2", "-q"]):
        r = run(*cmd)
        assert r.returncode == 2 and "not a regular file" in one_error_line(r.stderr), (cmd, r.stderr)


# ---- 9. memory per record ----------------------------------------------------------

def peak_rss_kib(*args) -> int:
    """The peak resident memory of one run of the executable, measured by a fresh
    Python process (so no other child counts)."""
    code = ("import resource, subprocess, sys; "
            "r = subprocess.run(sys.argv[1:], stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True); "
            "assert r.returncode == 0, r.stderr; "
            "print(resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss)")
    r = subprocess.run([sys.executable, "-c", code, exe(), *map(str, args)], capture_output=True, text=True,
                       timeout=HANG, env=ENV)
    assert r.returncode == 0, r.stderr
    return int(r.stdout)


@pytest.mark.process
def test_memory_per_record_is_what_the_record_holds(tmp_path):
    """2000 records of 64 rows: each holds 8 * (3 + 4) + 8 * 64 * (97 + 1) = 50232 bytes
    (time, step, cycle, four counters, the row means, 97 grading bins), 100 MB in all.
    The peak memory above that of the same run with 2 records stays within 1.25 times
    it (the series never reallocates, nothing is copied to check a file). On 2626d87 it
    was 2.2 to 3 times (a doubling vector, and a whole copy read back at the end)."""
    scene = ("[lattice]\nnz = 64\nnx = 2\n[time]\ndt = 0.01\nend = 20.0\n[initial]\nkind = \"powerlaw\"\n"
             "[mixing]\nD = 0.001\n[output]\nevery = {every}\n")
    (tmp_path / "many.toml").write_text(scene.format(every=0.01))
    (tmp_path / "few.toml").write_text(scene.format(every=20.0))
    many = peak_rss_kib("run", tmp_path / "many.toml", "-o", tmp_path / "many.h5", "-q", "--threads", "1")
    few = peak_rss_kib("run", tmp_path / "few.toml", "-o", tmp_path / "few.h5", "-q", "--threads", "1")
    with h5py.File(tmp_path / "many.h5", "r") as f:
        records, nz, bins = f["grading"].shape
        counters = len(grainca.io.COUNTERS)
    series = records * (8 * (3 + counters) + 8 * nz * (1 + bins))
    assert records == 2001 and series > 90e6
    assert (many - few) * 1024 <= 1.25 * series, ((many - few) * 1024 / series)
