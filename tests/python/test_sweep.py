"""Sweeps of scenes (docs/sweeps.md): `grainca sweep`, and grainca.sweep on a process
pool and on dask.distributed, give member outputs identical, byte for byte, to a
plain `grainca run` of the member's scene; a bad member fails alone; a rerun runs
nothing and an interrupted sweep finishes only what is missing; the index is one
xarray Dataset holding the members' values; bad sweep files are refused in one line."""

from __future__ import annotations

import json
import os
import re
import shutil
import signal
from concurrent.futures import ProcessPoolExecutor, ThreadPoolExecutor
from pathlib import Path

import numpy as np
import pytest

import grainca
from _grainca_cli import HANG, assert_identical, hold_env, one_error_line, run, running, wait_for

h5py = pytest.importorskip("h5py")
xr = pytest.importorskip("xarray")
pytest.importorskip("h5netcdf")

# All three rules and a snapshot on 20 x 64 cells, 300 steps: milliseconds a member.
BASE = """
[lattice]
nz = 20
nx = 64
seed = 1
[time]
dt = 0.005
end = 1.5
[initial]
kind = "powerlaw"
alpha = -2
[comminution]
beta = 0.3
[segregation]
k_s = 0.5
[mixing]
D = 0.002
[output]
every = 0.1
snapshots = [0.75]
"""

# Strict fixed steps, so that a member with k_s = 1000 is refused (by default it would
# be split into sub-steps and run).
STRICT = BASE.replace("k_s = 0.5\n", "k_s = 0.5\nsubsteps = \"off\"\n")

# Written seed first: the dimensions come in key order all the same (lattice.seed, segregation.k_s).
PRODUCT = '[sweep.vary]\n"segregation.k_s" = [0.25, 1.0]\n"lattice.seed" = [1, 2, 3]\n' + BASE
PRODUCT_MEMBERS = [(seed, ks) for seed in (1, 2, 3) for ks in (0.25, 1.0)]   # row-major: k_s fastest

NEGATIVE_RATE = "segregation.k_s must be >= 0 (got -1)"


def write(path: Path, text: str) -> Path:
    path.write_text(text)
    return path


def names(n):
    return [f"m{k:04d}" for k in range(n)]


def stats(d: Path, skip=("index.h5",)):
    """(inode, mtime) of every file under d: what a run that changes nothing leaves alone."""
    return {str(p.relative_to(d)): (p.stat().st_ino, p.stat().st_mtime_ns)
            for p in sorted(d.rglob("*")) if p.name not in skip}


def plain_run(scene: Path, out: Path, threads=2) -> Path:
    out.parent.mkdir(exist_ok=True)
    r = run("run", scene, "-o", out, "--threads", threads, "--quiet")
    assert r.returncode == 0, r.stderr
    return out


class CountingExecutor(ThreadPoolExecutor):
    """Any Executor will do; this one also says which members it was given."""

    def __init__(self):
        super().__init__(max_workers=2)
        self.submitted = []

    def submit(self, fn, *args, **kwargs):
        self.submitted.append(args[2])   # run_member(exe, directory, name, threads)
        return super().submit(fn, *args, **kwargs)


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    """A product sweep run by the executable, and every member run plainly (on another
    thread count) from its scene file."""
    d = tmp_path_factory.mktemp("sweep")
    sweep = write(d / "sweep.toml", PRODUCT)
    r = run("sweep", sweep, "-o", d / "exe", "--quiet")
    assert r.returncode == 0, r.stderr
    assert r.stderr == ""
    for n in names(6):
        plain_run(d / "exe" / f"{n}.toml", d / "plain" / f"{n}.h5")
    return d


def test_members_are_the_product_in_row_major_order_and_equal_plain_runs(reference):
    exe = reference / "exe"
    assert sorted(p.name for p in exe.iterdir()) == sorted(
        ["index.h5"] + [f"{n}.toml" for n in names(6)] + [f"{n}.h5" for n in names(6)])
    for n, (seed, ks) in zip(names(6), PRODUCT_MEMBERS):
        sc = grainca.load_scene(exe / f"{n}.toml")
        assert (sc["lattice"]["seed"], sc["segregation"]["k_s"]) == (seed, ks), n
        assert sc["lattice"]["nx"] == 64 and sc["mixing"]["D"] == 0.002   # the rest is the base's
        assert_identical(exe / f"{n}.h5", reference / "plain" / f"{n}.h5")


def test_python_sweep_on_a_process_pool_equals_the_executable(reference, tmp_path):
    with ProcessPoolExecutor(max_workers=2) as pool:
        res = grainca.sweep(reference / "sweep.toml", tmp_path / "pool", executor=pool)
    assert res.failed == []
    assert sorted(res.ran) == names(6)
    assert [m.name for m in res.members] == names(6)
    assert [(m.params["lattice.seed"], m.params["segregation.k_s"]) for m in res.members] == PRODUCT_MEMBERS
    for m in res.members:
        assert m.status == "complete" and m.error == ""
        assert m.path == str(tmp_path / "pool" / f"{m.name}.h5")
        assert_identical(m.path, reference / "exe" / f"{m.name}.h5")
    # The index too: it is written from the directory alone.
    assert Path(res.index).read_bytes() == (reference / "exe" / "index.h5").read_bytes()


def test_python_sweep_on_dask_equals_the_executable(reference, tmp_path):
    distributed = pytest.importorskip("distributed")
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                  dashboard_address=None) as cluster, distributed.Client(cluster) as client:
        res = grainca.sweep(reference / "sweep.toml", tmp_path / "dask", executor=client.get_executor())
        # A member that fails while running (c too large for its dt) fails alone there too.
        bad = write(tmp_path / "bad.toml", '[sweep.vary]\n"segregation.k_s" = [0.5, 1000.0, 0.25]\n' + STRICT)
        with pytest.warns(grainca.SweepWarning, match=re.escape("member m0001 (segregation.k_s = 1000.0): "
                                                                "segregation: c = rate*dt reaches ")):
            failing = grainca.sweep(bad, tmp_path / "dask-bad", executor=client.get_executor(pure=False))
    assert [(m.name, m.status) for m in failing.failed] == [("m0001", "failed")]
    assert sorted(failing.ran) == ["m0000", "m0001", "m0002"]
    for n in ("m0000", "m0002"):
        r = run("run", tmp_path / "dask-bad" / f"{n}.toml", "-o", tmp_path / f"plain-{n}.h5", "-q")
        assert r.returncode == 0, r.stderr
        assert_identical(tmp_path / "dask-bad" / f"{n}.h5", tmp_path / f"plain-{n}.h5")
    assert res.failed == []
    assert sorted(res.ran) == names(6)
    for m in res.members:
        assert_identical(m.path, reference / "exe" / f"{m.name}.h5")
    with xr.open_dataset(reference / "exe" / "index.h5", engine="h5netcdf") as ds:
        xr.testing.assert_identical(res.to_xarray(), ds.load())


MPI_POOL_SCRIPT = """
import sys
import grainca
from mpi4py.futures import MPIPoolExecutor

if __name__ == "__main__":
    with MPIPoolExecutor() as pool:
        res = grainca.sweep(sys.argv[1], sys.argv[2], executor=pool)
    print(len(res.members), len(res.failed), " ".join(sorted(res.ran)))
"""


def test_python_sweep_on_mpi4py_futures_equals_the_executable(reference, tmp_path):
    # mpirun -n 3 python -m mpi4py.futures: rank 0 runs the script, ranks 1-2 are the pool.
    try:
        import mpi4py  # noqa: F401
    except ImportError:
        if os.environ.get("CI"):
            pytest.fail("mpi4py is missing (tools/setup.sh installs the [mpi] extra)")
        pytest.skip("mpi4py is not installed")
    if not shutil.which("mpirun"):
        pytest.fail("mpirun is missing (tools/setup.sh installs OpenMPI)")
    import subprocess
    import sys

    script = write(tmp_path / "run_sweep.py", MPI_POOL_SCRIPT)
    env = dict(os.environ, OMPI_ALLOW_RUN_AS_ROOT="1", OMPI_ALLOW_RUN_AS_ROOT_CONFIRM="1",
               OMPI_MCA_btl="self,vader", OMP_WAIT_POLICY="PASSIVE")
    r = subprocess.run(["mpirun", "-n", "3", "--oversubscribe", sys.executable, "-m", "mpi4py.futures", str(script),
                        str(reference / "sweep.toml"), str(tmp_path / "mpi")],
                       capture_output=True, text=True, timeout=HANG, env=env, stdin=subprocess.DEVNULL)
    assert r.returncode == 0, r.stderr
    assert r.stdout.split() == ["6", "0", *names(6)]
    for n in names(6):
        assert_identical(tmp_path / "mpi" / f"{n}.h5", reference / "exe" / f"{n}.h5")
    assert (tmp_path / "mpi" / "index.h5").read_bytes() == (reference / "exe" / "index.h5").read_bytes()


# As a newcomer writes it: no `if __name__ == "__main__":` guard (a script, a notebook
# cell, the REPL). A process pool that re-imports the script would break every member.
UNGUARDED_SCRIPT = """
import sys
import grainca
res = grainca.sweep(sys.argv[1], sys.argv[2])
print(len(res.members), len(res.failed), " ".join(sorted(res.ran)))
"""


def test_the_default_executor_needs_no_main_guard(reference, tmp_path):
    import subprocess
    import sys

    script = write(tmp_path / "unguarded.py", UNGUARDED_SCRIPT)
    r = subprocess.run([sys.executable, str(script), str(reference / "sweep.toml"), str(tmp_path / "d")],
                       capture_output=True, text=True, timeout=HANG, stdin=subprocess.DEVNULL,
                       env=dict(os.environ, OMP_WAIT_POLICY="PASSIVE"))
    assert r.returncode == 0, r.stderr
    assert r.stdout.split() == ["6", "0", *names(6)]
    assert r.stderr == ""   # not a terminal: no progress bar
    for n in names(6):
        assert_identical(tmp_path / "d" / f"{n}.h5", reference / "exe" / f"{n}.h5")
    assert (tmp_path / "d" / "index.h5").read_bytes() == (reference / "exe" / "index.h5").read_bytes()


INTERRUPTED_SWEEP_SCRIPT = """
import sys
import grainca
try:
    grainca.sweep(sys.argv[1], sys.argv[2])
except KeyboardInterrupt:
    print("KeyboardInterrupt")
    sys.exit(3)
"""


@pytest.mark.process
def test_ctrl_c_on_the_default_executor_checkpoints_the_running_members(tmp_path):
    import subprocess
    import sys

    # Checkpoints every 10 steps, so a member that has written one has taken steps: the
    # signal is sent only then (under load a member may start slowly).
    sweep = write(tmp_path / "slow.toml", '[sweep.vary]\n"lattice.seed" = [1, 2]\n' + SLOW.replace(
        "end = 5.0", "end = 20.0").replace("every = 0.1\n", "every = 0.1\ncheckpoint_every = 0.05\n"))
    script = write(tmp_path / "cut.py", INTERRUPTED_SWEEP_SCRIPT)
    d = tmp_path / "d"
    # The signal goes to the Python process alone (a notebook's interrupt): the
    # default executor must pass it on to the members' processes.
    # Each member holds at step 20 (GRAINCA_HOLD_AT_STEP), after its checkpoint of step 10.
    p = subprocess.Popen([sys.executable, str(script), str(sweep), str(d)], stdout=subprocess.PIPE,
                         stderr=subprocess.PIPE, text=True, stdin=subprocess.DEVNULL, start_new_session=True,
                         env=hold_env(20))
    with running(popen=p):
        for n in ("m0000", "m0001"):
            assert wait_for(d / f"{n}.h5.run" / "checkpoint.h5", p), p.communicate()
        p.send_signal(signal.SIGINT)
        out, err = p.communicate(timeout=HANG)
    assert p.returncode == 3 and out.strip() == "KeyboardInterrupt", out + err
    for n in ("m0000", "m0001"):
        assert (d / f"{n}.h5.run" / "checkpoint.h5").is_file() and not (d / f"{n}.h5").exists()
        assert 10 <= grainca.open(d / f"{n}.h5").steps <= 20   # stopped mid-run, at or before the hold


def test_the_index_is_one_dataset_along_the_swept_keys(reference):
    exe = reference / "exe"
    with xr.open_dataset(exe / "index.h5", engine="h5netcdf") as ds:
        nt = h5py.File(exe / "m0000.h5", "r")["time"].shape[0]
        assert dict(ds.sizes) == {"lattice_seed": 3, "segregation_k_s": 2, "time": nt, "z": 20}
        assert ds["lattice_seed"].dtype == np.int64 and list(ds["lattice_seed"].values) == [1, 2, 3]
        assert list(ds["segregation_k_s"].values) == [0.25, 1.0]
        assert ds["segregation_k_s"].attrs["key"] == "segregation.k_s"
        assert ds.mean_size.dims == ("lattice_seed", "segregation_k_s", "time", "z")
        assert ds.crushes.dims == ("lattice_seed", "segregation_k_s", "time")
        assert ds.name.values.tolist() == [["m0000", "m0001"], ["m0002", "m0003"], ["m0004", "m0005"]]
        assert (ds.status.values == 1).all() and ds.status.dtype == np.int8
        assert (ds.error.values == "").all()
        assert ds.attrs["format"] == "grainca-sweep" and ds.attrs["format_version"] == 1
        assert ds.attrs["grainca_version"] == grainca.__version__
        assert ds.attrs["sweep"] == PRODUCT
        for n, (seed, ks) in zip(names(6), PRODUCT_MEMBERS):
            m = ds.sel(lattice_seed=seed, segregation_k_s=ks)
            assert str(m.name.values) == n
            with h5py.File(exe / f"{n}.h5", "r") as f:
                assert np.array_equal(ds.time.values, f["time"][:])
                assert np.array_equal(ds.z.values, f["z"][:])
                assert m.mean_size.values.tobytes() == f["mean_size"][:].tobytes()
                for c in ("crushes", "segregation_swaps", "mixing_swaps"):
                    assert np.array_equal(m[c].values, f[c][:]), c
        # The seeds differ, so the members do.
        assert not np.array_equal(ds.mean_size.isel(lattice_seed=0), ds.mean_size.isel(lattice_seed=1))


def test_an_index_of_grainca_0_2_0_with_dotted_names_still_opens_draws_and_is_rewritten(reference, tmp_path):
    """grainca <= 0.2.0 named the index's dimensions by the dotted keys: such an index
    is made here from this one (the same datasets, the scales renamed, and no
    strings_crc32, which came later)."""
    d = tmp_path / "old"
    shutil.copytree(reference / "exe", d)
    with h5py.File(d / "index.h5", "r+") as f:
        del f.attrs["strings_crc32"]
        for key in ("lattice.seed", "segregation.k_s"):
            f.move(key.replace(".", "_"), key)
            f[key].make_scale(key)
    with xr.open_dataset(d / "index.h5", engine="h5netcdf") as ds:
        assert ds.mean_size.dims == ("lattice.seed", "segregation.k_s", "time", "z")
        assert list(ds["segregation.k_s"].values) == [0.25, 1.0]
    from grainca import figures

    fig = figures.sweep_grid(d / "index.h5")
    labels = [ax.get_title() for ax in fig.axes if ax.get_title()]
    assert any("k_s = 0.25" in t for t in labels) and any("seed = 3" in t for t in labels), labels
    import matplotlib.pyplot as plt

    plt.close(fig)
    # A rerun finds every member complete and writes the index as this grainca does.
    r = run("sweep", reference / "sweep.toml", "-o", d, "--quiet")
    assert r.returncode == 0, r.stderr
    assert (d / "index.h5").read_bytes() == (reference / "exe" / "index.h5").read_bytes()


def test_index_only_rewrites_the_same_index(reference, tmp_path):
    d = tmp_path / "copy"
    shutil.copytree(reference / "exe", d)
    (d / "index.h5").unlink()
    r = run("sweep", reference / "sweep.toml", "-o", d, "--index-only")
    assert r.returncode == 0 and r.stderr == "", r.stderr
    assert (d / "index.h5").read_bytes() == (reference / "exe" / "index.h5").read_bytes()


def test_zip_mode_has_a_member_dimension_and_final_means_when_times_differ(tmp_path):
    sweep = write(tmp_path / "zip.toml", '[sweep]\nmode = "zip"\n[sweep.vary]\n"time.end" = [0.5, 1.0]\n'
                  '"segregation.mean" = ["row", "x-neighbours"]\n' + BASE)
    r = run("sweep", sweep, "-o", tmp_path / "zip", "--quiet")
    assert r.returncode == 0, r.stderr
    with xr.open_dataset(tmp_path / "zip" / "index.h5", engine="h5netcdf") as ds:
        assert dict(ds.sizes) == {"member": 2, "z": 20}
        assert list(ds.member.values) == [0, 1]
        assert ds["time_end"].dims == ("member",) and list(ds["time_end"].values) == [0.5, 1.0]
        assert list(ds["segregation_mean"].values) == ["row", "x-neighbours"]
        assert ds["segregation_mean"].attrs["key"] == "segregation.mean"
        assert {"time_end", "segregation_mean"} <= set(ds.coords)
        assert "mean_size" not in ds and "time" not in ds     # the records do not line up
        assert ds.final_mean_size.dims == ("member", "z")
        for k in range(2):
            with h5py.File(tmp_path / "zip" / f"m{k:04d}.h5", "r") as f:
                assert ds.final_mean_size.values[k].tobytes() == f["mean_size"][-1].tobytes()
                assert f["time"][-1] == [0.5, 1.0][k]


def test_a_bad_member_fails_alone_with_the_validators_message(tmp_path):
    sweep = write(tmp_path / "bad.toml", '[sweep.vary]\n"segregation.k_s" = [0.5, -1, 1.0]\n' + BASE)
    d = tmp_path / "exe"
    r = run("sweep", sweep, "-o", d)
    assert r.returncode == 2
    # and the one line a sweep ends with, terminal or not
    assert r.stderr.splitlines() == [f"grainca: member m0001 (segregation.k_s = -1): {NEGATIVE_RATE}",
                                     f"grainca: 2 of 3 members complete; index {d}/index.h5"]
    assert (d / "m0000.h5").is_file() and (d / "m0002.h5").is_file()
    assert not (d / "m0001.h5").exists() and not (d / "m0001.h5.run").exists()
    # Its scene file is there, as rendered, and `grainca check` says the same.
    c = run("check", d / "m0001.toml")
    assert c.returncode == 2 and one_error_line(c.stderr) == NEGATIVE_RATE
    with xr.open_dataset(d / "index.h5", engine="h5netcdf") as ds:
        assert list(ds.status.values) == [1, 0, 1]
        assert list(ds.error.values) == ["", NEGATIVE_RATE, ""]
        assert np.isnan(ds.mean_size.values[1]).all() and not np.isnan(ds.mean_size.values[[0, 2]]).any()
        assert (ds.crushes.values[1] == 0).all()

    # From Python, on the default executor (local threads waiting on member processes).
    with pytest.warns(grainca.SweepWarning, match=re.escape(f"member m0001 (segregation.k_s = -1): {NEGATIVE_RATE}")):
        res = grainca.sweep(sweep, tmp_path / "py")
    assert sorted(res.ran) == ["m0000", "m0002"]
    assert [(m.name, m.status, m.error) for m in res.failed] == [("m0001", "not run", NEGATIVE_RATE)]
    for n in ("m0000", "m0002"):
        assert_identical(tmp_path / "py" / f"{n}.h5", d / f"{n}.h5")
    assert (tmp_path / "py" / "index.h5").read_bytes() == (d / "index.h5").read_bytes()


def test_a_member_that_fails_while_running_is_recorded_and_the_others_run(tmp_path):
    # k_s = 1000 passes the parser but not the check against the initial lattice (exit
    # 2, as in run); a directory where m0002's output must be written is an I/O failure
    # (1), met when the run ends (the run directory is made under a name of its process's
    # own, so nothing can be put in its way beforehand).
    sweep = write(tmp_path / "s.toml", '[sweep.vary]\n"segregation.k_s" = [0.5, 1000.0, 0.25]\n' + STRICT)
    d = tmp_path / "exe"
    assert run("sweep", sweep, "-o", d, "--plan").returncode == 0
    (d / "m0002.h5.part").mkdir()
    (d / "m0002.h5.part" / "x").write_text("in the way")
    r = run("sweep", sweep, "-o", d)
    assert r.returncode == 1, r.stderr
    lines = r.stderr.splitlines()
    assert len(lines) == 3 and lines[2] == f"grainca: 1 of 3 members complete; index {d}/index.h5", r.stderr
    assert lines[0].startswith("grainca: member m0001 (segregation.k_s = 1000.0): segregation: c = rate*dt reaches ")
    assert lines[1].startswith(f"grainca: member m0002 (segregation.k_s = 0.25): cannot create {d}/m0002.h5.part")
    too_fast = lines[0].split("): ", 1)[1]
    assert (d / "m0001.error").read_text() == too_fast + "\n"
    assert (d / "m0000.h5").is_file() and not (d / "m0001.h5").exists() and not (d / "m0001.h5.run").exists()
    with xr.open_dataset(d / "index.h5", engine="h5netcdf") as ds:
        assert list(ds.status.values) == [1, 0, 0]
        assert ds.error.values[1] == too_fast
        assert ds.error.values[2].startswith("cannot create ")

    # The way cleared, a rerun runs what failed; m0001 fails again, alone (exit 2 now).
    (d / "m0002.h5.part" / "x").unlink()
    (d / "m0002.h5.part").rmdir()
    r = run("sweep", sweep, "-o", d)
    assert r.returncode == 2 and r.stderr.splitlines()[1:] == [f"grainca: 2 of 3 members complete; index {d}/index.h5"]
    assert (d / "m0002.h5").is_file() and not (d / "m0002.error").exists()

    # Python reports the same failure, from the member's own process.
    with pytest.warns(grainca.SweepWarning, match="member m0001"):
        res = grainca.sweep(sweep, tmp_path / "py", executor=CountingExecutor())
    assert [(m.name, m.status, m.error) for m in res.failed] == [("m0001", "failed", too_fast)]
    assert (tmp_path / "py" / "m0001.error").read_text() == too_fast + "\n"
    assert (tmp_path / "py" / "index.h5").read_bytes() == (d / "index.h5").read_bytes()


def test_a_rerun_of_a_finished_sweep_runs_nothing(reference, tmp_path):
    d = tmp_path / "again"
    shutil.copytree(reference / "exe", d, copy_function=shutil.copy2)
    before = stats(d)
    r = run("sweep", reference / "sweep.toml", "-o", d, "--progress")
    assert r.returncode == 0, r.stderr
    assert r.stderr.splitlines() == [f"grainca: 6 of 6 members complete; index {d}/index.h5"]
    assert stats(d) == before
    ex = CountingExecutor()
    with ex:
        res = grainca.sweep(reference / "sweep.toml", d, executor=ex)
    assert ex.submitted == [] and res.ran == [] and res.failed == []
    assert stats(d) == before


# Members of about 0.3 s each on one thread, so that a signal lands inside the second.
SLOW = BASE.replace("nx = 64", "nx = 4000").replace("end = 1.5", "end = 5.0")


@pytest.mark.process
def test_an_interrupted_sweep_finishes_only_what_is_missing(tmp_path):
    sweep = write(tmp_path / "slow.toml", '[sweep.vary]\n"lattice.seed" = [1, 2, 3]\n' + SLOW)
    d = tmp_path / "exe"
    # Member m0001 holds at step 50 and says so in a file (--quiet: no records on stderr).
    held = tmp_path / "held.json"
    with running("sweep", sweep, "-o", d, "--threads", 1, "--quiet", env=hold_env(50, "m0001.h5", held)) as p:
        assert wait_for(held, p), p.communicate()
        p.send_signal(signal.SIGINT)
        _, err = p.communicate(timeout=HANG)
    assert p.returncode == 3, err
    assert err.splitlines()[-1].startswith("grainca: interrupted member m0001 at step 50 ")
    assert err.splitlines()[-1].endswith(f"; checkpoint written; continue with: grainca sweep {sweep} -o {d}")
    assert (d / "m0000.h5").is_file() and (d / "m0001.h5.run" / "checkpoint.h5").is_file()
    assert not (d / "m0001.h5").exists() and not (d / "m0002.h5").exists() and not (d / "m0002.h5.run").exists()
    assert not (d / "index.h5").exists()
    py = tmp_path / "py"
    shutil.copytree(d, py, copy_function=shutil.copy2)
    first = {k: v for k, v in stats(d).items() if k.startswith("m0000")}

    # The executable resumes m0001 (a restart would find its run directory in the way) and runs m0002.
    r = run("sweep", sweep, "-o", d, "--threads", 1, "--progress")
    assert r.returncode == 0, r.stderr
    said = [line for line in r.stderr.splitlines() if line.startswith("grainca: member")]
    assert len(said) == 2, r.stderr
    assert said[0].startswith("grainca: member m0001 (lattice.seed = 2): resuming at step ")
    assert said[1] == "grainca: member m0002 (lattice.seed = 3): running"
    assert {k: v for k, v in stats(d).items() if k.startswith("m0000")} == first
    for n in ("m0001", "m0002"):
        assert_identical(d / f"{n}.h5", plain_run(d / f"{n}.toml", tmp_path / "plain" / f"{n}.h5"))

    # So does grainca.sweep, given the same interrupted directory.
    first = {k: v for k, v in stats(py).items() if k.startswith("m0000")}
    ex = CountingExecutor()
    with ex:
        res = grainca.sweep(sweep, py, executor=ex)
    assert sorted(ex.submitted) == ["m0001", "m0002"] and res.failed == []
    assert {k: v for k, v in stats(py).items() if k.startswith("m0000")} == first
    for n in ("m0001", "m0002"):
        assert_identical(py / f"{n}.h5", tmp_path / "plain" / f"{n}.h5")
    assert not (py / "m0001.h5.run").exists()


def test_a_file_in_a_members_way_is_never_replaced(reference, tmp_path):
    d = tmp_path / "clash"
    shutil.copytree(reference / "exe", d)
    shutil.copyfile(d / "m0001.h5", d / "m0000.h5")   # another scene's output where m0000's belongs
    held = (d / "m0000.h5").read_bytes()
    msg = f"{d}/m0000.h5 holds another scene (segregation.k_s differs); move it away to run this member"
    r = run("sweep", reference / "sweep.toml", "-o", d)
    assert r.returncode == 2
    assert r.stderr.splitlines() == [f"grainca: member m0000 (lattice.seed = 1, segregation.k_s = 0.25): {msg}",
                                     f"grainca: 5 of 6 members complete; index {d}/index.h5"]
    assert (d / "m0000.h5").read_bytes() == held
    with pytest.warns(grainca.SweepWarning, match="m0000"):
        res = grainca.sweep(reference / "sweep.toml", d, executor=CountingExecutor())
    assert res.ran == [] and [(m.name, m.error) for m in res.failed] == [("m0000", msg)]
    assert (d / "m0000.h5").read_bytes() == held
    with xr.open_dataset(d / "index.h5", engine="h5netcdf") as ds:
        assert ds.status.values.tolist() == [[0, 1], [1, 1], [1, 1]]
        assert ds.error.values[0, 0] == msg


def test_a_second_sweep_on_a_directory_being_swept_is_refused(tmp_path):
    import fcntl

    sweep = write(tmp_path / "s.toml", PRODUCT)
    d = tmp_path / "out"
    d.mkdir()
    fd = os.open(d, os.O_RDONLY)   # hold the lock a running sweep holds
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        r = run("sweep", sweep, "-o", d)
        assert r.returncode == 2
        assert one_error_line(r.stderr) == f"{d}/ is being run by another grainca process"
        assert list(d.iterdir()) == []
        # --plan runs nothing, so it may look while a sweep runs.
        assert run("sweep", sweep, "-o", d, "--plan").returncode == 0
    finally:
        os.close(fd)


def test_plan_writes_the_scenes_and_says_what_is_left(tmp_path):
    sweep = write(tmp_path / "bad.toml", '[sweep.vary]\n"segregation.k_s" = [0.5, -1, 1.0]\n' + BASE)
    d = tmp_path / "out"
    r = run("sweep", sweep, "-o", d, "--plan")
    assert r.returncode == 0 and r.stderr == "", r.stderr
    plan = [json.loads(line) for line in r.stdout.splitlines()]
    assert [p["name"] for p in plan] == names(3)
    assert [p["params"] for p in plan] == [{"segregation.k_s": 0.5}, {"segregation.k_s": -1}, {"segregation.k_s": 1.0}]
    assert [p["complete"] for p in plan] == [False] * 3
    assert ["error" in p for p in plan] == [False, True, False] and plan[1]["error"] == NEGATIVE_RATE
    assert plan[0]["scene"] == f"{d}/m0000.toml" and plan[0]["output"] == f"{d}/m0000.h5"
    assert sorted(p.name for p in d.iterdir()) == [f"{n}.toml" for n in names(3)]   # nothing run
    assert run("sweep", sweep, "-o", d, "--quiet").returncode == 2
    plan = [json.loads(line) for line in run("sweep", sweep, "-o", d, "--plan").stdout.splitlines()]
    assert [p["complete"] for p in plan] == [True, False, True]


GOOD_VARY = '[sweep.vary]\n"segregation.k_s" = [0.5, 1.0]\n'

BAD_SWEEPS = [
    ("unknown [sweep] key", "[sweep]\nmodes = \"zip\"\n" + GOOD_VARY + BASE,
     "unknown key sweep.modes (a [sweep] table holds base, mode and vary)"),
    ("empty list", '[sweep.vary]\n"segregation.k_s" = []\n' + BASE, 'sweep.vary."segregation.k_s" is an empty list'),
    ("unequal zip",
     '[sweep]\nmode = "zip"\n[sweep.vary]\n"segregation.k_s" = [0.5, 1.0]\n"lattice.seed" = [1, 2, 3]\n' + BASE,
     'sweep.mode = "zip" needs lists of equal length: sweep.vary."lattice.seed" has 3 values, '
     'sweep.vary."segregation.k_s" has 2'),
    ("not a scene key", '[sweep.vary]\n"segregation.k_x" = [0.5]\n' + BASE,
     'sweep.vary."segregation.k_x" is not a scene key (unknown key segregation.k_x (did you mean segregation.k_s?))'),
    ("not a scene table", '[sweep.vary]\n"segregaton.k_s" = [0.5]\n' + BASE,
     'sweep.vary."segregaton.k_s" is not a scene key (unknown table [segregaton] (did you mean [segregation]?))'),
    ("not a list", '[sweep.vary]\n"segregation.k_s" = 0.5\n' + BASE,
     'sweep.vary."segregation.k_s" must be a list of values, not a float'),
    ("base and inline", '[sweep]\nbase = "base.toml"\n' + GOOD_VARY + BASE,
     "sweep.base and an inline scene ([comminution], [initial], [lattice], [mixing], [output], [segregation], [time]) "
     "are both given; keep one"),
    ("bad mode", '[sweep]\nmode = "grid"\n' + GOOD_VARY + BASE,
     'sweep.mode must be one of "product", "zip" (got "grid")'),
    ("no vary", "[sweep]\n" + BASE, "sweep.vary is missing (it maps scene keys to lists of values)"),
]


@pytest.mark.parametrize("text,message", [c[1:] for c in BAD_SWEEPS], ids=[c[0] for c in BAD_SWEEPS])
def test_a_bad_sweep_file_exits_2_with_one_line_and_writes_nothing(tmp_path, text, message):
    sweep = write(tmp_path / "sweep.toml", text)
    write(tmp_path / "base.toml", BASE)
    for extra in ((), ("--plan",), ("--index-only",)):
        r = run("sweep", sweep, "-o", tmp_path / "out", *extra)
        assert r.returncode == 2, extra
        assert one_error_line(r.stderr) == message
        assert r.stdout == ""
    assert not (tmp_path / "out").exists()
    with pytest.raises(ValueError) as e:
        grainca.sweep(sweep, tmp_path / "out")
    assert str(e.value) == message
    assert not (tmp_path / "out").exists()


def test_the_base_can_be_a_scene_file_beside_the_sweep(reference, tmp_path):
    (tmp_path / "scenes").mkdir()
    write(tmp_path / "scenes" / "base.toml", BASE)
    sweep = write(tmp_path / "by_path.toml", '[sweep]\nbase = "scenes/base.toml"\n'
                  '[sweep.vary]\n"segregation.k_s" = [0.25, 1.0]\n"lattice.seed" = [1, 2, 3]\n')
    r = run("sweep", sweep, "-o", tmp_path / "out", "--quiet")
    assert r.returncode == 0, r.stderr
    for n in names(6):
        assert (tmp_path / "out" / f"{n}.h5").read_bytes() == (reference / "exe" / f"{n}.h5").read_bytes()


def test_the_example_sweep_runs_to_the_end(tmp_path):
    # The docs' example must keep working: every member valid, and none too fast for its dt.
    repo = Path(__file__).resolve().parents[2]
    r = run("sweep", repo / "scenes" / "sweeps" / "example.toml", "-o", tmp_path / "example", "--quiet")
    assert r.returncode == 0, r.stderr
    with xr.open_dataset(tmp_path / "example" / "index.h5", engine="h5netcdf") as ds:
        assert dict(ds.sizes)["mixing_D"] == 2 and dict(ds.sizes)["segregation_k_s"] == 3
        assert (ds.status.values == 1).all()


def test_info_on_an_index_says_what_it_is(reference):
    r = run("info", reference / "exe" / "index.h5")
    assert r.returncode == 2
    assert one_error_line(r.stderr) == (f"{reference / 'exe' / 'index.h5'}: a sweep's index, not a run's output "
                                        "(open it with xarray; docs/sweeps.md)")
