#!/usr/bin/env python3
"""What tighter event bounds and exact per-band k could save, counted on a run's own
states (issue 27, items 1 and 2; docs/performance.md, "Against the targets of issue 27").

    python benchmarks/event_bounds.py [--scene scenes/default.toml] [--times 0 2 5 10 20]
                                      [--classes 16] [--substeps 5 20 --every 100] [--json FILE]

Runs the scene (on the module, its own draws) and, at each time, takes the lattice and
counts, for every pair of rows in both half-steps, what segregation's event layout would
draw in one step under each bound (segregation_events.hpp), with each pair-row's c at
its sub-step's dt (time.dt / k_P, k_P the engine's own power of two, found from the
state as segregation_substeps.hpp does):
- the expected swaps, sum of p(c_j) over the pairs (the calibrated conversion, p = 2c/(2+c));
- per bound, the expected candidates, N p_b over the stretches whose bound p_b < 1/16
  (events), and the pairs of the other stretches (one word each: the dense layout's);
- the bounds: the pair-row's (grainca 0.3.0: the lower row's largest and the upper row's
  smallest size), a chunk's (the same over 128 or 64 columns), and a size class's
  (each cell's size rounded out to the edge of its class, C classes evenly spaced in
  log size over its row's range: an ideal the draws cannot reach without an index of
  each class's columns, which no layout keeps).
Also, per state, the pair-row sub-steps a step takes with k_P a power of two (the engine)
and with k_P = ceil(c_P / c_max) exactly; with --substeps EARLY END, the same on a fresh
run every --every steps over t = 0..EARLY and EARLY..END, each sample checked against the
engine's own k_P of the step that follows it (segregation_pair_substeps). A model of the draws on the state, not a timing:
docs/performance.md has the timings of the chunk bound that was built, measured and dropped.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

import numpy as np

import grainca
from grainca import provenance

REPO = Path(__file__).resolve().parents[1]
EVENTS_BELOW = 1.0 / 16.0


def p_of(c):
    return 2.0 * c / (2.0 + c)


def pair_c(x, y, kdt, inv):
    """c of each column's pair (lower x, upper y) with the shared mean's inverse inv."""
    return np.where(x > y, kdt * (np.maximum(x * inv - 1.0, 0.0) + np.maximum(1.0 - y * inv, 0.0)), 0.0)


def stretch_counts(x, y, kdt, inv, width):
    """Candidates and dense pairs of one pair-row with a bound per stretch of `width` columns."""
    nx = len(x)
    n = -(-nx // width)
    pad = n * width - nx
    xp = np.pad(x, (0, pad), constant_values=-np.inf).reshape(n, width)
    yp = np.pad(y, (0, pad), constant_values=np.inf).reshape(n, width)
    pb = p_of(kdt * (np.maximum(xp.max(1) * inv - 1.0, 0.0) + np.maximum(1.0 - yp.min(1) * inv, 0.0)))
    lens = np.minimum(width, nx - np.arange(n) * width)
    ev = pb < EVENTS_BELOW
    return float((pb * lens)[ev].sum()), float(lens[~ev & (pb > 0)].sum())


def class_edges(v, classes, up):
    lv = np.log(v)
    lo, hi = lv.min(), lv.max()
    w = (hi - lo) / classes if hi > lo else 1.0
    q = np.minimum(np.floor((lv - lo) / w), classes - 1)
    return np.exp(lo + (q + (1.0 if up else 0.0)) * w)


def rates(L, scene):
    """k_s |gdot| dt / dz (gdot = 1), c_max, and each pair of rows' inverse shared mean."""
    seg = scene["segregation"]
    m = L.mean(axis=1)
    return seg["k_s"] * L.shape[0] * scene["time"]["dt"], seg.get("c_max", 0.2), 1.0 / (0.5 * (m[:-1] + m[1:]))


def substep_k(c_pair, c_max):
    """A pair of rows' k_P for its largest c: the engine's power of two, and exact ceil(c / c_max)."""
    exact = max(1, math.ceil(c_pair / c_max))
    return 1 << (exact - 1).bit_length(), exact


def state_counts(L, scene, classes):
    nz, nx = L.shape
    kdt, c_max, invs = rates(L, scene)
    out = {"swaps": 0.0, "pair_substeps_pow2": 0, "pair_substeps_exact": 0}
    bounds = {"pair-row": None, "chunk 128": 128, "chunk 64": 64, f"{classes} size classes": "class"}
    for b in bounds:
        out[b] = {"candidates": 0.0, "dense_pairs": 0.0}
    for lo in range(nz - 1):
        x, y, inv = L[lo], L[lo + 1], invs[lo]
        k, k_exact = substep_k(pair_c(x, y, kdt, inv).max(), c_max)
        out["pair_substeps_pow2"] += k
        out["pair_substeps_exact"] += k_exact
        ks = kdt / k  # each of the k sub-steps at dt / k, on this state
        out["swaps"] += k * float(p_of(pair_c(x, y, ks, inv)).sum())
        for name, how in bounds.items():
            if how == "class":
                pb = p_of(pair_c(class_edges(x, classes, True), class_edges(y, classes, False), ks, inv))
                pb = np.where(x > y, pb, 0.0)  # a bound where the pair can swap at all
                ev = pb < EVENTS_BELOW
                cand, dense = float(pb[ev].sum()), float((~ev).sum())
            else:
                cand, dense = stretch_counts(x, y, ks, inv, how or nx)
            out[name]["candidates"] += k * cand
            out[name]["dense_pairs"] += k * dense
    return out


def pair_k(L, scene):
    """k_P of each pair of rows on state L: a power of two (the engine's) and exact."""
    kdt, c_max, invs = rates(L, scene)
    ks = [substep_k(pair_c(L[i], L[i + 1], kdt, invs[i]).max(), c_max) for i in range(L.shape[0] - 1)]
    return np.array([k for k, _ in ks]), np.array([e for _, e in ks])


def substeps_over(scene, spans, every, threads):
    """Mean pair-row sub-steps a step over each span, sampled every `every` steps."""
    sim = grainca.Simulation(scene, threads=threads)
    out = []
    for t0, t1 in spans:
        pow2 = exact = same = n = 0
        while sim.time < t1 - 1e-9:
            sim.run(steps=every - 1)
            p, e = pair_k(np.array(sim.lattice), sim.scene)
            sim.run(steps=1)
            same += float((np.asarray(sim.segregation_pair_substeps) == p).mean())
            pow2, exact, n = pow2 + int(p.sum()), exact + int(e.sum()), n + 1
        out.append({"from": t0, "to": t1, "samples": n, "pow2": pow2 / n, "exact": exact / n, "agree": same / n})
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scene", default=str(REPO / "scenes" / "default.toml"))
    ap.add_argument("--times", type=float, nargs="+", default=[0.0, 2.0, 5.0, 10.0, 20.0])
    ap.add_argument("--classes", type=int, default=16)
    ap.add_argument("--threads", type=int, default=None)
    ap.add_argument("--substeps", type=float, nargs=2, metavar=("EARLY", "END"))
    ap.add_argument("--every", type=int, default=100)
    ap.add_argument("--json", help="write the numbers here")
    a = ap.parse_args(argv)
    scene = grainca.load_scene(a.scene)
    sim = grainca.Simulation(scene, threads=a.threads)
    canonical = sim.scene
    rows = []
    print(f"{a.scene}: {canonical['lattice']['nz']} x {canonical['lattice']['nx']}, dt {canonical['time']['dt']:g}; "
          "per step, both half-steps, every pair-row at its sub-steps' dt", flush=True)
    for t in sorted(a.times):
        if t > sim.time:
            sim.run(until=t)
        r = state_counts(np.array(sim.lattice), canonical, a.classes)
        r["time"] = sim.time
        rows.append(r)
        sw = r["swaps"]
        parts = []
        for name in (k for k in r if isinstance(r[k], dict)):
            v = r[name]
            parts.append(f"{name}: {v['candidates'] / sw:.2f} candidates a swap, {v['dense_pairs']:.0f} dense pairs")
        print(f"t = {sim.time:g}: {sw:.0f} swaps a step; " + "; ".join(parts)
              + f"; pair-row sub-steps a step {r['pair_substeps_pow2']} (powers of two), "
              f"{r['pair_substeps_exact']} (exact ceil(c_P / c_max))", flush=True)
    spans = []
    if a.substeps:
        spans = substeps_over(scene, [(0.0, a.substeps[0]), tuple(a.substeps)], a.every, a.threads)
        for s in spans:
            print(f"t = {s['from']:g}..{s['to']:g} ({s['samples']} samples, every {a.every} steps): pair-row sub-steps "
                  f"a step {s['pow2']:.1f} (powers of two), {s['exact']:.1f} (exact), exact / powers of two "
                  f"{s['exact'] / s['pow2']:.3f}; the engine's k_P is this power of two in {100 * s['agree']:.1f} % "
                  "of pair-rows", flush=True)
        print(f"late / early pair-row sub-steps a step: {spans[1]['pow2'] / spans[0]['pow2']:.2f} (powers of two), "
              f"{spans[1]['exact'] / spans[0]['exact']:.2f} (exact)")
    if a.json:
        Path(a.json).write_text(json.dumps({"cpu": provenance.cpu(), "grainca": grainca.__version__, "scene": a.scene, "rows": rows,
                                            "substeps": spans}, indent=1, default=float))
    return 0


if __name__ == "__main__":
    sys.exit(main())
