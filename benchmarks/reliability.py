"""What the executable costs where issue 24 found it quadratic or wasteful: reading
scene arrays, records of a tiny [output] every, and many snapshots. Prints one line
per case (CPU or wall seconds, peak resident memory); not a test (tests never time).

    python benchmarks/reliability.py [--exe PATH] [--cases parse,records,snapshots] [--sizes ...]

--exe defaults to the executable grainca.executable finds; give an older build's to
compare (docs/output.md, Reliability, quotes both).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time


def measured(argv):
    """(wall s, user+sys CPU s, peak RSS MB) of one run of argv, measured in a fresh
    Python process so that no other child's memory counts."""
    code = ("import json, resource, subprocess, sys, time; t = time.monotonic(); "
            "r = subprocess.run(sys.argv[1:], stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True); "
            "w = time.monotonic() - t; u = resource.getrusage(resource.RUSAGE_CHILDREN); "
            "print(json.dumps([r.returncode, w, u.ru_utime + u.ru_stime, u.ru_maxrss / 1024, r.stderr[-300:]]))")
    out = subprocess.run([sys.executable, "-c", code, *map(str, argv)], capture_output=True, text=True,
                         env=dict(os.environ, OMP_WAIT_POLICY="PASSIVE"))
    code, wall, cpu, rss, err = json.loads(out.stdout)
    if code != 0:
        raise SystemExit(f"{argv}: exit {code}: {err}")
    return wall, cpu, rss


BASE = "[lattice]\nnz = {nz}\nnx = {nx}\n[time]\ndt = 0.01\nend = {end}\n[initial]\nkind = \"powerlaw\"\n[mixing]\nD = 0.001\n"


def parse(exe, d, sizes):
    for n in sizes:
        p = os.path.join(d, f"parse{n}.toml")
        with open(p, "w") as f:
            f.write(BASE.format(nz=4, nx=8, end=1.0) + "[output]\nsnapshots = [" +
                    ", ".join(f"{k * 1e-6:.6f}" for k in range(n)) + "]\n")
        wall, cpu, rss = measured([exe, "check", p])
        print(f"parse: {n:>8} numbers on one line: {cpu:7.2f} s CPU, {wall:7.2f} s wall, peak {rss:7.1f} MB", flush=True)


def records(exe, d, sizes):
    # The case: 20 rows, a record every step.
    for n in sizes:
        p = os.path.join(d, f"records{n}.toml")
        with open(p, "w") as f:
            f.write(BASE.format(nz=20, nx=2, end=n * 0.01) + "[output]\nevery = 0.01\n")
        wall, cpu, rss = measured([exe, "run", p, "-o", os.path.join(d, f"records{n}.h5"), "-q", "--threads", "1"])
        per = 8 * (3 + 4) + 8 * 20 * (97 + 1)
        print(f"records: {n + 1:>8} records of 20 rows ({per * (n + 2) / 1e9:.2f} GB by the layout): "
              f"{wall:7.1f} s wall, peak {rss:7.1f} MB", flush=True)


def snapshots(exe, d, sizes):
    for n in sizes:
        p = os.path.join(d, f"snapshots{n}.toml")
        with open(p, "w") as f:
            f.write(BASE.format(nz=20, nx=100, end=n * 0.01) + "[output]\nsnapshots = [" +
                    ", ".join(f"{k * 0.01:.2f}" for k in range(n)) + "]\n")
        wall, cpu, rss = measured([exe, "run", p, "-o", os.path.join(d, f"snapshots{n}.h5"), "-q", "--threads", "1"])
        print(f"snapshots: {n:>6} snapshots of 20 x 100: {wall:7.1f} s wall, {cpu:7.1f} s CPU, peak {rss:7.1f} MB",
              flush=True)


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--exe", default=None)
    ap.add_argument("--cases", default="parse,records,snapshots")
    ap.add_argument("--parse-sizes", default="10000,30000,100000,1000000")
    ap.add_argument("--record-sizes", default="70000")
    ap.add_argument("--snapshot-sizes", default="1000,2500,5000")
    a = ap.parse_args()
    exe = a.exe
    if exe is None:
        from grainca.executable import find_executable

        exe = find_executable()
    print(f"{exe} ({subprocess.run([exe, '--version'], capture_output=True, text=True).stdout.strip()}), "
          f"{time.strftime('%Y-%m-%d')}", flush=True)
    cases = {"parse": (parse, a.parse_sizes), "records": (records, a.record_sizes),
             "snapshots": (snapshots, a.snapshot_sizes)}
    with tempfile.TemporaryDirectory() as d:
        for name in a.cases.split(","):
            fn, sizes = cases[name]
            fn(exe, d, [int(x) for x in sizes.split(",")])


if __name__ == "__main__":
    main()
