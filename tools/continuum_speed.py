#!/usr/bin/env python3
"""Cost of the continuum against the CA on the 50-row polydisperse problem (docs/accuracy.md).

    python tools/continuum_speed.py

Runs each solve `--repeats` times, interleaved (continuum, CA, continuum, CA, ...), and
keeps each one's fastest wall time: on a shared machine the minimum is the least
disturbed, and interleaving exposes both to the same load. Errors are against the
study's reference (continuum form="ca" at N = 800, 40 classes per decade), as in
tools/accuracy.py --extra; the CA's is the mean over seeds 1-3.
"""
import argparse
import time

import numpy as np

import grainca
from grainca import continuum as C

TIMES = (0.5, 1.0, 2.0)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args()
    for D in (0.0, 0.01):
        sc = {"lattice": {"nz": 50, "nx": 1000, "seed": 1}, "time": {"dt": 0.002, "end": 2.0},
              "initial": {"kind": "powerlaw", "alpha": -2.0}, "segregation": {"k_s": 1.0}}
        if D:
            sc["mixing"] = {"D": D}
        ref = C.solve(sc, TIMES, form="ca", nz=800, classes_per_decade=40).mean_size.reshape(3, 50, 16).mean(axis=2)
        norm = float(ref.mean())
        runs = {}
        for rep in range(args.repeats):
            for form, cpd in (("ca", 20), ("ca", 40), ("paper", 40)):
                t0 = time.perf_counter()
                r = C.solve(sc, TIMES, form=form, classes_per_decade=cpd)
                w = time.perf_counter() - t0
                e = float(np.mean(np.abs(r.mean_size - ref))) / norm
                k = f"continuum {form}, 50 rows, {cpd}/decade"
                runs[k] = (min(w, runs.get(k, (np.inf,))[0]), e)
            for nx in (300, 1000, 3000):
                errs, walls = [], []
                for seed in (1, 2, 3):
                    sim = grainca.Simulation({**sc, "lattice": {"nz": 50, "nx": nx, "seed": seed}}, threads=1)
                    m = []
                    t0 = time.perf_counter()
                    for t in TIMES:
                        sim.run(until=t)
                        m.append(sim.row_mean().copy())
                    walls.append(time.perf_counter() - t0)
                    errs.append(float(np.mean(np.abs(np.array(m) - ref))) / norm)
                k = f"CA 50 x {nx}, dt = 0.002 (1 thread)"
                runs[k] = (min(min(walls), runs.get(k, (np.inf,))[0]), (np.mean(errs), np.std(errs, ddof=1)))
        print(f"\nD = {D}: relative L1 error of sbar (mean over t = 0.5, 1, 2) and fastest wall time of "
              f"{args.repeats} interleaved repeats")
        base = runs["continuum ca, 50 rows, 40/decade"][0]
        for k, (w, e) in runs.items():
            es = f"{e:.2%}" if not isinstance(e, tuple) else f"{e[0]:.2%} ± {e[1]:.2%}"
            print(f"| {k} | {es} | {w:.4f} s | {w / base:.1f} |")


if __name__ == "__main__":
    main()
