import copy
import os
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
