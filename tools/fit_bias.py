#!/usr/bin/env python3
"""Why the CA fit of the segregation + mixing case comes back low (docs/fitting.md, "Why
the CA fit is biased low"): the model against its data, and the estimator against the truth.

    python tools/fit_bias.py [--seeds 1000] [--fits 60] [--quick]

On tools/fit_recovery.py's segregation + mixing case (20 rows, bidisperse, truth
k_s = 1, D = 0.05, row means at t = 0.1, .., 1: 200 numbers):
1. the draw layouts at the truth: the seed-averaged row means of the default draws
   (events, 16-bit decisions) against the dense layout with 16- and 32-bit decisions,
   `--seeds` seeds each at the model's N_x = 200; chi^2 of the difference of the means over
   its standard error, on 200 points (about 200 +- 20 where the layouts agree);
2. the resolution: N_x = 200 against the data's N_x = 800 (a quarter of the seeds);
3. the test's power: the same chi^2 between the truth and D 5 % and 10 % low, k_s 3 % low;
4. the estimator: `grainca.fit` (CA, no bootstrap) of the truth's scene (its scan picks the
   start), on noise-free data
   (the mean of 64 data seeds at N_x = 800), with `--fits` model seeds one at a time and
   with four model seeds a fit: the mean of ln(estimate / truth) and its standard error;
5. the cost the fit minimises, averaged over 30 model seeds, along ln D at the true k_s;
6. the same cost of each of those 30 seeds on a grid in (ln k_s, ln D) around the truth,
   and the mean of the grid points where each is least (the estimator without an
   optimiser), against grainca.fit of each seed alone (by default, and from the truth
   with no scan), with the cost at the fit's answer above the grid's least.
Prints what it finds; nothing asserts.
"""

from __future__ import annotations

import argparse
import copy
import os
import sys
import time

import numpy as np

import grainca

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from fit_recovery import CASES  # noqa: E402

SCENE, PARAMS, _START, TIMES, _SIZES = CASES["segregation+mixing"]


def means(seed, nx, **tables):
    """Row means at TIMES[1:] (times x z) of the case's scene with these tables updated."""
    sc = copy.deepcopy(SCENE)
    sc["lattice"].update(seed=seed, nx=nx)
    for t, kv in tables.items():
        sc.setdefault(t, {}).update(kv)
    return np.asarray(grainca.observe(sc, TIMES)["mean_size"])[1:]


def stack(seeds, nx=200, **tables):
    return np.array([means(s, nx, **tables).ravel() for s in seeds])


def chi2(a, b):
    d = a.mean(0) - b.mean(0)
    v = a.var(0, ddof=1) / len(a) + b.var(0, ddof=1) / len(b)
    ok = v > 0
    return float((d[ok] ** 2 / v[ok]).sum()), int(ok.sum())


def truth_values():
    return {k: SCENE[k.split(".")[0]][k.split(".")[1]] for k in PARAMS}


def fits_from_truth(obs, nfit, per_fit):
    ln_k, ln_d = [], []
    for m in range(nfit):
        res = grainca.fit(copy.deepcopy(SCENE), obs, PARAMS, model="ca",
                          seeds=[31 + 1000 * m + q for q in range(per_fit)], bootstrap=0)
        ln_k.append(np.log(res.values["segregation.k_s"] / SCENE["segregation"]["k_s"]))
        ln_d.append(np.log(res.values["mixing.D"] / SCENE["mixing"]["D"]))
    ln_k, ln_d = np.array(ln_k), np.array(ln_d)
    se = lambda x: x.std(ddof=1) / np.sqrt(len(x))  # noqa: E731
    return (f"ln(k_s / truth) {ln_k.mean():+.4f} +- {se(ln_k):.4f} (sd {ln_k.std(ddof=1):.3f}), "
            f"ln(D / truth) {ln_d.mean():+.4f} +- {se(ln_d):.4f} (sd {ln_d.std(ddof=1):.3f})")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=1000, help="runs per set in 1-3")
    ap.add_argument("--fits", type=int, default=60, help="fits of one model seed each in 4")
    ap.add_argument("--quick", action="store_true", help="a tenth of the runs (a check that it runs)")
    a = ap.parse_args(argv)
    n, nfit = (a.seeds, a.fits) if not a.quick else (max(a.seeds // 10, 8), max(a.fits // 10, 3))
    t0 = time.perf_counter()
    truth = stack(range(1, n + 1))
    print(f"1. the draw layouts at the truth, {n} seeds each, N_x = 200 (200 points):", flush=True)
    dense16 = stack(range(10**6 + 1, 10**6 + n + 1), segregation={"draws": "dense"})
    dense32 = stack(range(2 * 10**6 + 1, 2 * 10**6 + n + 1), segregation={"draws": "dense"}, rates={"draw_bits": 32})
    print("   default draws against dense 16-bit: chi^2 %.1f on %d" % chi2(truth, dense16))
    print("   default draws against dense 32-bit: chi^2 %.1f on %d" % chi2(truth, dense32))
    print("   dense 16-bit against dense 32-bit:  chi^2 %.1f on %d" % chi2(dense16, dense32), flush=True)
    big = stack(range(3 * 10**6 + 1, 3 * 10**6 + n // 4 + 1), nx=800)
    print(f"2. N_x = 200 ({n} seeds) against N_x = 800 ({n // 4}): chi^2 %.1f on %d" % chi2(truth, big), flush=True)
    print("3. the power of the same test:", flush=True)
    for label, tables in (("D 5 % low", {"mixing": {"D": 0.0475}}), ("D 10 % low", {"mixing": {"D": 0.045}}),
                          ("k_s 3 % low", {"segregation": {"k_s": 0.97}})):
        other = stack(range(4 * 10**6 + 1, 4 * 10**6 + n + 1), **tables)
        c, k = chi2(truth, other)
        print(f"   truth against {label}: chi^2 {c:.1f} on {k}", flush=True)
    # data without noise of their own: the mean of 64 data seeds at the data's N_x
    runs = [grainca.observe({**copy.deepcopy(SCENE), "lattice": {**SCENE["lattice"], "seed": 500 + s, "nx": 800}}, TIMES)
            for s in range(64)]
    obs = {"time": np.asarray(TIMES), "z": np.asarray(runs[0]["z"]),
           "mean_size": np.mean([np.asarray(r["mean_size"]) for r in runs], axis=0)}
    flat = obs["mean_size"][1:].ravel()

    def cost_at(seed, lk, ld):
        """The cost the fit minimises (up to a constant factor) of model seed `seed` at ln(k_s / truth) = lk,
        ln(D / truth) = ld."""
        return ((means(seed, 200, segregation={"k_s": float(SCENE["segregation"]["k_s"] * np.exp(lk))},
                       mixing={"D": float(SCENE["mixing"]["D"] * np.exp(ld))}).ravel() - flat) ** 2).sum()

    print("4. fits of the truth's scene (the scan picks the start) on noise-free data (64 data seeds at N_x = 800):",
          flush=True)
    print(f"   {nfit} fits, one model seed each: " + fits_from_truth(obs, nfit, 1), flush=True)
    nfit4 = max(2 * nfit // 3, 3)
    print(f"   {nfit4} fits, four model seeds each: " + fits_from_truth(obs, nfit4, 4), flush=True)
    print("5. the cost (sum of squared differences of the row means), averaged over 30 model seeds,", flush=True)
    grid = np.linspace(-0.4, 0.2, 13)
    cost = [np.mean([cost_at(31 + 1000 * m, 0.0, g) for m in range(30 if not a.quick else 3)]) for g in grid]
    print("   along ln(D / truth) at the true k_s: " + ", ".join(f"{g:+.2f}: {c:.5f}" for g, c in zip(grid, cost)),
          flush=True)
    gk, gd = np.linspace(-0.10, 0.06, 17), np.linspace(-0.40, 0.25, 27)
    rows = {"grid": [], "fit": [], "fit from the truth, no scan": []}
    above = {k: [] for k in rows if k != "grid"}
    for m in range(30 if not a.quick else 2):
        seed = 31 + 1000 * m
        c = np.array([[cost_at(seed, x, y) for y in gd] for x in gk])
        i, j = np.unravel_index(c.argmin(), c.shape)
        rows["grid"].append((gk[i], gd[j]))
        for label, kw in (("fit", {}), ("fit from the truth, no scan",
                                         {"scan": 0, "start": truth_values()})):
            res = grainca.fit(copy.deepcopy(SCENE), obs, PARAMS, model="ca", seeds=[seed], bootstrap=0, **kw)
            lk = np.log(res.values["segregation.k_s"] / SCENE["segregation"]["k_s"])
            ld = np.log(res.values["mixing.D"] / SCENE["mixing"]["D"])
            rows[label].append((lk, ld))
            above[label].append(cost_at(seed, lk, ld) - c.min())
    print(f"6. each of {len(rows['grid'])} model seeds' least cost on a {len(gk)} x {len(gd)} grid (steps 0.01 in "
          "ln k_s, 0.025 in ln D), against the fit of that seed alone:", flush=True)
    for label, v in rows.items():
        v = np.array(v)
        se = v.std(axis=0, ddof=1) / np.sqrt(len(v))
        extra = ""
        if label in above:
            d = np.array(above[label])
            extra = (f"; its cost above the grid's least by {d.mean():.4f} +- {d.std(ddof=1) / np.sqrt(len(d)):.4f} "
                     f"(above it for {int((d > 0).sum())} of {len(d)} seeds)")
        print(f"   {label}: ln(k_s / truth) {v[:, 0].mean():+.4f} +- {se[0]:.4f}, "
              f"ln(D / truth) {v[:, 1].mean():+.4f} +- {se[1]:.4f}{extra}", flush=True)
    print(f"({time.perf_counter() - t0:.0f} s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
