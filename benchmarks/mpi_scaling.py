#!/usr/bin/env python3
"""Strong and weak scaling of `mpirun -n P grainca run` (docs/hpc.md), in one run.

    python benchmarks/mpi_scaling.py [--ranks 1 2] [--reps 3] [--steps 400]
                                     [--exe build/mpi/grainca] [--out benchmarks/mpi_results.json]

Strong scaling: one lattice (rows x 10^4, --rows, default 400) on P ranks of one
thread each. Weak scaling: rows grow with P (--rows-per-rank, default 200). Both run
the three rules (comminution, segregation, mixing) for --steps steps with records
every 10 steps' worth of time (so the per-record gather to rank 0 is in the cost), and
time the whole mpirun, start-up and output included. For comparison the same lattice
on one rank with P OpenMP threads. Stations (docs/flow.md, "MPI by station"): a
channel of --stations stations (default 8) of --station-rows x 10^4 cells (default 50,
so as many cells as the strong lattice), the same rules plus advection, its stations
split over P ranks; and weak, --stations-per-rank stations (default 4) per rank.
Medians of --reps repetitions, with their spread.
Prints a Markdown table and writes every number to JSON. Nothing asserts on time.
On a shared or small machine the ranks compete for cores: the method is the point.
"""

from __future__ import annotations

import argparse
import os
import platform
import statistics
import subprocess
import sys
import tempfile
import time

from grainca import provenance

HERE = os.path.dirname(os.path.abspath(__file__))
REPO = os.path.dirname(HERE)

ENV = dict(os.environ, OMPI_ALLOW_RUN_AS_ROOT="1", OMPI_ALLOW_RUN_AS_ROOT_CONFIRM="1",
           OMPI_MCA_btl="self,vader", OMP_WAIT_POLICY="PASSIVE")

SCENE = """schema = 1
[lattice]
nz = {nz}
nx = {nx}
seed = 1
[time]
dt = 0.0002
end = {end}
[initial]
kind = "powerlaw"
alpha = -2.0
[comminution]
k_b = 1.0
beta = 0.2
[segregation]
k_s = 1.0
[mixing]
D = 0.005
[output]
every = {every}
"""

# A channel: stations split over the ranks (mpi/channel.hpp), the whole-lattice rules in
# each, advection between neighbours. u_i dt / dx stays far below 1 (the admissible bound).
FLOW = """
[flow]
stations = {nc}
dx = 0.5
[flow.inflow]
kind = "powerlaw"
alpha = -4.0
"""


def timed(cmd: list[str]) -> float:
    t0 = time.perf_counter()
    r = subprocess.run(cmd, capture_output=True, text=True, env=ENV, stdin=subprocess.DEVNULL)
    t = time.perf_counter() - t0
    if r.returncode != 0:
        sys.exit(f"mpi_scaling: {' '.join(cmd)} failed:\n{r.stderr}")
    return t


def measure(exe: str, ranks: int, threads: int, nz: int, nx: int, steps: int, reps: int, d: str,
            stations: int = 0) -> dict:
    scene = os.path.join(d, f"s_{nz}_{stations}.toml")
    with open(scene, "w") as f:
        f.write(SCENE.format(nz=nz, nx=nx, end=steps * 0.0002, every=10 * 0.0002)
                + (FLOW.format(nc=stations) if stations else ""))
    out = os.path.join(d, "o.h5")
    times = []
    # mpirun binds each rank to one core by default (P <= 2): threads need the rank's cores.
    bind = ["--bind-to", "none"] if threads > 1 else []
    for _ in range(reps):
        times.append(timed(["mpirun", "-n", str(ranks), "--oversubscribe", *bind, exe, "run", scene, "-o", out,
                            "-q", "--force", "-t", str(threads)]))
    med = statistics.median(times)
    cells = nz * nx * max(1, stations)
    return {"ranks": ranks, "threads": threads, "nz": nz, "nx": nx, "stations": stations, "steps": steps,
            "seconds": times, "median_s": med, "spread_s": max(times) - min(times),
            "cell_updates_per_s": cells * steps / med}


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--ranks", type=int, nargs="+", default=[1, 2])
    ap.add_argument("--reps", type=int, default=3)
    ap.add_argument("--steps", type=int, default=400)
    ap.add_argument("--rows", type=int, default=400)
    ap.add_argument("--rows-per-rank", type=int, default=200)
    ap.add_argument("--nx", type=int, default=10_000)
    ap.add_argument("--stations", type=int, default=8)
    ap.add_argument("--station-rows", type=int, default=50)
    ap.add_argument("--stations-per-rank", type=int, default=4)
    ap.add_argument("--exe", default=os.path.join(REPO, "build", "mpi", "grainca"))
    ap.add_argument("--out", default=os.path.join(HERE, "mpi_results.json"))
    a = ap.parse_args(argv)
    # the MPI build's own version and commit, not the Python package's
    rec = provenance.record(provenance.command("python benchmarks/mpi_scaling.py", argv), executable=a.exe)
    rows = []
    with tempfile.TemporaryDirectory() as d:
        for p in a.ranks:
            rows.append(("strong", measure(a.exe, p, 1, a.rows, a.nx, a.steps, a.reps, d)))
        for p in a.ranks:
            rows.append(("weak", measure(a.exe, p, 1, a.rows_per_rank * p, a.nx, a.steps, a.reps, d)))
        for p in a.ranks:
            rows.append(("threads", measure(a.exe, 1, p, a.rows, a.nx, a.steps, a.reps, d)))
        for p in a.ranks:
            rows.append(("stations", measure(a.exe, p, 1, a.station_rows, a.nx, a.steps, a.reps, d, a.stations)))
        for p in a.ranks:
            rows.append(("stations weak", measure(a.exe, p, 1, a.station_rows, a.nx, a.steps, a.reps, d,
                                                  a.stations_per_rank * p)))
    kinds = ("strong", "weak", "threads", "stations", "stations weak")
    base = {kind: next(r for k, r in rows if k == kind) for kind in kinds}
    table = ["| kind | ranks x threads | lattice | wall s (spread) | cell-updates/s | speed-up | efficiency |",
             "| --- | --- | --- | --- | --- | --- | --- |"]
    for kind, r in rows:
        b = base[kind]
        workers = r["ranks"] * r["threads"]
        if kind in ("weak", "stations weak"):  # same work per rank: efficiency is the time ratio
            speed = b["median_s"] / r["median_s"] * workers
        else:
            speed = b["median_s"] / r["median_s"]
        r["speedup"], r["efficiency"] = speed, speed / workers
        lattice = f"{r['stations']} x {r['nz']} x {r['nx']}" if r["stations"] else f"{r['nz']} x {r['nx']}"
        table.append(f"| {kind} | {r['ranks']} x {r['threads']} | {lattice} | {r['median_s']:.2f} "
                     f"({r['spread_s']:.2f}) | {r['cell_updates_per_s']:.3g} | {speed:.2f} | {speed / workers:.2f} |")
    text = (f"mpirun scaling on {platform.node()} ({os.cpu_count()} cores), {a.steps} steps, medians of {a.reps}:\n\n"
            + "\n".join(table))
    print(text)
    provenance.write_json(a.out, {"machine": platform.node(), "cores": os.cpu_count(), "steps": a.steps,
                                  "reps": a.reps, "rows": [dict(kind=k, **r) for k, r in rows]}, rec)
    if os.path.abspath(a.out) == os.path.join(HERE, "mpi_results.json"):
        # the tracked results: docs/hpc.md shows their table
        provenance.replace_section(os.path.join(REPO, "docs", "hpc.md"), "benchmarks/mpi_scaling.py", text, rec)
    print(f"\nwrote {a.out}")


if __name__ == "__main__":
    main()
