"""What grainca.fit costs against the number of observations: wall time and peak memory
of one CA fit (a fixed, small budget of model runs) of a 16 x 400 segregation and mixing
scene, for observations at many times (1 height row each) and at many heights (11 times).

    python benchmarks/fit_scaling.py                       # the installed grainca
    python benchmarks/fit_scaling.py --package /tmp/old    # another checkout's python/ (with its _core)
    python benchmarks/fit_scaling.py --times 1000,10000 --heights 1000000

Each fit runs in a process of its own, so that its peak resident memory (ru_maxrss) is
its own; the data are made in that process too and counted in it (8 bytes a value). Not
a test: it asserts nothing (docs/fitting.md quotes its output).
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time

SCENE = {
    "lattice": {"nz": 16, "nx": 400, "seed": 4},
    "time": {"dt": 0.01, "end": 1.5},
    "initial": {"kind": "bidisperse", "small": 0.5, "large": 1.0},
    "segregation": {"k_s": 0.5},
    "mixing": {"D": 0.002},
}

CHILD = r"""
import json, resource, sys, time
import numpy as np
sys.path[:0] = [p for p in sys.argv[2:3] if p]
import grainca
scene, (kind, n) = json.loads(sys.argv[1])["scene"], json.loads(sys.argv[1])["case"]
# observations: the scene's own row means, read at the times and heights asked for
ref = grainca.observe(scene, np.linspace(0.0, 1.5, 151))
if kind == "times":
    t, z = np.linspace(0.0, 1.5, n), np.array([0.5])
else:
    t, z = np.linspace(0.0, 1.5, 11), (np.arange(n) + 0.5) / n
mt = np.array([np.interp(t, ref["time"], col) for col in ref["mean_size"].T]).T   # (times, rows)
m = np.array([np.interp(z, ref["z"], row) for row in mt])                          # (times, heights)
del mt
t0 = time.perf_counter()
res = grainca.fit(scene, {"time": t, "z": z, "mean_size": m}, {"segregation.k_s": (0.1, 2.0)}, model="ca",
                  bootstrap=0, scan=2, max_evaluations=8, threads=1)
wall = time.perf_counter() - t0
print(json.dumps({"values": m.size, "wall": wall, "evaluations": res.n_evaluations,
                  "k_s": res.values["segregation.k_s"],
                  "rss": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024}))
"""


def one(case, package, timeout):
    arg = json.dumps({"scene": SCENE, "case": case})
    t0 = time.perf_counter()
    try:
        r = subprocess.run([sys.executable, "-c", CHILD, arg, package or ""], capture_output=True, text=True,
                           timeout=timeout)
    except subprocess.TimeoutExpired:
        return {"case": case, "error": f"killed after {timeout} s", "wall": time.perf_counter() - t0}
    if r.returncode != 0:
        return {"case": case, "error": (r.stderr.strip().splitlines() or ["?"])[-1]}
    return {"case": case, **json.loads(r.stdout.strip().splitlines()[-1])}


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--package", default=None, help="a folder holding the grainca package to measure instead")
    p.add_argument("--times", default="1000,10000,100000,1000000", help="observation times (one height)")
    p.add_argument("--heights", default="1000000", help="observation heights (11 times)")
    p.add_argument("--timeout", type=float, default=1800.0, help="seconds before a fit is killed")
    args = p.parse_args(argv)
    cases = [("times", int(n)) for n in args.times.split(",") if n] + \
            [("heights", int(n)) for n in args.heights.split(",") if n]
    print(f"{'observations':>24} {'values':>9} {'wall s':>8} {'evaluations':>11} {'peak RSS MB':>11} "
          f"{'per value, B':>12}  k_s")
    for case in cases:
        r = one(case, args.package, args.timeout)
        what = f"{case[1]} {case[0]}" + (" x 1 height" if case[0] == "times" else " x 11 times")
        if "error" in r:
            print(f"{what:>24}  {r['error']}")
            continue
        print(f"{what:>24} {r['values']:>9} {r['wall']:>8.2f} {r['evaluations']:>11} {r['rss'] / 1e6:>11.0f} "
              f"{r['rss'] / r['values']:>12.0f}  {r['k_s']:.4f}", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
