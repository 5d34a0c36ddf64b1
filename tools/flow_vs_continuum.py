#!/usr/bin/env python3
"""The CA of a flowing channel against the continuum with advection: accuracy against cost
(docs/flow.md, docs/continuum.md section 14).

    python tools/flow_vs_continuum.py [--quick] [--threads N]

The scene is the coupled one of tests/python/test_continuum_flow.py: segregation (k_s = 1)
and mixing (D = 0.005) on 8 rows, velocities u_i = 0.5 + 0.1 i, a channel of length
L = 1 in stations of dx (N_c = L / dx), the inflow [initial]'s alpha = -2 powerlaw, dt = 0.01,
records at t = 0.5, 1, 1.5, 2. For each dx and N_x, CA runs of 2 seeds (the executable) give

- the CA's error against the continuum with advection at the same dx (the mean over
  stations, rows and times of |sbar_CA - sbar_continuum|): what N_x buys at a given dx;
- the error against the reference, the continuum at dx = 1/64 (stations interpolated to
  the coarse stations' centres, linear in x): the CA's and the station spacing's error
  together, the upwind chain's numerical dispersion u dx / 2 included, which only dx -> 0
  removes (docs/flow.md);

each with its cost (wall time of the run, one CA thread, time.perf_counter on a shared
machine: ratios within one run, not absolute speeds), and the continuum's own points
(error against the reference, cost of the solve). Writes docs/flow/results.json (with its
provenance) and docs/flow/accuracy_cost.png (stamped with it).
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time

import h5py
import numpy as np

import grainca
from grainca import continuum as C
from grainca import provenance
from grainca.executable import find_executable

ROOT = os.path.abspath(os.path.join(os.path.dirname(__file__), ".."))
OUT = os.path.join(ROOT, "docs", "flow")
TIMES = np.array([0.0, 0.5, 1.0, 1.5, 2.0])
LENGTH = 1.0
VELOCITY = [0.5 + 0.1 * i for i in range(8)]
FULL = {"dx": [0.5, 0.25, 0.125], "nx": [100, 1000, 10_000], "seeds": [1, 2], "dx_ref": 1 / 64}
QUICK = {"dx": [0.5, 0.25], "nx": [100, 1000], "seeds": [1, 2], "dx_ref": 1 / 16}


def scene(dx: float, nx: int, seed: int) -> dict:
    return {"lattice": {"nz": len(VELOCITY), "nx": nx, "seed": seed},
            "time": {"dt": 0.01, "end": float(TIMES[-1])},
            "initial": {"kind": "powerlaw", "alpha": -2.0}, "segregation": {"k_s": 1.0}, "mixing": {"D": 0.005},
            "output": {"every": 0.5},
            "flow": {"stations": int(round(LENGTH / dx)), "dx": dx, "velocity": VELOCITY}}


def ca(sc: dict, exe: str, tmp: str, threads: int):
    """The CA's mean_size(time, station, z) at TIMES, and the wall time of its run."""
    path = os.path.join(tmp, "scene.toml")
    with open(path, "w") as f:
        f.write(grainca._core.scene_text(grainca.validate_scene(sc)))
    out = os.path.join(tmp, "out.h5")
    t0 = time.perf_counter()
    subprocess.run([exe, "run", path, "-o", out, "--threads", str(threads), "--force", "--quiet"], check=True)
    wall = time.perf_counter() - t0
    with h5py.File(out, "r") as f:
        if not np.allclose(f["time"][...], TIMES):
            raise RuntimeError(f"the run recorded at {f['time'][...]}, not {TIMES}")
        return f["mean_size"][...], wall


def at_stations(ref: C.ContinuumResult, centres: np.ndarray) -> np.ndarray:
    """The reference's mean_size(time, station, z) at other stations' centres (linear in x)."""
    m = ref.mean_size
    out = np.empty((m.shape[0], centres.size, m.shape[2]))
    for t in range(m.shape[0]):
        for i in range(m.shape[2]):
            out[t, :, i] = np.interp(centres, ref.station, m[t, :, i])
    return out


def err(a, b) -> float:
    """Mean |a - b| over the times after 0, stations and rows."""
    return float(np.abs(a[1:] - b[1:]).mean())


def measure(cfg: dict, threads: int) -> dict:
    exe = find_executable()
    t0 = time.perf_counter()
    ref = C.solve(scene(cfg["dx_ref"], 100, 1), TIMES)
    data = {"reference": {"dx": cfg["dx_ref"], "wall": time.perf_counter() - t0, "classes": ref.info["classes"]},
            "continuum": [], "ca": []}
    print(f"reference dx = {cfg['dx_ref']:g}: {data['reference']['wall']:.1f} s", file=sys.stderr, flush=True)
    with tempfile.TemporaryDirectory() as tmp:
        for dx in cfg["dx"]:
            t0 = time.perf_counter()
            cont = C.solve(scene(dx, 100, 1), TIMES)
            wall = time.perf_counter() - t0
            truth = at_stations(ref, cont.station)
            data["continuum"].append({"dx": dx, "stations": cont.station.size, "wall": wall,
                                      "error_reference": err(cont.mean_size, truth)})
            for nx in cfg["nx"]:
                runs = []
                for seed in cfg["seeds"]:
                    m, w = ca(scene(dx, nx, seed), exe, tmp, threads)
                    runs.append({"seed": seed, "wall": w, "error_continuum": err(m, cont.mean_size),
                                 "error_reference": err(m, truth)})
                row = {"dx": dx, "nx": nx, "stations": cont.station.size, "runs": runs,
                       "wall": float(np.mean([r["wall"] for r in runs])),
                       "error_continuum": float(np.mean([r["error_continuum"] for r in runs])),
                       "error_continuum_sd": float(np.std([r["error_continuum"] for r in runs], ddof=1)),
                       "error_reference": float(np.mean([r["error_reference"] for r in runs])),
                       "error_reference_sd": float(np.std([r["error_reference"] for r in runs], ddof=1))}
                data["ca"].append(row)
                print(f"dx = {dx:g}, N_x = {nx}: CA {row['wall']:.2f} s, error vs continuum "
                      f"{row['error_continuum']:.4f}, vs reference {row['error_reference']:.4f}",
                      file=sys.stderr, flush=True)
    return data


def figure(data: dict, path: str, label: str) -> str:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import matplotlib.ticker
    fig, (a, b) = plt.subplots(1, 2, figsize=(11, 4.4))
    dxs = sorted({r["dx"] for r in data["ca"]}, reverse=True)
    for k, dx in enumerate(dxs):
        rows = sorted((r for r in data["ca"] if r["dx"] == dx), key=lambda r: r["nx"])
        colour = plt.cm.viridis(k / max(1, len(dxs) - 1))
        for ax, key in ((a, "error_continuum"), (b, "error_reference")):
            ax.errorbar([r["wall"] for r in rows], [r[key] for r in rows], yerr=[r[key + "_sd"] for r in rows],
                        fmt="s-", ms=4, color=colour,
                        label=f"CA dx = {dx:g} (N_c = {rows[0]['stations']}), N_x = {rows[0]['nx']}..{rows[-1]['nx']}")
    cont = sorted(data["continuum"], key=lambda r: r["wall"])
    b.loglog([r["wall"] for r in cont], [r["error_reference"] for r in cont], "o--", color="tab:brown",
             label="continuum, dx = " + ", ".join(f"{r['dx']:g}" for r in cont))
    for ax in (a, b):
        ax.set_xscale("log"), ax.set_yscale("log")
        ax.xaxis.set_minor_formatter(matplotlib.ticker.NullFormatter())
    a.set_title(f"CA against the continuum with advection at the same dx{label}", fontsize=9)
    b.set_title(f"against the continuum at dx = 1/{1 / data['reference']['dx']:g} (towards the PDE's limit){label}",
                fontsize=9)
    for ax in (a, b):
        ax.set_xlabel("wall time of the run to t = 2 [s] (one core, shared machine)")
        ax.set_ylabel("mean |sbar error| over t = 0.5..2, stations, rows")
        ax.legend(fontsize=6)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--quick", action="store_true", help="coarser, for a check (results_quick.json)")
    ap.add_argument("--threads", type=int, default=1, help="CA threads (default 1)")
    args = ap.parse_args(argv)
    cfg = QUICK if args.quick else FULL
    argv_used = (["--quick"] if args.quick else []) + ([f"--threads={args.threads}"] if args.threads != 1 else [])
    rec = provenance.record(provenance.command("python tools/flow_vs_continuum.py", argv_used))
    data = {"generated": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()), "quick": bool(args.quick),
            "load": os.getloadavg()[0], "config": cfg, "times": TIMES, "velocity": VELOCITY, "length": LENGTH}
    data.update(measure(cfg, args.threads))
    os.makedirs(OUT, exist_ok=True)
    name = "results_quick" if args.quick else "results"
    path = provenance.write_json(os.path.join(OUT, f"{name}.json"), data, rec)
    png = figure(data, os.path.join(OUT, f"accuracy_cost{'_quick' if args.quick else ''}.png"),
                 " (quick)" if args.quick else "")
    provenance.stamp_png(png, rec, data=os.path.relpath(path, ROOT))
    print(path, png)


if __name__ == "__main__":
    main()
