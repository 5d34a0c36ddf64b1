"""OpenMP's wait policy: grainca's short spin at a barrier unless the user chose one
(issue 22; cpp/include/grainca/parallel.hpp's wait_spin_count, docs/performance.md).

libgomp reads GOMP_SPINCOUNT once, when it is loaded, and OMP_DISPLAY_ENV=verbose makes
it print what it read: these tests check the value libgomp itself took, in the executable
(which sets it and executes itself again) and in Python (which sets it before it loads
grainca._core)."""

from __future__ import annotations

import os
import subprocess
import sys

import pytest

import grainca
from grainca import _core

from _grainca_cli import HANG, exe

pytestmark = pytest.mark.skipif(not _core.have_openmp, reason="a build without OpenMP has no wait policy")


def clean_env(**extra) -> dict:
    env = {k: v for k, v in os.environ.items() if k not in ("OMP_WAIT_POLICY", "GOMP_SPINCOUNT", "OMP_DISPLAY_ENV")}
    env.update(extra)
    return env


def libgomp_spin(stderr: str) -> str:
    """The GOMP_SPINCOUNT libgomp printed for OMP_DISPLAY_ENV (the last image's)."""
    for line in reversed(stderr.splitlines()):
        if "GOMP_SPINCOUNT" in line and "=" in line:
            return line.split("=", 1)[1].strip().strip("'")
    raise AssertionError(f"libgomp printed no GOMP_SPINCOUNT:\n{stderr}")


def test_python_and_the_engine_agree_on_the_spin():
    assert grainca._WAIT_SPIN_COUNT == _core.wait_spin_count


def test_the_executable_runs_with_grainca_spin_unless_told():
    r = subprocess.run([exe(), "--version"], capture_output=True, text=True, timeout=HANG,
                       env=clean_env(OMP_DISPLAY_ENV="verbose"))
    assert r.returncode == 0, r.stderr
    assert libgomp_spin(r.stderr) == _core.wait_spin_count
    assert f"GOMP_SPINCOUNT={_core.wait_spin_count} (grainca's default)" in r.stdout
    # libgomp printed its table once: the program executed itself again only once
    assert r.stderr.count("OPENMP DISPLAY ENVIRONMENT BEGIN") == 2, r.stderr  # once per image


def test_a_spin_or_policy_the_user_chose_is_kept():
    r = subprocess.run([exe(), "--version"], capture_output=True, text=True, timeout=HANG,
                       env=clean_env(OMP_DISPLAY_ENV="verbose", GOMP_SPINCOUNT="123"))
    assert r.returncode == 0, r.stderr
    assert libgomp_spin(r.stderr) == "123"
    assert r.stderr.count("OPENMP DISPLAY ENVIRONMENT BEGIN") == 1, r.stderr  # not executed again
    r = subprocess.run([exe(), "--version"], capture_output=True, text=True, timeout=HANG,
                       env=clean_env(OMP_WAIT_POLICY="active"))
    assert r.returncode == 0, r.stderr
    assert "OMP_WAIT_POLICY=active" in r.stdout and "GOMP_SPINCOUNT" not in r.stdout


def test_python_sets_the_spin_before_loading_the_engine():
    code = "import os, grainca; print(os.environ['GOMP_SPINCOUNT'])"
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=HANG,
                       env=clean_env(OMP_DISPLAY_ENV="verbose"))
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip() == _core.wait_spin_count
    assert libgomp_spin(r.stderr) == _core.wait_spin_count
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=HANG,
                       env=clean_env(GOMP_SPINCOUNT="77"))
    assert r.returncode == 0 and r.stdout.strip() == "77", r.stderr


def test_a_run_after_executing_itself_again_is_the_same_run(tmp_path):
    """The second image gets the same arguments and the same stdin: a run started with
    grainca's spin and one with the user's give the same bytes."""
    scene = tmp_path / "s.toml"
    scene.write_text('schema = 1\n[lattice]\nnz = 20\nnx = 64\nseed = 3\n[time]\ndt = 0.0005\nend = 0.05\n'
                     '[initial]\nkind = "powerlaw"\nalpha = -2.0\n[comminution]\nk_b = 1.0\nbeta = 0.2\n'
                     '[segregation]\nk_s = 1.0\n[mixing]\nD = 0.005\n')
    outs = []
    for name, env in (("a", clean_env()), ("b", clean_env(GOMP_SPINCOUNT="300000"))):
        out = tmp_path / f"{name}.h5"
        r = subprocess.run([exe(), "run", scene, "-o", out, "-q"], capture_output=True, text=True, timeout=HANG,
                           env=env, stdin=subprocess.DEVNULL)
        assert r.returncode == 0, r.stderr
        outs.append(grainca.open(out))
    assert (outs[0].lattice == outs[1].lattice).all()
    assert outs[0].mean_size.tobytes() == outs[1].mean_size.tobytes()
