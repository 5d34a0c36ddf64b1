#!/usr/bin/env python3
"""The paper's continuum model against the CA (docs/continuum.md, sections 9-11).

    python tools/continuum_vs_ca.py [--quick] [--only A,B,C]

A  polydisperse segregation (alpha_i = -2, N_z = 50), with and without mixing: which
   continuum form (the CA's mean field, form="ca", or the paper's flux, form="paper")
   the CA approaches as N_x grows.
B  closed comminution (N_z = 1) and cycles of crushing: alpha of the grading and the
   time to reach it, CA against the continuum.
C  coupled scenes (comminution + segregation [+ mixing], comminution + mixing, as
   figures 15, 16 and 13 of the reproduction, on smaller lattices): row means and
   alpha, CA against the continuum.

Writes docs/continuum/results.json (with its provenance), the generated table of
docs/continuum.md 12.1, and prints the numbers sections 12.2 and 12.3 quote.
Wall times are time.perf_counter around each solve on a shared machine (one CA thread):
ratios within one run, not absolute speeds.
"""

from __future__ import annotations

import argparse
import os
import sys
import time

import numpy as np

import grainca
from grainca import analysis
from grainca import continuum as C
from grainca import provenance

ROOT = os.path.abspath(os.path.join(os.path.dirname(__file__), ".."))
OUT = os.path.join(ROOT, "docs", "continuum")
FIT = dict(smin=1e-4, smax=1e-1, n=31)
SIZES = analysis.log_sizes(FIT["smin"], FIT["smax"], FIT["n"])


def alpha_of_cdf(F):
    keep = F > 0
    if np.count_nonzero(keep) < 3:
        return float("nan")
    return float(3.0 - np.polyfit(np.log(SIZES[keep]), np.log(F[keep]), 1)[0])


def alpha_cells(cells):
    try:
        return analysis.fractal_dimension(cells, **FIT).alpha
    except ValueError:
        return float("nan")


def ca_history(sc, times, threads=1, alpha=False):
    sim = grainca.Simulation(sc, threads=threads)
    means, alphas, wall = [], [], 0.0
    for t in times:
        t0 = time.perf_counter()
        if not sim.absorbing():
            sim.run(until=t)
        wall += time.perf_counter() - t0
        means.append(sim.row_mean().copy())
        if alpha:
            alphas.append(alpha_cells(np.asarray(sim.lattice)))
    return np.array(means), np.array(alphas), wall, sim


def l1(a, b):
    return float(np.mean(np.abs(np.asarray(a) - np.asarray(b))))


# --------------------------------------------------------------------------- #

def part_a(cfg):
    times = (0.5, 1.0, 2.0)
    out = []
    for D in (0.0, 0.01):
        nz = 50
        base = {"lattice": {"nz": nz, "nx": 100, "seed": 1}, "time": {"dt": 0.002, "end": 2.0},
                "initial": {"kind": "powerlaw", "alpha": -2.0}, "segregation": {"k_s": 1.0}}
        if D:
            base["mixing"] = {"D": D}
        cont = {}
        for form in C.FORMS:
            t0 = time.perf_counter()
            r = C.solve(base, times, form=form, classes_per_decade=cfg["cpd"])
            cont[form] = (r.mean_size, time.perf_counter() - t0)
        fine = C.solve(base, times, form="ca", nz=8 * nz, classes_per_decade=cfg["cpd"]).mean_size
        fine = fine.reshape(len(times), nz, 8).mean(axis=2)
        rec = {"D": D, "nz": nz, "forms_l1": l1(cont["ca"][0], cont["paper"][0]),
               "ca_form_vs_fine_z": l1(cont["ca"][0], fine),
               "continuum_wall": {f: cont[f][1] for f in C.FORMS}, "ca": []}
        for nx in cfg["a_nx"]:
            rows = []
            for seed in cfg["a_seeds"][nx]:
                sc = {**base, "lattice": {"nz": nz, "nx": nx, "seed": seed}}
                m, _, wall, _ = ca_history(sc, times)
                rows.append({"seed": seed, "wall": wall,
                             "l1_ca_form": l1(m, cont["ca"][0]), "l1_paper_form": l1(m, cont["paper"][0]),
                             "l1_fine_z": l1(m, fine),
                             "l1_t_ca_form": [l1(m[k], cont["ca"][0][k]) for k in range(len(times))],
                             "l1_t_paper_form": [l1(m[k], cont["paper"][0][k]) for k in range(len(times))]})
            rec["ca"].append({"nx": nx, "runs": rows})
            print(f"A D={D} nx={nx}: " + ", ".join(
                f"ca-form {np.mean([r['l1_ca_form'] for r in rows]):.5f} paper-form "
                f"{np.mean([r['l1_paper_form'] for r in rows]):.5f}" for _ in [0]), file=sys.stderr, flush=True)
        out.append(rec)
    return out


def part_b(cfg):
    res = {"closed": [], "cycles": None}
    times = cfg["b_times"]
    for beta in (0.05, 0.2, 0.8):
        sc = {"lattice": {"nz": 1, "nx": cfg["b_nx"], "seed": 1}, "time": {"dt": 0.05, "end": max(times)},
              "initial": {"kind": "powerlaw", "alpha": -2.0}, "comminution": {"k_b": 1.0, "beta": beta}}
        ca = []
        for seed in (1, 2):
            sc["lattice"]["seed"] = seed
            sim = grainca.Simulation(sc, threads=1)
            al, mean, absorbed = [], [], None
            t0 = time.perf_counter()
            for t in times:
                if not sim.absorbing():
                    sim.run(until=t)
                    if sim.absorbing() and absorbed is None:
                        absorbed = sim.time
                al.append(alpha_cells(np.asarray(sim.lattice)))
                mean.append(float(np.mean(sim.lattice)))
            ca.append({"seed": seed, "alpha": al, "mean": mean, "absorbed_at": absorbed,
                       "wall": time.perf_counter() - t0})
        t0 = time.perf_counter()
        r = C.solve(sc, times, form="paper", classes_per_decade=cfg["cpd_b"])
        wall = time.perf_counter() - t0
        F = r.cdf(SIZES)[:, 0, :]
        cont = {"alpha": [alpha_of_cdf(f) for f in F], "mean": r.mean_size[:, 0].tolist(), "wall": wall}
        res["closed"].append({"beta": beta, "times": list(times), "ca": ca, "continuum": cont})
        print(f"B beta={beta}: CA alpha {ca[0]['alpha']}, absorbed {ca[0]['absorbed_at']}; continuum alpha "
              f"{np.round(cont['alpha'], 3).tolist()} mean {np.round(cont['mean'], 4).tolist()}",
              file=sys.stderr, flush=True)
    sc = {"lattice": {"nz": 1, "nx": cfg["b_nx"], "seed": 1}, "time": {"dt": 0.05},
          "initial": {"kind": "powerlaw", "alpha": -2.0}, "comminution": {"k_b": 1.0, "beta": 0.2},
          "cycles": {"count": cfg["b_cycles"]}}
    sim = grainca.Simulation(sc, threads=1)
    cyc = []
    for c in range(1, cfg["b_cycles"] + 1):
        sim.run(cycles=1)
        if c in (1, 2, 5, 10, 20, 50, 100) or c == cfg["b_cycles"]:
            cyc.append({"cycle": c, "time": sim.time, "alpha": alpha_cells(np.asarray(sim.lattice)),
                        "mean": float(np.mean(sim.lattice))})
    try:
        C.solve(sc, [1.0])
        refusal = None
    except ValueError as e:
        refusal = str(e)
    res["cycles"] = {"ca": cyc, "continuum_refusal": refusal}
    print(f"B cycles: {cyc}", file=sys.stderr, flush=True)
    return res


def part_c(cfg):
    out = []
    cases = [("crush+seg (fig15-like)", {"segregation": {"k_s": 1.0}}, cfg["c_nz"], 0.0005),
             ("crush+seg+mix D=0.005 (fig16-like)", {"segregation": {"k_s": 1.0}, "mixing": {"D": 0.005}},
              cfg["c_nz"], 0.0005),
             ("crush+mix D=0.01 (fig13-like)", {"mixing": {"D": 0.01}}, 11, 0.05)]
    for name, extra, nz, dt in cases:
        times = cfg["c_times13"] if "fig13" in name else cfg["c_times"]
        sc = {"lattice": {"nz": nz, "nx": cfg["c_nx"], "seed": 1}, "time": {"dt": dt, "end": max(times)},
              "initial": {"kind": "powerlaw", "alpha": -2.0}, "comminution": {"k_b": 1.0, "beta": 0.2}, **extra}
        ca = []
        for seed in (1, 2):
            sc["lattice"]["seed"] = seed
            try:
                m, al, wall, sim = ca_history(sc, times, alpha=True)
            except ValueError as e:
                ca.append({"seed": seed, "refused": str(e)})
                continue
            bottom = alpha_cells(np.asarray(sim.lattice)[0])
            ca.append({"seed": seed, "mean": m.tolist(), "alpha": al.tolist(), "wall": wall,
                       "column_mean": m.mean(axis=1).tolist(), "bottom_alpha": bottom})
        t0 = time.perf_counter()
        r = C.solve(sc, times, form="paper", classes_per_decade=cfg["cpd_b"])
        wall = time.perf_counter() - t0
        pooled = r.cdf(SIZES).mean(axis=1)    # every row the same volume: the pooled grading
        cont = {"mean": r.mean_size.tolist(), "alpha": [alpha_of_cdf(f) for f in pooled], "wall": wall,
                "column_mean": r.mean_size.mean(axis=1).tolist(),
                "bottom_alpha": alpha_of_cdf(r.cdf(SIZES)[-1, 0])}
        good = [c for c in ca if "mean" in c]
        l1s = [l1(c["mean"], r.mean_size) for c in good]
        rec = {"name": name, "nz": nz, "nx": cfg["c_nx"], "dt": dt, "times": list(times), "ca": ca,
               "continuum": cont, "l1_sbar": l1s}
        if len(good) == 2:
            rec["l1_ca_seeds"] = l1(good[0]["mean"], good[1]["mean"])
        out.append(rec)
        print(f"C {name}: L1(CA, continuum) {l1s}, CA seeds {rec.get('l1_ca_seeds')}; column mean CA "
              f"{np.round(good[0]['column_mean'], 4).tolist() if good else None} cont "
              f"{np.round(cont['column_mean'], 4).tolist()}; alpha CA {np.round(good[0]['alpha'], 3).tolist() if good else None}"
              f" cont {np.round(cont['alpha'], 3).tolist()}", file=sys.stderr, flush=True)
    return out


FULL = dict(cpd=40, cpd_b=10, a_nx=(100, 1000, 10000), a_seeds={100: (1, 2, 3, 4), 1000: (1, 2, 3, 4), 10000: (1, 2)},
            b_nx=100000, b_times=(0.5, 1.0, 2.0, 5.0, 10.0, 20.0), b_cycles=20,
            c_nz=40, c_nx=1000, c_times=(0.5, 1.0, 2.0), c_times13=(1.0, 5.0, 20.0))
QUICK = dict(cpd=20, cpd_b=5, a_nx=(100, 1000), a_seeds={100: (1, 2), 1000: (1, 2)},
             b_nx=10000, b_times=(1.0, 5.0, 10.0), b_cycles=5,
             c_nz=20, c_nx=200, c_times=(0.5, 1.0), c_times13=(1.0, 5.0))


DOC = os.path.join(ROOT, "docs", "continuum.md")
SECTION = "tools/continuum_vs_ca.py"   # docs/continuum.md 12.1's generated table (grainca.provenance)


def table_a(parts):
    """docs/continuum.md 12.1: the CA against both closures as N_x grows, mean +- standard
    error over seeds of the L1 distance over rows and times."""
    def mse(values):
        v = np.asarray(values, dtype=float)
        return f"{v.mean():.5f} ± {(v.std(ddof=1) / np.sqrt(v.size) if v.size > 1 else 0.0):.5f}"

    lines = ["| D | $N_x$ | seeds | CA vs `form=\"ca\"` | CA vs `form=\"paper\"` |", "|---|---|---|---|---|"]
    for rec in parts:
        for row in rec["ca"]:
            runs = row["runs"]
            lines.append(f"| {rec['D']:g} | {row['nx']} | {len(runs)} | {mse([r['l1_ca_form'] for r in runs])} | "
                         f"{mse([r['l1_paper_form'] for r in runs])} |")
    lines += ["", "The two closures differ from each other by "
              + " and ".join(f"{rec['forms_l1']:.4f} (D = {rec['D']:g})" for rec in parts) + "."]
    return "\n".join(lines)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--only", default="A,B,C")
    args = ap.parse_args(argv)
    cfg = QUICK if args.quick else FULL
    parts = [p.strip() for p in args.only.split(",")]
    path = os.path.join(OUT, "results.json" if not args.quick else "results_quick.json")
    # The command that regenerates the whole file: every part, quick or not.
    rec = provenance.record(provenance.command("python tools/continuum_vs_ca.py", ["--quick"] if args.quick else []))
    data = {}
    if set(parts) != {"A", "B", "C"}:
        # Parts not rerun are kept, but only from this engine: one file, one engine's numbers.
        try:
            data = provenance.earlier_results(path, f"--only {args.only}", rec["command"])
        except ValueError as e:
            sys.exit(f"continuum_vs_ca.py: error: {e}")
    data.update({"generated": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()), "quick": bool(args.quick),
                 "load": os.getloadavg()[0]})
    start = time.perf_counter()
    for p, fun in (("A", part_a), ("B", part_b), ("C", part_c)):
        if p in parts:
            data[p] = fun(cfg)
            print(f"[{time.perf_counter() - start:.0f} s] part {p} done", file=sys.stderr, flush=True)
            os.makedirs(OUT, exist_ok=True)
            provenance.write_json(path, data, rec)
    if "A" in data:
        print(table_a(data["A"]))
        if not args.quick:
            provenance.replace_section(DOC, SECTION, table_a(data["A"]), rec)


if __name__ == "__main__":
    main()
