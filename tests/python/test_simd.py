"""Every SIMD path of the Philox generator gives the same run, bit for bit.

The engine picks the widest path the CPU has (AVX-512, AVX2, SSE2) at run time;
GRAINCA_SIMD caps it. A path the CPU lacks falls back to a narrower one, so on an
older CPU some of these runs repeat a path: the test still holds, it only proves less
(which paths ran is printed by each child and checked below where the CPU has them).
"""

import hashlib
import os
import subprocess
import sys

import pytest

CHILD = r"""
import hashlib, sys
import grainca
sc = {"lattice": {"nz": 12, "nx": 300, "seed": 11}, "time": {"dt": 0.01, "end": 1.0},
      "initial": {"kind": "powerlaw", "alpha": -2.0},
      "comminution": {"k_b": 2.0, "beta": 0.3}, "segregation": {"k_s": 1.0}, "mixing": {"D": 0.004}}
sim = grainca.Simulation(sc, threads=2)
sim.run(steps=60)
print(grainca._core.simd_width(), hashlib.sha256(sim.lattice.tobytes()).hexdigest(),
      sim.crushes, sim.segregation_swaps, sim.mixing_swaps)
"""


def _cpu_flags():
    try:
        with open("/proc/cpuinfo") as f:
            return set(next(line for line in f if line.startswith("flags")).split(":")[1].split())
    except (OSError, StopIteration):
        return set()


def test_every_simd_width_gives_the_same_bits():
    outs = {}
    for cap in ("sse2", "avx2", "avx512"):
        env = dict(os.environ, GRAINCA_SIMD=cap, OMP_WAIT_POLICY="PASSIVE")
        r = subprocess.run([sys.executable, "-c", CHILD], env=env, capture_output=True, text=True, timeout=120)
        assert r.returncode == 0, r.stderr
        outs[cap] = r.stdout.split()
    widths = {cap: o[0] for cap, o in outs.items()}
    results = {tuple(o[1:]) for o in outs.values()}
    assert len(results) == 1, outs
    assert int(outs["sse2"][2]) > 0 and int(outs["sse2"][3]) > 0 and int(outs["sse2"][4]) > 0
    flags = _cpu_flags()
    if os.uname().machine == "x86_64":
        assert widths["sse2"] == "sse2"
        if "avx2" in flags:
            assert widths["avx2"] == "avx2"
        if "avx512f" in flags:
            assert widths["avx512"] == "avx512"
