"""How grainca installs (README, "Setting up"): the executable inside the package and the
launcher pip puts on PATH, the build folder of a read-only checkout, and tools/setup.sh
for a normal user. The wheel on a bare machine is test_wheel.py."""

from __future__ import annotations

import json
import os
import re
import shutil
import signal
import stat
import subprocess
import sys
import sysconfig
import tempfile
from pathlib import Path

import pytest

import grainca
from grainca import executable
from _grainca_cli import ENV, HANG, hold_env, running, wait_event

REPO = Path(__file__).resolve().parents[2]


def test_the_executable_is_inside_the_package(monkeypatch):
    # There a repaired wheel's RPATH reaches the bundled libraries (tools/wheel.sh).
    monkeypatch.delenv("GRAINCA_EXE", raising=False)
    p = executable.packaged()
    assert p.parent == Path(grainca.__file__).resolve().parent / "bin"
    assert executable.find_executable() == str(p)
    monkeypatch.setenv("GRAINCA_EXE", "/elsewhere/grainca")
    assert executable.find_executable() == "/elsewhere/grainca"


@pytest.mark.process
def test_the_grainca_on_path_becomes_the_packaged_executable(tmp_path):
    """pip's bin/grainca is a launcher; it replaces itself by the executable (one
    process: its PID, its signals, its exit codes), and never imports the package."""
    launcher = Path(sysconfig.get_path("scripts")) / "grainca"
    assert launcher.is_file(), "pip install puts a grainca on PATH"
    r = subprocess.run([launcher, "--version"], capture_output=True, text=True, timeout=120, env=ENV)
    ref = subprocess.run([executable.packaged(), "--version"], capture_output=True, text=True, timeout=120, env=ENV)
    assert r.returncode == 0 and r.stdout == ref.stdout and r.stderr == ""
    # A launcher that imported grainca would load numpy and scipy first (seconds on a
    # busy machine): -X importtime lists every import up to the exec.
    r = subprocess.run([sys.executable, "-X", "importtime", launcher, "--version"], capture_output=True, text=True,
                       timeout=120, env=ENV)
    assert r.returncode == 0 and r.stdout == ref.stdout
    imported = [line.rsplit("|", 1)[-1].strip() for line in r.stderr.splitlines() if line.startswith("import time:")]
    assert "importlib.util" in imported or "importlib" in imported, r.stderr
    assert not [m for m in imported if m.split(".")[0] in ("grainca", "numpy", "scipy")], imported
    # The same process: while the run holds at a step, the launcher's PID is the
    # executable, and SIGTERM to it is the executable's checkpoint of that step and exit 3.
    p = subprocess.Popen([launcher, "run", REPO / "scenes" / "quick.toml", "-o", tmp_path / "o.h5",
                          "--progress-format", "json"], stdin=subprocess.DEVNULL, stdout=subprocess.PIPE,
                         stderr=subprocess.PIPE, text=True, env=hold_env(3))
    with running(popen=p):
        assert wait_event(p, "hold")["step"] == 3
        exe_of_pid = os.path.realpath(f"/proc/{p.pid}/exe")
        p.send_signal(signal.SIGTERM)
        assert p.wait(timeout=HANG) == 3
    assert exe_of_pid == os.path.realpath(executable.packaged())
    assert grainca.open(tmp_path / "o.h5").steps == 3  # the checkpoint of the held step


def _run_as_nobody_ok() -> str | None:
    if os.geteuid() != 0 or not shutil.which("setpriv"):
        return "needs root and setpriv to run tools/setup.sh as a normal user"
    for d in [REPO, *REPO.parents]:
        if not d.stat().st_mode & stat.S_IXOTH:
            return f"{d} is not open to other users"
    return None


@pytest.fixture
def nobody_home():
    """A folder the user nobody can use (pytest's own are root's alone)."""
    reason = _run_as_nobody_ok()
    if reason:
        pytest.skip(reason)
    d = Path(tempfile.mkdtemp(prefix="grainca-nobody-"))
    try:
        d.chmod(0o755)
        yield d
    finally:
        shutil.rmtree(d)


def _setup_as_nobody(home: Path, missing: str, python: str) -> subprocess.CompletedProcess:
    """tools/setup.sh as the user nobody, with a dpkg that says `missing` is not
    installed (and every other package is): nothing can be installed for real."""
    fake = home / "bin"
    fake.mkdir(mode=0o755)
    (fake / "dpkg").write_text(f'#!/bin/sh\n[ "$2" = "{missing}" ] && exit 1\nexit 0\n')
    (fake / "dpkg").chmod(0o755)
    env = {"PATH": f"{fake}:/usr/bin:/bin", "HOME": str(home), "PYTHON": python, "LANG": "C.UTF-8"}
    return subprocess.run(["setpriv", "--reuid=nobody", "--regid=nogroup", "--clear-groups", "bash",
                           str(REPO / "tools" / "setup.sh")], capture_output=True, text=True, timeout=300, env=env,
                          stdin=subprocess.DEVNULL, cwd=home)


def test_setup_as_a_normal_user_names_the_missing_packages_and_installs_nothing(nobody_home):
    r = _setup_as_nobody(nobody_home, "libhdf5-dev", "/usr/bin/python3")
    assert r.returncode == 1, r.stdout + r.stderr
    assert "setup: these Debian packages are missing: libhdf5-dev\n" in r.stderr
    assert "  sudo apt-get install --no-install-recommends libhdf5-dev\n" in r.stderr
    assert "installing" not in r.stdout + r.stderr and "building" not in r.stdout + r.stderr


def test_setup_as_a_normal_user_outside_a_venv_refuses_before_building(nobody_home):
    debian = Path("/usr/bin/python3")
    if not debian.is_file():
        pytest.skip("needs a system python3 in /usr/bin")
    r = _setup_as_nobody(nobody_home, "none-missing", str(debian))
    assert r.returncode == 1, r.stdout + r.stderr
    assert "setup: no virtual environment is active, and pip would install into " in r.stderr
    assert "python3 -m venv ~/venvs/grainca && . ~/venvs/grainca/bin/activate" in r.stderr
    assert "building" not in r.stdout


BACKEND = r"""
import json, sys
sys.path.insert(0, sys.argv[1])
import grainca_build
print(json.dumps(grainca_build._settings(json.loads(sys.argv[2]))))
"""


def _backend_settings(tree: Path, given: dict, read_only: bool, env=None) -> dict:
    argv = [sys.executable, "-c", BACKEND, str(REPO / "tools" / "build_backend"), json.dumps(given)]
    if read_only:
        # A read-only bind mount of the tree in a mount namespace of its own: root
        # cannot write there either, and the mount ends with the process.
        script = 'mount --bind -o ro "$1" "$1" && cd "$1" && shift && exec "$@"'
        argv = ["unshare", "--mount", "--propagation", "private", "sh", "-c", script, "sh", str(tree), *argv]
    r = subprocess.run(argv, cwd=tree, capture_output=True, text=True, timeout=120,
                       env=dict(os.environ, **(env or {})))
    assert r.returncode == 0, r.stderr
    return json.loads(r.stdout)


def test_the_build_folder_is_kept_only_where_the_checkout_can_be_written(tmp_path):
    tree = tmp_path / "checkout"
    tree.mkdir()
    # A checkout that can be written keeps the CMake build between installs ...
    assert _backend_settings(tree, {}, read_only=False) == {"build-dir": "build/{wheel_tag}"}
    # ... unless pip or the environment says where.
    assert _backend_settings(tree, {"build-dir": "/tmp/b"}, read_only=False) == {"build-dir": "/tmp/b"}
    assert _backend_settings(tree, {}, read_only=False, env={"SKBUILD_BUILD_DIR": "/tmp/b"}) == {}
    # A build/ folder someone else made, or a read-only checkout: scikit-build-core's
    # temporary folder.
    if os.geteuid() != 0 or not shutil.which("unshare"):
        pytest.skip("needs root and unshare for a read-only bind mount")
    assert _backend_settings(tree, {}, read_only=True) == {}
    (tree / "build" / "cp3-other").mkdir(parents=True)
    assert _backend_settings(tree, {}, read_only=True) == {}


def _version(**env) -> tuple[str, dict]:
    r = subprocess.run([executable.find_executable(), "--version"], capture_output=True, text=True, timeout=120,
                       env=dict(ENV, **env))
    assert r.returncode == 0 and r.stderr == "", r.stderr
    first, *rest = r.stdout.splitlines()
    return first, dict((k, v.strip()) for k, v in (line.split(":", 1) for line in rest))


def _cpu_flags() -> set:
    try:
        with open("/proc/cpuinfo") as f:
            return set(next(line for line in f if line.startswith("flags")).split(":")[1].split())
    except (OSError, StopIteration):
        return set()


def test_version_says_what_the_build_holds():
    first, v = _version(OMP_NUM_THREADS="3", GRAINCA_SIMD="")
    assert first == f"grainca {grainca.__version__} (scene schema v1, output format {grainca._core.format_version})"
    assert sorted(v) == ["HDF5", "MPI", "OpenMP", "commit", "kernels", "philox"]
    assert v["commit"] == grainca._core.build_commit   # one build: the module's and the executable's
    if os.uname().machine == "x86_64":
        # The portable build: every hot loop in three clones, and GCC's resolver runs
        # the widest the CPU has; every Philox path, the widest the CPU has.
        flags = _cpu_flags()
        widest = "avx512f" if "avx512f" in flags else "avx2" if "avx2" in flags else "default"
        assert v["kernels"] == f"clones avx512f, avx2, default; this CPU runs {widest}"
        assert v["philox"] == f"avx512, avx2, sse2; this process runs {grainca._core.simd_width()}"
        assert v["philox"].endswith({"avx512f": "avx512", "avx2": "avx2", "default": "sse2"}[widest])
        _, capped = _version(GRAINCA_SIMD="sse2")
        assert capped["philox"] == "avx512, avx2, sse2; this process runs sse2 (GRAINCA_SIMD=sse2)"
        assert capped["kernels"] == v["kernels"]  # the clones are chosen at load time, not capped
    if grainca.have_openmp:
        # the wait policy: grainca's spin unless the environment chose one (test_wait_policy.py)
        assert re.fullmatch(r"\d\.\d, up to 3 threads, wait .+", v["OpenMP"]), v["OpenMP"]
    else:
        assert v["OpenMP"].startswith("none")
    assert v["MPI"].startswith("none (a serial build")
    # HDF5's version is that of the library the executable loads (a wheel's own copy),
    # which says it in its data.
    ldd = shutil.which("ldd")
    if ldd:
        out = subprocess.run([ldd, executable.find_executable()], capture_output=True, text=True, timeout=60).stdout
        (lib,) = [line.split("=>")[1].split()[0] for line in out.splitlines()
                  if "libhdf5" in line and "_hl" not in line and "=>" in line]
        m = re.search(rb"HDF5 library version: (\d+\.\d+\.\d+)", Path(lib).read_bytes())
        assert m and v["HDF5"] == m.group(1).decode(), (lib, v["HDF5"])
    else:
        assert re.fullmatch(r"\d+\.\d+\.\d+", v["HDF5"])
