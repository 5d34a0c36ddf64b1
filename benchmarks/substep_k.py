#!/usr/bin/env python3
"""Long coupled runs on one thread: the CPU per step of a run's late, sub-stepped part
against its first steps, per-band sub-steps against the lattice-wide k (issue 27).

    python benchmarks/substep_k.py [--scene scenes/default.toml] [--early 5] [--end 20]
                                   [--chunk 1] [--json FILE]

Runs the scene twice in this process, with segregation.substep_k = "band" and
"lattice", one thread each, advancing them in turn by `--chunk` of model time (A B A B
...: both see the same load on a shared machine), and times each chunk with
time.process_time (one thread, so the run's own CPU). Prints, per mode, the CPU per step
of t = 0..early (the first 10^4 steps of the default scene) and of t = early..end (what
`grainca resume --end 20` of the t = 5 file computes: a resume is bit-identical to the
run that was never stopped), their ratio (the target is at most 1.3), the sub-steps a step
took (its largest k) and the pair-row sub-steps per step and pair of rows (the work per
band), and the ratio band / lattice of the late CPU per step. docs/performance.md
("Per-band sub-steps") has the figures. Nothing here asserts: it measures.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import grainca
from grainca import provenance

REPO = Path(__file__).resolve().parents[1]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scene", default=str(REPO / "scenes" / "default.toml"))
    ap.add_argument("--early", type=float, default=5.0, help="end of the early part (model time)")
    ap.add_argument("--end", type=float, default=20.0)
    ap.add_argument("--chunk", type=float, default=1.0, help="model time each run advances in its turn")
    ap.add_argument("--json", help="write the numbers here")
    a = ap.parse_args(argv)

    base = grainca.load_scene(a.scene)
    base["time"]["end"] = a.end
    sims, rec = {}, {}
    for how in ("band", "lattice"):
        sc = json.loads(json.dumps(base))
        sc["segregation"]["substep_k"] = how
        sims[how] = grainca.Simulation(sc, threads=1)
        rec[how] = {"t": [0.0], "steps": [0], "cpu": [0.0], "substeps": [0], "pair_substeps": [0]}
    nz1 = base["lattice"]["nz"] - 1
    t = 0.0
    while t < a.end - 1e-12:
        t = min(a.end, t + a.chunk)
        for how, sim in sims.items():
            t0 = time.process_time()
            sim.run(until=t)
            cpu = time.process_time() - t0
            r = rec[how]
            r["t"].append(sim.time)
            r["steps"].append(sim.steps)
            r["cpu"].append(r["cpu"][-1] + cpu)
            r["substeps"].append(sim.segregation_substeps)
            r["pair_substeps"].append(nz1 * sim.segregation_substeps - sim.segregation_pair_substeps_skipped)
            print(f"{how:7s} t = {sim.time:5.2f}: {cpu:6.2f} CPU s this chunk, "
                  f"{(r['substeps'][-1] - r['substeps'][-2]) / max(1, r['steps'][-1] - r['steps'][-2]):.2f} sub-steps a step",
                  file=sys.stderr, flush=True)

    def part(r, t_from, t_to):
        i = min(range(len(r["t"])), key=lambda k: abs(r["t"][k] - t_from))
        j = min(range(len(r["t"])), key=lambda k: abs(r["t"][k] - t_to))
        steps = r["steps"][j] - r["steps"][i]
        return {"steps": steps, "cpu": r["cpu"][j] - r["cpu"][i], "cpu_per_step": (r["cpu"][j] - r["cpu"][i]) / steps,
                "substeps_per_step": (r["substeps"][j] - r["substeps"][i]) / steps,
                "pair_substeps_per_step_and_pair": (r["pair_substeps"][j] - r["pair_substeps"][i]) / steps / nz1}

    out = {"cpu": provenance.cpu(), "scene": a.scene, "early": a.early, "end": a.end, "threads": 1, "modes": {}}
    print(f"CPU: {out['cpu']}; {a.scene}, one thread, t = 0..{a.early:g} against t = {a.early:g}..{a.end:g}")
    print("| substep_k | early CPU s / steps | late CPU s / steps | late / early CPU per step | "
          "sub-steps a step (largest k), early / late | pair-row sub-steps a step and pair, early / late |")
    print("|---|---|---|---|---|---|")
    for how in sims:
        e, l = part(rec[how], 0.0, a.early), part(rec[how], a.early, a.end)
        out["modes"][how] = {"early": e, "late": l, "ratio": l["cpu_per_step"] / e["cpu_per_step"], "record": rec[how]}
        print(f"| {how} | {e['cpu']:.1f} / {e['steps']} | {l['cpu']:.1f} / {l['steps']} | "
              f"{l['cpu_per_step'] / e['cpu_per_step']:.2f} | {e['substeps_per_step']:.2f} / {l['substeps_per_step']:.2f} | "
              f"{e['pair_substeps_per_step_and_pair']:.2f} / {l['pair_substeps_per_step_and_pair']:.2f} |")
    b, lt = out["modes"]["band"]["late"], out["modes"]["lattice"]["late"]
    out["band_over_lattice_late"] = b["cpu_per_step"] / lt["cpu_per_step"]
    print(f"late CPU per step, band / lattice: {out['band_over_lattice_late']:.3f}")
    if a.json:
        Path(a.json).write_text(json.dumps(out, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
