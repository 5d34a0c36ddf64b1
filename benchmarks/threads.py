#!/usr/bin/env python3
"""The default thread count against one thread, with the cores free and busy.

    python benchmarks/threads.py [--scene scenes/default.toml] [--end 1] [--runs 5]
                                 [--env OMP_WAIT_POLICY=PASSIVE] [--exe PATH] [--json FILE]

Times whole ``grainca run`` processes, the default threads (no --threads) and
``--threads 1`` in turn (A B A B ...), with 0, 1 and 2 cores kept busy by CPU hogs
this script starts and stops (one spinning process each, at the default priority).
Prints, per condition, the median wall time of each and the median of the pairwise
ratios default / one thread: the default must be at most 1.1 in every condition and
below 1 when the cores are free (docs/performance.md, "Threads"). The ratios are the
figures to compare; absolute times drift between runs on a shared machine.
Nothing here asserts: it measures.
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]


def hogs(n: int):
    return [subprocess.Popen([sys.executable, "-c", "while True: pass"]) for _ in range(n)]


def stop(ps) -> None:
    for p in ps:
        p.send_signal(signal.SIGKILL)
    for p in ps:
        p.wait()


def one_run(exe: str, scene: str, end: float, threads, env: dict) -> float:
    with tempfile.TemporaryDirectory() as d:
        cmd = [exe, "run", scene, "-o", os.path.join(d, "o.h5"), "-q"]
        if threads is not None:
            cmd += ["--threads", str(threads)]
        t0 = time.perf_counter()
        r = subprocess.run(cmd, env=env, capture_output=True, text=True)
        dt = time.perf_counter() - t0
        if r.returncode != 0:
            sys.exit(f"threads.py: {' '.join(cmd)} failed: {r.stderr.strip()}")
        return dt


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--scene", default=str(REPO / "scenes" / "default.toml"))
    ap.add_argument("--end", type=float, default=1.0, help="model time to run the scene to (time.end)")
    ap.add_argument("--runs", type=int, default=5, help="pairs per condition")
    ap.add_argument("--busy", default="0,1,2", help="cores kept busy, one condition each")
    ap.add_argument("--env", action="append", default=[], help="NAME=VALUE for the runs (e.g. OMP_WAIT_POLICY=PASSIVE)")
    ap.add_argument("--exe", default=None, help="the grainca executable (default: grainca.executable)")
    ap.add_argument("--json", default=None, help="write the figures here too")
    a = ap.parse_args()
    if a.exe is None:
        from grainca.executable import find_executable
        a.exe = find_executable()
    env = dict(os.environ)
    for kv in a.env:
        k, _, v = kv.partition("=")
        env[k] = v
    # The scene to a shorter end, through the same parser (grainca check would refuse a bad one).
    import grainca
    from grainca import provenance
    sc = grainca.validate_scene(a.scene)
    sc["time"]["end"] = a.end
    fd, scene = tempfile.mkstemp(suffix=".toml")
    os.close(fd)
    Path(scene).write_text(grainca._core.scene_text(sc))
    rows = []
    print(f"# {provenance.cpu()}; {a.scene} to t = {a.end}; env {' '.join(a.env) or '(as given)'}")
    print("| cores busy | default (s) | --threads 1 (s) | default / 1 thread: median (min-max) |")
    print("|---|---|---|---|")
    try:
        for busy in [int(b) for b in a.busy.split(",")]:
            ps = hogs(busy)
            try:
                one_run(a.exe, scene, a.end, None, env)  # warm-up
                d, o, ratio = [], [], []
                for _ in range(a.runs):
                    d.append(one_run(a.exe, scene, a.end, None, env))
                    o.append(one_run(a.exe, scene, a.end, 1, env))
                    ratio.append(d[-1] / o[-1])
            finally:
                stop(ps)
            row = {"busy": busy, "default_s": statistics.median(d), "one_s": statistics.median(o),
                   "ratio_median": statistics.median(ratio), "ratio_min": min(ratio), "ratio_max": max(ratio)}
            rows.append(row)
            print(f"| {busy} | {row['default_s']:.3f} | {row['one_s']:.3f} | "
                  f"{row['ratio_median']:.2f} ({row['ratio_min']:.2f}-{row['ratio_max']:.2f}) |", flush=True)
    finally:
        os.remove(scene)
    if a.json:
        Path(a.json).write_text(json.dumps({"cpu": provenance.cpu(), "scene": a.scene, "end": a.end, "env": a.env,
                                            "rows": rows}, indent=1) + "\n")


if __name__ == "__main__":
    main()
