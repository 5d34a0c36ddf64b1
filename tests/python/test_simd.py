"""Every SIMD path of the Philox generator and the kernels gives the same run, bit for
bit, on every thread count.

The engine picks the widest path the CPU has (AVX-512, AVX2, SSE2) at run time;
GRAINCA_SIMD caps it. A path the CPU lacks falls back to a narrower one, so on an
older CPU some of these runs repeat a path: the test still holds, it only proves less
(which paths ran is printed by each child and checked below where the CPU has them).
"""

import copy
import json
import os
import subprocess
import sys

import pytest

import grainca
from _grainca_cli import HANG

# Each scene takes a different path through the dispatched code: segregation's dense
# decisions on 16-bit halves (with ties read on further bits), on whole 32-bit words,
# the event layout (every pair-row's bound below 1/16 at this dt), a neighbour mean and
# an inclined shear. Odd N_z leaves a row unpaired in each half-step, and N_x not a
# multiple of 4, 16 or 128 leaves a partial vector and a partial chunk at each row's
# end: the places where a wider path's tail handling differs from a narrower one's.
# Each has at least 2^16 cells (parallel_min_cells), below which every thread count
# runs on one thread and the thread counts would prove nothing.
SCENES = {
    "dense-16": {"lattice": {"nz": 12, "nx": 5471, "seed": 11}, "time": {"dt": 0.01, "end": 1.0},
                 "initial": {"kind": "powerlaw", "alpha": -2.0},
                 "comminution": {"k_b": 2.0, "beta": 0.3}, "segregation": {"k_s": 1.0}, "mixing": {"D": 0.004}},
    "dense-32": {"lattice": {"nz": 13, "nx": 5043, "seed": 5}, "time": {"dt": 0.008, "end": 1.0},
                 "initial": {"kind": "powerlaw", "alpha": -1.5},
                 "comminution": {"k_b": 1.0, "beta": 0.2},
                 "segregation": {"k_s": 1.0, "draws": "dense"}, "mixing": {"D": 0.003},
                 "rates": {"draw_bits": 32, "conversion": "literal"}},
    "events": {"lattice": {"nz": 15, "nx": 4373, "seed": 2}, "time": {"dt": 0.0008, "end": 1.0},
               "initial": {"kind": "powerlaw", "alpha": -2.0},
               "comminution": {"k_b": 1.0, "beta": 0.2}, "segregation": {"k_s": 1.0}, "mixing": {"D": 0.001}},
    "neighbours-inclined": {"lattice": {"nz": 10, "nx": 6571, "seed": 9}, "time": {"dt": 0.01, "end": 1.0},
                            "shear": {"profile": "inclined"}, "initial": {"kind": "bidisperse"},
                            "segregation": {"k_s": 1.0, "mean": "x-neighbours"}, "mixing": {"D": 0.002}},
}

CHILD = r"""
import hashlib, json, sys
import grainca
sc, steps = json.loads(sys.argv[1]), int(sys.argv[2])
out = [grainca._core.simd_width()]
for threads in (1, 2, 3):
    sim = grainca.Simulation(sc, threads=threads)
    sim.run(steps=steps)
    out.append(":".join(str(x) for x in (hashlib.sha256(sim.lattice.tobytes()).hexdigest(),
                                          sim.crushes, sim.segregation_swaps, sim.mixing_swaps)))
print(" ".join(out))
"""


def _cpu_flags():
    try:
        with open("/proc/cpuinfo") as f:
            return set(next(line for line in f if line.startswith("flags")).split(":")[1].split())
    except (OSError, StopIteration):
        return set()


@pytest.mark.parametrize("name", sorted(SCENES))
def test_every_simd_width_gives_the_same_bits(name):
    lattice = SCENES[name]["lattice"]
    assert lattice["nz"] * lattice["nx"] >= grainca._core.parallel_min_cells, "too small to share the loops"
    outs = {}
    for cap in ("sse2", "avx2", "avx512"):
        env = dict(os.environ, GRAINCA_SIMD=cap, OMP_WAIT_POLICY="PASSIVE")
        r = subprocess.run([sys.executable, "-c", CHILD, json.dumps(SCENES[name]), "30"], env=env,
                           capture_output=True, text=True, timeout=HANG)
        assert r.returncode == 0, r.stderr
        outs[cap] = r.stdout.split()
    widths = {cap: o[0] for cap, o in outs.items()}
    # every path and every thread count (1, 2, 3) gave one and the same run
    results = {run for o in outs.values() for run in o[1:]}
    assert len(results) == 1, outs
    # and that run did something: a hash of an unchanged lattice would agree trivially
    _, crushes, seg, mix = next(iter(results)).split(":")
    assert int(seg) > 0 and int(mix) > 0
    if "comminution" in SCENES[name]:
        assert int(crushes) > 0
    flags = _cpu_flags()
    if os.uname().machine == "x86_64":
        assert widths["sse2"] == "sse2"
        if "avx2" in flags:
            assert widths["avx2"] == "avx2"
        if "avx512f" in flags:
            assert widths["avx512"] == "avx512"


def test_the_events_scene_draws_by_events():
    # The "events" scene is there to run the event layout on every path: if a change of
    # threshold sent its pair-rows back to a word per pair, its bits would equal the
    # dense layout's and the test above would cover one layout less without saying so.
    sc = SCENES["events"]
    dense = copy.deepcopy(sc)
    dense["segregation"]["draws"] = "dense"
    a, b = grainca.Simulation(sc), grainca.Simulation(dense)
    a.run(steps=60)
    b.run(steps=60)
    assert a.segregation_swaps > 0
    assert not (a.lattice == b.lattice).all()


def test_an_unknown_cap_is_ignored_with_a_warning():
    child = "import grainca; print(grainca._core.simd_width())"
    runs = {}
    for cap in ("", "sse", "avx512"):
        env = dict(os.environ, GRAINCA_SIMD=cap)
        r = subprocess.run([sys.executable, "-c", child], env=env, capture_output=True, text=True, timeout=HANG)
        assert r.returncode == 0, r.stderr
        runs[cap] = r
    # "sse" is no path: it caps nothing (the widest path runs, as with no cap) and says so
    assert runs["sse"].stdout == runs[""].stdout == runs["avx512"].stdout
    assert "GRAINCA_SIMD=sse is not one of sse2, avx2, avx512" in runs["sse"].stderr
    # an empty value is no value, and avx512 is a known cap: neither warns
    assert "GRAINCA_SIMD" not in runs[""].stderr + runs["avx512"].stderr
