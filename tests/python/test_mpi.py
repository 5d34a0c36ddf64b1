"""One lattice split over MPI ranks (docs/hpc.md): the output of `mpirun -n P grainca run`
is the serial build's file, byte for byte, for P = 1, 2, 3; a checkpoint written with
some number of ranks resumes with another to the same bytes; and errors stop every rank.

Needs the MPI build of the executable: $GRAINCA_MPI_EXE, or build/mpi/grainca
(tools/test.sh builds it). Without it the tests skip, except under CI, where they fail.
"""

from __future__ import annotations

import os
import re
import shutil
import signal
import subprocess
from pathlib import Path

import pytest

from _grainca_cli import HANG, assert_identical, exe, hold_env, one_error_line, running, wait_for

ROOT = Path(__file__).resolve().parents[2]


def mpi_exe() -> str:
    env = os.environ.get("GRAINCA_MPI_EXE")
    p = Path(env) if env else ROOT / "build" / "mpi" / "grainca"
    if p.is_file() and os.access(p, os.X_OK) and shutil.which("mpirun"):
        return str(p)
    if os.environ.get("CI"):
        pytest.fail(f"the MPI build of grainca ({p}) or mpirun is missing; tools/test.sh builds it")
    pytest.skip(f"no MPI build of grainca at {p} (tools/test.sh builds it)")


# mpirun as root needs its consent; shared memory between ranks on one machine.
MPI_ENV = dict(os.environ, OMPI_ALLOW_RUN_AS_ROOT="1", OMPI_ALLOW_RUN_AS_ROOT_CONFIRM="1",
               OMPI_MCA_btl="self,vader", OMPI_MCA_rmaps_base_oversubscribe="1", OMP_WAIT_POLICY="PASSIVE")


def _run(cmd: list, timeout: float) -> subprocess.CompletedProcess:
    return subprocess.run(cmd, capture_output=True, text=True, timeout=timeout, stdin=subprocess.DEVNULL, env=MPI_ENV)


def mpirun_args(ranks: int, *args, bind: bool = True) -> list[str]:
    """``bind=False``: ranks not pinned to a core each, so that a rank's threads can spread."""
    return ["mpirun", "-n", str(ranks), "--oversubscribe", *([] if bind else ["--bind-to", "none"]), mpi_exe(),
            *map(str, args)]


def mpirun(ranks: int, *args, timeout=HANG, bind: bool = True) -> subprocess.CompletedProcess:
    return _run(mpirun_args(ranks, *args, bind=bind), timeout)


def serial(*args, timeout=HANG) -> subprocess.CompletedProcess:
    return _run([exe(), *map(str, args)], timeout)


# Quiet, on one thread: the ranks are the parallelism under test.
QUIET = ("-q", "-t", "1")


def vary(text: str, *edits: tuple) -> str:
    """``text`` with each (old, new) replaced; each ``old`` must be there, so that an edit
    can never silently leave the scene as it was."""
    for old, new in edits:
        assert old in text, old
        text = text.replace(old, new)
    return text


def write_scene(path: Path, text: str) -> Path:
    path.write_text("schema = 1\n" + text)
    return path


def grainca_error(stderr: str) -> str:
    """grainca's one error line among what mpirun adds (its own report of the exit)."""
    lines = [x for x in stderr.splitlines() if x.startswith("grainca: ")]
    assert len(lines) == 1, stderr
    assert lines[0].startswith("grainca: error: "), stderr
    return lines[0][len("grainca: error: "):]


def ok(r: subprocess.CompletedProcess) -> None:
    assert r.returncode == 0, r.stderr


# Every rule and every way a rule draws, each on a lattice that P = 3 ranks can split.
SCENES = {
    # all three rules, row means, calibrated; records, snapshots and checkpoints
    "open": """
[lattice]
nz = 23
nx = 200
seed = 7
[time]
dt = 0.001
end = 0.5
[initial]
kind = "powerlaw"
alpha = -2.0
[comminution]
k_b = 1.0
beta = 0.2
[segregation]
k_s = 1.0
[mixing]
D = 0.005
[output]
every = 0.05
checkpoint_every = 0.1
snapshots = [0.0, 0.25]
""",
    # z-neighbour means (two halo rows), literal conversion, sparse mixing
    "z-neighbours": """
[lattice]
nz = 9
nx = 130
seed = 11
[time]
dt = 0.0002
end = 1.0
[initial]
kind = "powerlaw"
alpha = -2.0
[rates]
conversion = "literal"
[comminution]
k_b = 0.5
beta = 0.2
[segregation]
k_s = 1.0
mean = "z-neighbours"
[mixing]
D = 0.0005
""",
    # rows long enough that a file's lattice is written and read in 4 blocks of 6 rows
    # (one HDF5 chunk each), which cross the bands: gathered and scattered block by block
    "blocks": """
[lattice]
nz = 23
nx = 20000
seed = 9
[time]
dt = 0.001
end = 0.01
[initial]
kind = "powerlaw"
alpha = -2.0
[comminution]
k_b = 1.0
beta = 0.2
[segregation]
k_s = 1.0
[mixing]
D = 0.005
[output]
every = 0.002
checkpoint_every = 0.004
snapshots = [0.0, 0.006]
""",
    # rows longer than an HDF5 chunk (2^17 cells): blocks of one row, chunks along x
    "long-rows": """
[lattice]
nz = 4
nx = 140000
seed = 2
[time]
dt = 0.001
end = 0.004
[initial]
kind = "powerlaw"
alpha = -2.0
[comminution]
k_b = 1.0
beta = 0.2
[mixing]
D = 0.005
[output]
every = 0.002
snapshots = [0.002]
""",
    # a bidisperse start (each rank makes its rows of the column shuffles), segregation and mixing
    "bidisperse": """
[lattice]
nz = 10
nx = 150
seed = 5
[time]
dt = 0.002
end = 1.0
[initial]
kind = "bidisperse"
small = 0.5
large = 1.0
fraction_small = 0.3
[segregation]
k_s = 1.0
[mixing]
D = 0.002
""",
    # closed comminution (events over eligible cells) through cycles of crushing (row shuffles)
    "closed-cycles": """
[lattice]
nz = 7
nx = 3000
seed = 3
[time]
dt = 0.01
[initial]
kind = "powerlaw"
alpha = -2.0
[comminution]
k_b = 5.0
beta = 0.3
[cycles]
count = 4
[output]
snapshots = [0.0, 1.0]
""",
}
# x-neighbour means, sparse (event) comminution
SCENES["x-neighbours"] = vary(SCENES["z-neighbours"], ("dt = 0.0002", "dt = 0.001"),
                              ('[rates]\nconversion = "literal"\n', ""), ("k_b = 0.5", "k_b = 0.05"),
                              ('mean = "z-neighbours"', 'mean = "x-neighbours"'))
# segregation too fast for dt from the first step (c0 = k_s dt/dz = 0.23): every step
# split into k >= 2 sub-steps (1036 in 500 steps), k agreed by a maximum over the ranks
SCENES["substeps"] = vary(SCENES["open"], ("k_s = 1.0", "k_s = 10.0"))
# sub-steps with z-neighbour means (two halo rows), literal conversion, a small c_max
SCENES["substeps-z"] = vary(SCENES["z-neighbours"], ("dt = 0.0002", "dt = 0.002"), ("end = 1.0", "end = 0.5"),
                            ("k_s = 1.0", "k_s = 5.0"), ('mean = "z-neighbours"', 'mean = "z-neighbours"\nc_max = 0.05'))
# New scenes take per-band sub-steps (each pair of rows its own k); this one the lattice-wide k
SCENES["substeps-lattice"] = vary(SCENES["substeps"], ("k_s = 10.0", 'k_s = 10.0\nsubstep_k = "lattice"'))


@pytest.fixture(scope="module")
def serial_outputs(tmp_path_factory):
    """The serial build's output of each scene, made once."""
    d = tmp_path_factory.mktemp("serial")
    out = {}
    for name, text in SCENES.items():
        scene = write_scene(d / f"{name}.toml", text)
        ok(serial("run", scene, "-o", d / f"{name}.h5", *QUIET))
        out[name] = (scene, d / f"{name}.h5")
    return out


@pytest.mark.parametrize("ranks", [1, 2, 3])
@pytest.mark.parametrize("name", list(SCENES))
def test_split_run_is_the_serial_file(serial_outputs, tmp_path, name, ranks):
    scene, reference = serial_outputs[name]
    out = tmp_path / "out.h5"
    ok(mpirun(ranks, "run", scene, "-o", out, *QUIET))
    assert_identical(reference, out)  # datasets, attributes and the file's bytes
    if name.startswith("substeps"):
        h5py = pytest.importorskip("h5py")
        with h5py.File(reference, "r") as f:  # the steps were split, so this tests sub-steps
            assert f.attrs["segregation_substeps"] > 2 * f.attrs["steps"]
            # per band, pairs of rows took different k (so the split's agreement on them is tested)
            assert (f.attrs["segregation_pair_substeps_skipped"] > 0) == (name != "substeps-lattice")


@pytest.mark.process
@pytest.mark.parametrize("damaged", [False, True])
def test_checkpoint_of_two_ranks_resumes_on_three(tmp_path, damaged):
    scene = write_scene(tmp_path / "long.toml", vary(SCENES["open"], ("end = 0.5", "end = 20.0"),
                                                     ("checkpoint_every = 0.1", "checkpoint_every = 0.2")))
    reference = tmp_path / "serial.h5"
    ok(serial("run", scene, "-o", reference, *QUIET))

    out = tmp_path / "split.h5"
    ck = tmp_path / "split.h5.run" / "checkpoint.h5"
    # Rank 0 holds at step 500 (the others wait on it), after the checkpoints of steps
    # 200 and 400; it says so in a file (-q: no records on stderr).
    held = tmp_path / "held.json"
    proc = subprocess.Popen(mpirun_args(2, "run", scene, "-o", out, *QUIET), stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, stdin=subprocess.DEVNULL, text=True,
                            env=hold_env(500, notify=held, env=MPI_ENV))
    with running(popen=proc):
        assert wait_for(held, proc), proc.communicate()
        assert ck.exists(), "no checkpoint before the hold"
        proc.send_signal(signal.SIGTERM)  # mpirun passes it on; rank 0 checkpoints and the others quit
        _, err = proc.communicate(timeout=HANG)
    assert "checkpoint written" in err, err
    assert not out.exists() and ck.exists()

    if damaged:
        # The newest checkpoint cut short: rank 0 finds it out before the others are
        # told anything, warns, and resumes from the one before.
        assert (ck.parent / "checkpoint_prev.h5").exists()
        ck.write_bytes(ck.read_bytes()[: ck.stat().st_size // 2])
    r = mpirun(3, "resume", out, *QUIET)
    ok(r)
    assert ("using the previous checkpoint " + str(ck.parent / "checkpoint_prev.h5") + " instead" in r.stderr) == damaged, r.stderr
    assert_identical(reference, out)


@pytest.mark.parametrize("name, end, later", [("open", "0.25", "0.5"), ("blocks", "0.005", "0.01"),
                                              ("substeps", "0.25", "0.5")])
def test_finished_file_of_three_ranks_extends_on_two(tmp_path, name, end, later):
    # The file's lattice and its snapshots are read back block by block and scattered.
    scene = write_scene(tmp_path / "s.toml", vary(SCENES[name], (f"end = {later}", f"end = {end}")))
    a, b = tmp_path / "serial.h5", tmp_path / "split.h5"
    ok(serial("run", scene, "-o", a, *QUIET))
    ok(serial("resume", a, "--end", later, *QUIET))
    ok(mpirun(3, "run", scene, "-o", b, *QUIET))
    ok(mpirun(2, "resume", b, "--end", later, *QUIET))
    assert_identical(a, b)


def test_the_mpi_build_says_which_mpi_in_its_version():
    # grainca --version names the MPI library it runs with (docs/hpc.md: check it before
    # mpirun), here the one whose mpirun runs it.
    r = mpirun(1, "--version")
    assert r.returncode == 0, r.stderr
    (line,) = [x for x in r.stdout.splitlines() if x.startswith("MPI:")]
    m = re.fullmatch(r"MPI: +(Open MPI|MPICH|Intel\(R\) MPI Library)\D*([\d.]+)\S* \(MPI \d\.\d\)", line)
    assert m, line
    launcher = subprocess.run(["mpirun", "--version"], capture_output=True, text=True, timeout=60).stdout
    assert m.group(2) in launcher, (line, launcher)


def test_too_many_ranks_for_the_rows_is_bad_input(tmp_path):
    scene = write_scene(tmp_path / "s.toml", vary(SCENES["open"], ("nz = 23", "nz = 2")))
    r = mpirun(3, "run", scene, "-o", tmp_path / "o.h5", "-q")
    assert r.returncode == 2  # mpirun passes on rank 0's exit code
    assert grainca_error(r.stderr) == ("lattice.nz = 2 rows cannot be split over 3 MPI ranks "
                             "(each rank needs at least 1 row); use at most 2 ranks")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["s.toml"]  # nothing written


def test_an_error_in_a_step_stops_every_rank_with_the_serial_message(tmp_path):
    # Strict fixed steps: segregation's c passes 2 late in the run, on one rank's rows: the
    # maximum is agreed, so every rank stops at the same step and rank 0 reports what the
    # serial build does.
    # (The snapshot at 0.25 is 62.5 steps of dt = 0.004, refused: 0.252 is 63.)
    scene = write_scene(tmp_path / "s.toml", vary(SCENES["open"], ("dt = 0.001", "dt = 0.004"), ("end = 0.5", "end = 50"),
                                                  ("snapshots = [0.0, 0.25]", "snapshots = [0.0, 0.252]"),
                                                  ("k_s = 1.0", 'k_s = 1.0\nsubsteps = "off"')))
    s = serial("run", scene, "-o", tmp_path / "a.h5", *QUIET)
    assert s.returncode == 2 and "segregation: c = rate*dt reaches" in s.stderr
    r = mpirun(3, "run", scene, "-o", tmp_path / "b.h5", *QUIET, timeout=HANG)
    assert r.returncode == 2
    assert grainca_error(r.stderr) == one_error_line(s.stderr)
    assert not (tmp_path / "b.h5").exists()


def test_a_sweep_under_mpirun_splits_each_member_and_writes_the_same_files(tmp_path):
    sweep = write_scene(tmp_path / "sweep.toml", '[sweep]\nmode = "product"\n[sweep.vary]\n"lattice.seed" = [1, 2]\n'
                        '"mixing.D" = [0.001, 0.005]\n' + SCENES["open"])
    a, b = tmp_path / "serial", tmp_path / "split"
    ok(serial("sweep", sweep, "-o", a, *QUIET))
    ok(mpirun(3, "sweep", sweep, "-o", b, *QUIET))
    members = sorted(p.name for p in a.glob("m*.h5"))
    assert members == ["m0000.h5", "m0001.h5", "m0002.h5", "m0003.h5"]
    assert sorted(p.name for p in b.glob("m*.h5")) == members
    for m in members:
        assert_identical(a / m, b / m)
    assert (a / "index.h5").read_bytes() == (b / "index.h5").read_bytes()


def test_ranks_with_threads_give_the_same_file(serial_outputs, tmp_path):
    # Hybrid: 2 ranks of 2 OpenMP threads on a lattice large enough for the threads to
    # share the loops (each band above 2^16 cells); mpirun must not pin a rank to one core.
    scene, reference = serial_outputs["blocks"]
    out = tmp_path / "out.h5"
    ok(mpirun(2, "run", scene, "-o", out, "-q", "-t", "2", bind=False))
    assert_identical(reference, out)


# A [flow] scene: its stations split over the ranks (docs/flow.md, "MPI by station").
# Five stations of the "open" scene (every rule; records, checkpoints, snapshots) fed by
# an inflow of another grading: on 2 ranks blocks of 2 and 3 stations, on 3 of 1, 2, 2.
# At the top u dt / dx = 0.01, 2 cells a step cross each boundary of the top row.
FLOW = SCENES["open"] + """
[flow]
stations = 5
dx = 0.1
[flow.inflow]
kind = "bidisperse"
small = 0.3
large = 1.0
fraction_small = 0.5
"""


@pytest.fixture(scope="module")
def serial_flow(tmp_path_factory):
    d = tmp_path_factory.mktemp("serial_flow")
    scene = write_scene(d / "flow.toml", FLOW)
    ok(serial("run", scene, "-o", d / "flow.h5", *QUIET))
    h5py = pytest.importorskip("h5py")
    with h5py.File(d / "flow.h5", "r") as f:  # grains did cross every boundary, and the outflow
        assert f.attrs["stations"] == 5 and f["outflow_grading"][-1].sum() > 0
    return scene, d / "flow.h5"


@pytest.mark.parametrize("ranks", [1, 2, 3, 5])
def test_flow_split_by_station_is_the_serial_file(serial_flow, tmp_path, ranks):
    scene, reference = serial_flow
    out = tmp_path / "out.h5"
    ok(mpirun(ranks, "run", scene, "-o", out, *QUIET))
    assert_identical(reference, out)  # datasets, attributes and the file's bytes


def test_flow_stations_with_threads_give_the_same_file(tmp_path):
    # 2 ranks of 2 threads, each station 69000 cells (above 2^16), so that the threads
    # share every station's loops and advection's.
    scene = write_scene(tmp_path / "s.toml", vary(FLOW, ("nx = 200", "nx = 3000"), ("stations = 5", "stations = 3"),
                                                  ("end = 0.5", "end = 0.02"), ("every = 0.05", "every = 0.01"),
                                                  ("checkpoint_every = 0.1", "checkpoint_every = 0.01"),
                                                  ("snapshots = [0.0, 0.25]", "snapshots = [0.01]")))
    a, b = tmp_path / "serial.h5", tmp_path / "split.h5"
    ok(serial("run", scene, "-o", a, *QUIET))
    ok(mpirun(2, "run", scene, "-o", b, "-q", "-t", "2", bind=False))
    assert_identical(a, b)


@pytest.mark.process
def test_flow_checkpoint_of_two_ranks_resumes_on_three(serial_flow, tmp_path):
    scene, reference = serial_flow
    out = tmp_path / "split.h5"
    ck = tmp_path / "split.h5.run" / "checkpoint.h5"
    # Rank 0 holds at step 250, after the checkpoints of steps 100 and 200.
    held = tmp_path / "held.json"
    proc = subprocess.Popen(mpirun_args(2, "run", scene, "-o", out, *QUIET), stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, stdin=subprocess.DEVNULL, text=True,
                            env=hold_env(250, notify=held, env=MPI_ENV))
    with running(popen=proc):
        assert wait_for(held, proc), proc.communicate()
        assert ck.exists(), "no checkpoint before the hold"
        proc.send_signal(signal.SIGTERM)  # rank 0 checkpoints (step 250) and the others quit
        _, err = proc.communicate(timeout=HANG)
    assert "checkpoint written" in err, err
    assert not out.exists() and ck.exists()
    ok(mpirun(3, "resume", out, *QUIET))
    assert_identical(reference, out)


def test_flow_finished_file_of_three_ranks_extends_on_one(tmp_path):
    scene = write_scene(tmp_path / "s.toml", vary(FLOW, ("end = 0.5", "end = 0.25")))
    a, b = tmp_path / "serial.h5", tmp_path / "split.h5"
    ok(serial("run", scene, "-o", a, *QUIET))
    ok(serial("resume", a, "--end", "0.5", *QUIET))
    ok(mpirun(3, "run", scene, "-o", b, *QUIET))
    ok(mpirun(1, "resume", b, "--end", "0.5", *QUIET))
    assert_identical(a, b)


def test_flow_error_on_a_station_of_the_last_rank_is_the_serial_message(tmp_path):
    # Strict segregation, fixed steps: c passes 2 at step 27, first on station 3 or 4 (the
    # last rank's of 3: stations 0-2, which no later station feeds, pass 2 only at step
    # 50, asserted below). The ranks agree on the lowest failing station; its rank tells
    # rank 0, which prints the serial message, and nothing hangs.
    def strict(stations):
        return write_scene(tmp_path / f"s{stations}.toml", vary(
            FLOW, ("dt = 0.001", "dt = 0.03"), ("end = 0.5", "end = 6.0"), ("k_s = 1.0", 'k_s = 1.0\nsubsteps = "off"'),
            ("every = 0.05\ncheckpoint_every = 0.1\nsnapshots = [0.0, 0.25]\n", ""), ("stations = 5", f"stations = {stations}"),
            ('kind = "bidisperse"\nsmall = 0.3', 'kind = "layered"\nsmall = 0.3')))
    s = serial("run", strict(5), "-o", tmp_path / "a.h5", *QUIET)
    assert s.returncode == 2 and "at step 27;" in one_error_line(s.stderr), s.stderr
    first = serial("run", strict(3), "-o", tmp_path / "c.h5", *QUIET)
    assert first.returncode == 2 and "at step 50;" in one_error_line(first.stderr), first.stderr
    for ranks in (2, 3):
        r = mpirun(ranks, "run", strict(5), "-o", tmp_path / "b.h5", *QUIET)
        assert r.returncode == 2
        assert grainca_error(r.stderr) == one_error_line(s.stderr)
        assert not (tmp_path / "b.h5").exists() and not (tmp_path / "b.h5.run").exists()


def test_more_ranks_than_stations_is_bad_input(tmp_path):
    scene = write_scene(tmp_path / "s.toml", vary(FLOW, ("stations = 5", "stations = 2")))
    r = mpirun(3, "run", scene, "-o", tmp_path / "o.h5", "-q")
    assert r.returncode == 2
    assert grainca_error(r.stderr) == ("flow.stations = 2 stations cannot be split over 3 MPI ranks "
                                       "(each rank needs at least 1 station); use at most 2 ranks")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["s.toml"]  # nothing written


def test_a_sweep_of_flow_scenes_under_mpirun_splits_each_members_stations(tmp_path):
    # Each member a channel, its stations split over 3 ranks (blocks of 1, 2, 2): the
    # serial sweep's files and index, byte for byte.
    sweep = write_scene(tmp_path / "sweep.toml", FLOW + '[sweep.vary]\n"lattice.seed" = [1, 2]\n"flow.dx" = [0.1, 0.2]\n')
    a, b = tmp_path / "serial", tmp_path / "split"
    ok(serial("sweep", sweep, "-o", a, *QUIET))
    ok(mpirun(3, "sweep", sweep, "-o", b, *QUIET))
    members = sorted(p.name for p in a.glob("m*.h5"))
    assert members == ["m0000.h5", "m0001.h5", "m0002.h5", "m0003.h5"]
    for m in members:
        assert_identical(a / m, b / m)
    assert (a / "index.h5").read_bytes() == (b / "index.h5").read_bytes()
    h5py = pytest.importorskip("h5py")
    with h5py.File(b / "index.h5", "r") as f:
        assert f["mean_size"].shape[-2:] == (5, f["z"].shape[0]) and f["station"].shape == (5,)
