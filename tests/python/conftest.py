import copy
import os
import shutil
import subprocess
import sys

import pytest

sys.path.insert(0, os.path.dirname(__file__))  # reference.py

REPO = os.path.abspath(os.path.join(os.path.dirname(__file__), "..", ".."))


def scene(**tables):
    """A small valid scene; keyword tables replace (or, given None, remove) the defaults."""
    base = {
        "lattice": {"nz": 8, "nx": 16, "seed": 1},
        "time": {"dt": 0.01, "end": 0.1},
        "initial": {"kind": "powerlaw", "alpha": -2.0},
    }
    for k, v in tables.items():
        if v is None:
            base.pop(k, None)
        else:
            base[k] = copy.deepcopy(v)
    return base


@pytest.fixture
def make_scene():
    return scene


@pytest.fixture
def small_disk(tmp_path):
    """mount(size) mounts a tmpfs of `size` KiB on one directory (root only), in place of
    the one mounted before; it is unmounted when the test ends."""
    mnt = tmp_path / "disk"
    mnt.mkdir()
    mounted = []

    def mount(kib):
        if mounted:
            subprocess.run(["umount", str(mnt)], check=True)
            mounted.clear()
        r = subprocess.run(["mount", "-t", "tmpfs", "-o", f"size={kib}k", "tmpfs", str(mnt)],
                           capture_output=True, text=True)
        if r.returncode != 0:
            pytest.skip(f"cannot mount a small tmpfs to fill up (needs root): {r.stderr.strip()}")
        mounted.append(True)
        return mnt

    if os.geteuid() != 0 or shutil.which("mount") is None:
        pytest.skip("filling a disk needs a small tmpfs, and mounting one needs root")
    yield mount
    if mounted:
        subprocess.run(["umount", str(mnt)], check=True)
