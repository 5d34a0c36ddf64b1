#!/usr/bin/env python3
"""Cost of the continuum against the CA on the 50-row polydisperse problem (docs/accuracy.md).

    python tools/continuum_speed.py [--repeats N]

Writes docs/accuracy/continuum_speed.json and the generated table of docs/accuracy.md
("Speed: the 50-row polydisperse solve to t = 2").

Runs each solve `--repeats` times, interleaved (continuum, CA, continuum, CA, ...), and
keeps each one's fastest wall time: on a shared machine the minimum is the least
disturbed, and interleaving exposes both to the same load. Errors are against the
study's reference (continuum form="ca" at N = 800, 40 classes per decade), as in
tools/accuracy.py --extra; the CA's is the mean over seeds 1-3.
"""
import argparse
import os
import time

import numpy as np

import grainca
from grainca import continuum as C
from grainca import provenance

TIMES = (0.5, 1.0, 2.0)


ROOT = os.path.abspath(os.path.join(os.path.dirname(__file__), ".."))
OUT = os.path.join(ROOT, "docs", "accuracy", "continuum_speed.json")
DOC = os.path.join(ROOT, "docs", "accuracy.md")
SECTION = "tools/continuum_speed.py"
DS = (0.0, 0.01)
BASE = "continuum ca, 50 rows, 40/decade"   # the ratios' denominator


def measure(D, repeats):
    """{solve: (fastest wall of ``repeats``, relative error or (mean, sd) over CA seeds)}."""
    sc = {"lattice": {"nz": 50, "nx": 1000, "seed": 1}, "time": {"dt": 0.002, "end": 2.0},
          "initial": {"kind": "powerlaw", "alpha": -2.0}, "segregation": {"k_s": 1.0}}
    if D:
        sc["mixing"] = {"D": D}
    ref = C.solve(sc, TIMES, form="ca", nz=800, classes_per_decade=40).mean_size.reshape(3, 50, 16).mean(axis=2)
    norm = float(ref.mean())
    runs = {}
    for rep in range(repeats):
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
            runs[k] = (min(min(walls), runs.get(k, (np.inf,))[0]), (float(np.mean(errs)), float(np.std(errs, ddof=1))))
    return runs


def table(data):
    """The page's table: each solve's error, fastest wall time and ratio, D = 0 beside D = 0.01."""
    head = ["| solve |"] + [f" relative error, D = {D:g} | wall | / {BASE} |" for D in DS]
    lines = ["".join(head), "|---" * (1 + 3 * len(DS)) + "|"]
    for k in data[str(DS[0])]:
        cells = [k]
        for D in DS:
            runs = data[str(D)]
            w, e = runs[k]
            es = f"{e:.2%}" if not isinstance(e, (list, tuple)) else f"{e[0]:.2%} ± {e[1]:.2%}"
            cells += [es, f"{w:.3f} s", f"{w / runs[BASE][0]:.1f}"]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args(argv)
    rec = provenance.record(provenance.command("python tools/continuum_speed.py", argv))
    data = {"repeats": args.repeats, "load": os.getloadavg()[0], **{str(D): measure(D, args.repeats) for D in DS}}
    provenance.write_json(OUT, data, rec)
    text = table(provenance.jsonable(data))
    provenance.replace_section(DOC, SECTION, f"Fastest wall time of {args.repeats} interleaved repeats "
                               f"(load average {data['load']:.1f} at the start):\n\n{text}", rec)
    print(text)


if __name__ == "__main__":
    main()
