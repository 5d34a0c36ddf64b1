"""Property-based fuzzing of the scene parser (hypothesis) and of the executable
(random byte strings as scenes and as files): nothing crashes, every rejection is
a ValueError from Python and exit code 2 with one line from the executable."""

from __future__ import annotations

import copy
import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import grainca
from _grainca_cli import run

BASE = {
    "lattice": {"nz": 4, "nx": 8, "seed": 1},
    "time": {"dt": 0.1, "end": 1.0},
    "initial": {"kind": "powerlaw", "alpha": -2.0},
    "comminution": {"k_b": 1.0, "beta": 0.2},
    "segregation": {"k_s": 0.5, "mean": "row"},
    "mixing": {"D": 0.001},
    "rates": {"conversion": "calibrated"},
    "output": {"every": 0.1, "snapshots": [0.5]},
}

scalars = st.one_of(
    st.booleans(),
    st.integers(min_value=-(2**63), max_value=2**63 - 1),
    st.integers(min_value=-(2**70), max_value=2**70),
    st.floats(allow_nan=True, allow_infinity=True),
    st.text(max_size=12),
)
values = st.recursive(scalars, lambda inner: st.one_of(st.lists(inner, max_size=4),
                                                       st.dictionaries(st.text(max_size=6), inner, max_size=3)),
                      max_leaves=8)
keys = st.sampled_from(sorted({f"{t}.{k}" for t, kv in BASE.items() for k in kv}
                              | {"lattice.bogus", "time.end", "shear.profile", "cycles.count", "initial.small",
                                 "initial.order", "comminution.neighbourhood", "output.checkpoint_every"}))


@st.composite
def mutated_scenes(draw):
    sc = copy.deepcopy(BASE)
    for _ in range(draw(st.integers(1, 3))):
        table, key = draw(keys).split(".")
        action = draw(st.sampled_from(["set", "set", "delete", "drop table"]))
        if action == "drop table":
            sc.pop(table, None)
        elif action == "delete":
            sc.get(table, {}).pop(key, None)
        else:
            sc.setdefault(table, {})[key] = draw(values)
    return sc


def acceptable_error(e: Exception) -> bool:
    return isinstance(e, ValueError) and str(e) and "\n" not in str(e)


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(mutated_scenes())
def test_parser_accepts_or_names_the_problem(scene):
    try:
        canonical = grainca.validate_scene(scene)
    except Exception as e:  # noqa: BLE001 - the property is about which exceptions
        assert acceptable_error(e), repr(e)
        return
    # Valid: the canonical form is a fixed point, through the dict and through the text.
    assert grainca.validate_scene(canonical) == canonical
    assert grainca._core.parse_scene(grainca._core.scene_text(canonical)) == canonical
    for v in (canonical["time"]["dt"], canonical["time"].get("end", 1.0)):
        assert math.isfinite(v) and v > 0


@settings(max_examples=300, deadline=None)
@given(st.text(max_size=200))
def test_parser_on_random_text(text):
    try:
        grainca._core.parse_scene(text)
    except Exception as e:  # noqa: BLE001
        assert acceptable_error(e), repr(e)


@settings(max_examples=200, deadline=None)
@given(st.data())
def test_parser_on_damaged_scene_text(data):
    text = grainca._core.scene_text(BASE)
    chars = list(text)
    for _ in range(data.draw(st.integers(1, 4))):
        i = data.draw(st.integers(0, len(chars) - 1))
        chars[i] = data.draw(st.sampled_from(list("=[]\"'.,-+0123456789aenif \n#{}")))
    try:
        grainca._core.parse_scene("".join(chars))
    except Exception as e:  # noqa: BLE001
        assert acceptable_error(e), repr(e)


def random_inputs(n=16, seed=2024):
    rng = np.random.default_rng(seed)
    canonical = grainca._core.scene_text(BASE).encode()
    out = [b"", b"\x00", b"\x89HDF\r\n\x1a\n" + rng.bytes(600)]  # an HDF5 signature, then junk
    for k in range(n):
        if k % 2:
            out.append(rng.bytes(int(rng.integers(1, 4000))))
        else:  # a real scene with random bytes spliced in
            b = bytearray(canonical)
            for _ in range(int(rng.integers(1, 6))):
                b[int(rng.integers(0, len(b)))] = int(rng.integers(0, 256))
            out.append(bytes(b))
    return out


@pytest.mark.parametrize("k", range(19))
def test_executable_on_random_bytes(tmp_path, k):
    data = random_inputs()[k]
    p = tmp_path / "input"
    p.write_bytes(data)
    for args in (("check", p), ("info", p), ("resume", p), ("run", p, "-o", tmp_path / "out.h5", "--threads", 1)):
        r = run(*args)
        assert r.returncode >= 0, f"{args[0]} died of signal {-r.returncode}"  # no crash, no core dump
        if args[0] in ("info", "resume"):
            assert r.returncode == 2, r.stderr
        assert r.returncode in (0, 2), r.stderr
        if r.returncode == 2:
            lines = r.stderr.splitlines()
            assert len(lines) == 1 and lines[0].startswith("grainca: error: "), r.stderr
        assert "Traceback" not in r.stderr
    names = sorted(q.name for q in tmp_path.iterdir())
    assert names in (["input"], ["input", "out.h5"])  # out.h5 only if the spliced scene was still valid
