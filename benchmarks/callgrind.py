"""Instructions per cell-update of the engine's step, counted by callgrind: repeatable on
a loaded machine, where wall times are not (docs/performance.md, "Instruction counts").

    python benchmarks/callgrind.py                      # this checkout's headers
    python benchmarks/callgrind.py --include OLD/cpp/include --old-scenes   # another engine

Compiles benchmarks/count_step.cpp against the headers with the portable build's flags
(-O3 -ffp-contract=off -fno-trapping-math, OpenMP, no -march: the kernels' clones pick
AVX2 on an AVX2 machine), runs each workload's warm-up step uncounted and then STEPS
steps inside the counted function, on one thread, and prints instructions per
cell-update. --old-scenes leaves out segregation.draws (an engine before it refuses the
key); --draws dense asks this engine for the dense layout, --draw-bits 32 for a word per
decision (rates.draw_bits; an engine before it refuses the key).
"""

import argparse
import json
import os
import re
import subprocess
import sys
import tempfile

HERE = os.path.dirname(os.path.abspath(__file__))


def toml(sc):
    out = []
    for table, kv in sc.items():
        out.append(f"[{table}]")
        for k, v in kv.items():
            out.append(f"{k} = {json.dumps(v)}")
    return "\n".join(out) + "\n"


def scene(nz, nx, dt, D, rules, draws, draw_bits=None):
    sc = {"lattice": {"nz": nz, "nx": nx, "seed": 1}, "time": {"dt": dt, "end": 1e9 * dt},
          "initial": {"kind": "powerlaw", "alpha": -2.0}}
    if "comminution" in rules:
        sc["comminution"] = {"k_b": 1.0, "beta": 0.2}
    if "segregation" in rules:
        sc["segregation"] = {"k_s": 1.0}
        if draws:
            sc["segregation"]["draws"] = draws
    if "mixing" in rules:
        sc["mixing"] = {"D": D}
    if draw_bits:
        sc["rates"] = {"draw_bits": draw_bits}
    return sc


WORKLOADS = [  # name, nz, nx, dt, D, rules, counted steps
    ("full 100 x 10^4, dt 0.002, D 0.01", 100, 10**4, 0.002, 0.01, ("comminution", "segregation", "mixing"), 3),
    ("segregation 100 x 10^4, dt 0.002", 100, 10**4, 0.002, 0.01, ("segregation",), 3),
    ("mixing 100 x 10^4, D 0.01", 100, 10**4, 0.002, 0.01, ("mixing",), 3),
    ("full 100 x 10^4, dt 0.0005, D 0.001", 100, 10**4, 0.0005, 0.001, ("comminution", "segregation", "mixing"), 6),
    ("segregation 100 x 10^4, dt 0.0005", 100, 10**4, 0.0005, 0.001, ("segregation",), 6),
    ("full 1000 x 10^4, dt 0.0002, D 0.001", 1000, 10**4, 0.0002, 0.001, ("comminution", "segregation", "mixing"), 1),
]


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--include", default=os.path.join(HERE, "..", "cpp", "include"))
    ap.add_argument("--old-scenes", action="store_true")
    ap.add_argument("--draws", choices=["auto", "dense"])
    ap.add_argument("--draw-bits", type=int, choices=[16, 32])
    ap.add_argument("--only", help="regular expression: the workloads to count")
    ap.add_argument("--json", help="write the counts here")
    a = ap.parse_args(argv)
    with tempfile.TemporaryDirectory() as tmp:
        exe = os.path.join(tmp, "count_step")
        cmd = ["g++", "-O3", "-DNDEBUG", "-std=c++17", "-fopenmp", "-ffp-contract=off", "-fno-trapping-math",
               f"-I{a.include}", "-I/usr/include/eigen3", os.path.join(HERE, "count_step.cpp"), "-o", exe]
        subprocess.run(cmd, check=True)
        out = {}
        for name, nz, nx, dt, D, rules, steps in WORKLOADS:
            if a.only and not re.search(a.only, name):
                continue
            sc = toml(scene(nz, nx, dt, D, rules, None if a.old_scenes else a.draws, a.draw_bits))
            r = subprocess.run(["valgrind", "--tool=callgrind", "--collect-atstart=no",
                                "--toggle-collect=grainca_counted_steps", f"--callgrind-out-file={tmp}/cg.out",
                                exe, sc, str(steps)], capture_output=True, text=True)
            m = re.search(r"Collected : (\d+)", r.stderr)
            if r.returncode or not m:
                sys.exit(f"callgrind failed on {name}:\n{r.stderr[-2000:]}")
            per = int(m.group(1)) / (nz * nx * steps)
            out[name] = per
            print(f"{name}: {per:.2f} instructions per cell-update", flush=True)
    if a.json:
        with open(a.json, "w") as f:
            json.dump(out, f, indent=1)


if __name__ == "__main__":
    main()
