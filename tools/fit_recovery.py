"""Measure grainca.fit's recovery of known coefficients (docs/fitting.md).

    python tools/fit_recovery.py                 # every case, 5 data seeds each (the 40 x 1000 one the longest)
    python tools/fit_recovery.py --only "segregation+mixing at 40 x 1000" --data-seed-list 1   # issue 27's case
    python tools/fit_recovery.py --only crush --data-seeds 2

For each case: synthetic observations made by the CA at another seed and 4 x the
model's N_x, one per data seed; a fit of each from a start away from the truth, with
its own model seeds (1000 x the data seed's index, and the bootstrap's after it); then
the bias and spread of the estimates over data seeds against the standard error the
fit reports. The worked example fits a reproduction figure's scene
(scenes/paper/fig14_bi_seg_diffusion.toml, member D = 0.05, quick lattice) from an
output file the executable wrote at the figure's own N_x = 1000.
Writes docs/fitting/recovery.json (with its provenance; fig14_fit.png points at it) and
prints Markdown tables.
"""

from __future__ import annotations

import argparse
import copy
import json
import os
import subprocess
import sys
import tempfile
import time

import numpy as np

import grainca
from grainca import provenance
from grainca.executable import find_executable

HERE = os.path.dirname(os.path.abspath(__file__))
REPO = os.path.dirname(HERE)

SEG_MIX = {
    "lattice": {"nz": 20, "nx": 200, "seed": 1},
    "time": {"dt": 0.005, "end": 1.0},
    "initial": {"kind": "bidisperse", "small": 0.5, "large": 1.0, "fraction_small": 0.5},
    "segregation": {"k_s": 1.0},
    "mixing": {"D": 0.05},
}
CRUSH = {
    "lattice": {"nz": 1, "nx": 2000, "seed": 1},
    "time": {"dt": 0.05, "end": 3.0},
    "initial": {"kind": "powerlaw", "alpha": -2.0},
    "comminution": {"k_b": 1.0, "beta": 0.2},
}
ALL_THREE = {
    "lattice": {"nz": 10, "nx": 200, "seed": 1},
    "time": {"dt": 0.002, "end": 1.0},
    "initial": {"kind": "powerlaw", "alpha": -2.0},
    "comminution": {"k_b": 1.0, "beta": 0.2},
    "segregation": {"k_s": 0.5},
    "mixing": {"D": 0.02},
}

# All three rules where D is resolvable: twice the rows and a diffusion length over the run of about six
# of them (the N_z = 10 case above has two, and its D is not determined by its observations).
ALL_THREE_20 = {
    "lattice": {"nz": 20, "nx": 200, "seed": 1},
    "time": {"dt": 0.002, "end": 1.0},
    "initial": {"kind": "powerlaw", "alpha": -2.0},
    "comminution": {"k_b": 1.0, "beta": 0.2},
    "segregation": {"k_s": 0.5},
    "mixing": {"D": 0.05},
}

# The held-out case of issue 27 (a two-parameter fit of a 40 x 1000 model, observations to t = 4), as
# near as its description goes: the segregation + mixing case on twice the rows and five times the
# columns, run four times as long, with a diffusion length over the run of about a fifth of the height.
SEG_MIX_40 = {
    "lattice": {"nz": 40, "nx": 1000, "seed": 1},
    "time": {"dt": 0.005, "end": 4.0},
    "initial": {"kind": "bidisperse", "small": 0.5, "large": 1.0, "fraction_small": 0.5},
    "segregation": {"k_s": 1.0},
    "mixing": {"D": 0.01},
}

CASES = {
    # name: (scene with the true values, {key: bounds}, start, times, sizes or None)
    "segregation+mixing": (SEG_MIX, {"segregation.k_s": (0.2, 5.0), "mixing.D": (1e-3, 0.2)},
                           {"segregation.k_s": 2.5, "mixing.D": 0.005}, np.linspace(0, 1, 11), None),
    "segregation+mixing at 40 x 1000": (SEG_MIX_40, {"segregation.k_s": (0.2, 5.0), "mixing.D": (1e-3, 0.2)},
                                        {"segregation.k_s": 2.5, "mixing.D": 0.005}, np.linspace(0, 4, 11), None),
    "comminution": (CRUSH, {"comminution.k_b": (0.1, 10.0), "comminution.beta": (0.05, 0.5)},
                    {"comminution.k_b": 3.0, "comminution.beta": 0.4}, np.linspace(0, 3, 7),
                    np.logspace(-6, 0, 25)),
    "all three": (ALL_THREE, {"comminution.k_b": (0.1, 10.0), "segregation.k_s": (0.05, 2.0),
                              "mixing.D": (1e-3, 0.2)},
                  {"comminution.k_b": 3.0, "segregation.k_s": 0.2, "mixing.D": 0.005}, np.linspace(0, 1, 6),
                  np.logspace(-5, 0, 21)),
    "all three at N_z = 20": (ALL_THREE_20, {"comminution.k_b": (0.1, 10.0), "segregation.k_s": (0.05, 2.0),
                                           "mixing.D": (1e-3, 0.2)},
                            {"comminution.k_b": 3.0, "segregation.k_s": 0.2, "mixing.D": 0.005},
                            np.linspace(0, 1, 11), np.logspace(-5, 0, 21)),
}


def truth_of(scene, params):
    return {k: scene[k.split(".")[0]][k.split(".")[1]] for k in params}


def synthetic(scene, seed, nx, times, sizes):
    sc = copy.deepcopy(scene)
    sc["lattice"].update(seed=seed, nx=nx)
    return grainca.observe(sc, times, sizes=sizes)


def summarise(truth, fits, params=None):
    rows = {}
    for k, v in truth.items():
        est = np.array([f["values"][k] for f in fits])
        se = np.array([f["uncertainty"][k] for f in fits])
        lo, hi = (params or {}).get(k, (0.0, 1.0))
        if lo > 0 and hi / lo >= 10:
            # a log-scaled key: its se is the fitting coordinate's (ln) times the slope, so the error is
            # measured in ln too (a linear (est - v) / se is no test near a bound or for a wide se)
            z = (np.log(est) - np.log(v)) / (se / est)
        else:
            z = (est - v) / se
        inside = sum(1 for f in fits if f["interval"][k][0] <= v <= f["interval"][k][1])
        rows[k] = {"truth": v, "within_interval": inside, "mean": float(est.mean()), "bias": float(est.mean() - v),
                   "sd_over_data_seeds": float(est.std(ddof=1)) if est.size > 1 else None,
                   "mean_reported_se": float(se.mean()), "within_2se": int(np.sum(np.abs(z) <= 2)),
                   "max_abs_error_over_se": float(np.max(np.abs(z))), "n": int(est.size)}
    return rows


def print_summary(summary):
    """The Markdown rows of a summary (summarise): one per coefficient."""
    for k, s in summary.items():
        sd = s["sd_over_data_seeds"]   # None for one data seed
        print(f"| `{k}` | {s['truth']:g} | {s['mean']:.4g} | {s['bias']:+.2g} | {'-' if sd is None else f'{sd:.2g}'} | "
              f"{s['mean_reported_se']:.2g} | {s['within_2se']}/{s['n']} | {s['within_interval']}/{s['n']} |")


def ca_runs(res):
    """The CA's engine runs of a fit (each seed one, the continuum's check among them): FitResult.model_runs
    since issue 27; before it, the CA fit's evaluations and the check's runs."""
    if getattr(res, "model_runs", None):
        return res.model_runs["ca"]
    check = len(res.model_check["seeds"]) if res.model_check is not None else 0
    return (res.n_evaluations if res.model == "ca" else 0) + check


def run_case(name, data_seeds):
    scene, params, start, times, sizes = CASES[name]
    truth = truth_of(scene, params)
    base = copy.deepcopy(scene)
    for k, v in start.items():
        base[k.split(".")[0]][k.split(".")[1]] = v
    fits, continuum_fits = [], []
    for s in data_seeds:
        obs = synthetic(scene, 100 + s, 4 * scene["lattice"]["nx"], times, sizes)
        t0 = time.perf_counter()
        # fresh model seeds per data seed as well: with the same model seeds for every data seed, the
        # error that the model's own noise puts on the fit would be shared by all of them, and the
        # spread over data seeds would miss it (a first run of this tool did that)
        res = grainca.fit(base, obs, params, seeds=[1000 * s])
        wall = time.perf_counter() - t0
        runs = ca_runs(res)
        print(f"  {name}, data seed {100 + s}: " + ", ".join(
            f"{k} = {res.values[k]:.4g} +- {res.uncertainty[k]:.2g}" for k in params)
            + f"; {res.n_evaluations} evaluations, {runs} CA runs, {wall:.1f} s", flush=True)
        fits.append({"data_seed": 100 + s, "interval": res.interval,
                     "model_seeds": res.seeds + [x for f in res.bootstrap_fits for x in f["seeds"]],
                     "bootstrap_values": [f["values"] for f in res.bootstrap_fits], "values": res.values,
                     "uncertainty": res.uncertainty,
                     "parts": res.uncertainty_parts, "evaluations": res.n_evaluations, "ca_runs": runs,
                     "model_runs": getattr(res, "model_runs", None), "wall": wall,
                     "cost": res.cost, "notes": res.notes, "model": res.model, "model_reason": res.model_reason,
                     "model_check": res.model_check})
        if grainca.continuum.expressible(base) is None and sizes is None:
            # the continuum's own fit of the same data (what "auto" weighed), with its model term
            t0 = time.perf_counter()
            rc = grainca.fit(base, obs, params, model="continuum", seeds=[1000 * s])
            print(f"    continuum: " + ", ".join(f"{k} = {rc.values[k]:.4g} +- {rc.uncertainty[k]:.2g}" for k in params)
                  + f" ({', '.join(f'{n} {d[k]:.2g}' for n, d in rc.uncertainty_parts.items() for k in list(params)[:1])}"
                  f" for {list(params)[0]}); {rc.n_evaluations} runs, {time.perf_counter() - t0:.2f} s", flush=True)
            continuum_fits.append({"data_seed": 100 + s, "interval": rc.interval, "values": rc.values,
                                   "uncertainty": rc.uncertainty, "parts": rc.uncertainty_parts,
                                   "evaluations": rc.n_evaluations, "wall": time.perf_counter() - t0,
                                   "model_check": rc.model_check})
    nz, nx = scene["lattice"]["nz"], scene["lattice"]["nx"]
    steps = int(round(scene["time"]["end"] / scene["time"]["dt"]))
    return {"scene": scene, "params": {k: list(v) for k, v in params.items()}, "start": start,
            "times": list(map(float, times)), "gradings": sizes is not None, "model_nx": nx,
            "data_nx": 4 * nx, "cell_updates_per_run": nz * nx * steps, "fits": fits,
            "summary": summarise(truth, fits, params),
            "continuum_fits": continuum_fits,
            "continuum_summary": summarise(truth, continuum_fits, params) if continuum_fits else None}


def worked_example(tmp):
    from grainca.reproduce.figfile import load_figure

    fig = load_figure(os.path.join(REPO, "scenes", "paper", "fig14_bi_seg_diffusion.toml"), quick=True)
    member = next(ms for ms in fig.members if ms[0].name.startswith("D = 0.05"))[0]
    truth_scene = copy.deepcopy(member.scene)
    truth_scene["lattice"]["nx"] = 1000          # the figure's own N_x (quick mode uses 100)
    truth_scene["output"] = {"every": 0.1}
    path = os.path.join(tmp, "fig14_truth.toml")
    with open(path, "w") as f:
        f.write(grainca._core.scene_text(grainca.validate_scene(truth_scene)))
    out = os.path.join(tmp, "fig14_truth.h5")
    t0 = time.perf_counter()
    subprocess.run([find_executable(), "run", path, "-o", out], check=True, capture_output=True)
    data_wall = time.perf_counter() - t0
    base = copy.deepcopy(member.scene)
    base["segregation"]["k_s"], base["mixing"]["D"] = 2.5, 0.005
    params = {"segregation.k_s": (0.2, 5.0), "mixing.D": (1e-3, 0.2)}
    t0 = time.perf_counter()
    res = grainca.fit(base, out, params)
    wall = time.perf_counter() - t0
    t0 = time.perf_counter()
    rc = grainca.fit(base, out, params, model="continuum")
    wall_c = time.perf_counter() - t0
    print(rc)
    png = os.path.join(REPO, "docs", "fitting", "fig14_fit.png")
    res.figure(png)
    print(res)
    return {"member": member.name, "scene": member.scene, "data_nx": 1000, "data_wall": data_wall,
            "interval": res.interval, "method": res.uncertainty_method,
            "params": {k: list(v) for k, v in params.items()}, "values": res.values,
            "uncertainty": res.uncertainty, "parts": res.uncertainty_parts, "evaluations": res.n_evaluations,
            "wall": wall, "notes": res.notes, "model": res.model, "model_reason": res.model_reason,
            "model_check": res.model_check, "figure": os.path.relpath(png, REPO),
            "continuum": {"values": rc.values, "uncertainty": rc.uncertainty, "parts": rc.uncertainty_parts,
                          "interval": rc.interval, "evaluations": rc.n_evaluations, "wall": wall_c},
            "truth": {"segregation.k_s": member.scene["segregation"]["k_s"],
                      "mixing.D": member.scene["mixing"]["D"]}}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--only", default=None, help="comma-separated cases (segregation+mixing, comminution, "
                                                 "all three, example)")
    ap.add_argument("--data-seeds", type=int, default=5)
    ap.add_argument("--data-seed-list", default=None, help="comma-separated data seed indices (1 for 101, ...) "
                                                          "instead of 1..--data-seeds")
    ap.add_argument("--json", default=None, help="results file (default docs/fitting/recovery.json; cases already "
                                                 "in it and not re-run are kept)")
    args = ap.parse_args(argv)
    only = args.only.split(",") if args.only else list(CASES) + ["example"]
    os.makedirs(os.path.join(REPO, "docs", "fitting"), exist_ok=True)
    out = args.json or os.path.join(REPO, "docs", "fitting", "recovery.json")
    # The command that regenerates the whole file (every case).
    rec = provenance.record(provenance.command("python tools/fit_recovery.py",
                                               [] if args.data_seeds == 5 else ["--data-seeds", str(args.data_seeds)]))
    results = {}
    if set(only) != set(CASES) | {"example"}:
        # Cases not re-run are kept, but only from this engine: one file, one engine's numbers.
        try:
            results = provenance.earlier_results(out, f"--only {args.only}", rec["command"])
        except ValueError as e:
            print(f"fit_recovery.py: error: {e}", file=sys.stderr)
            return 2
    for name in only:
        if name == "example":
            with tempfile.TemporaryDirectory() as tmp:
                results["example"] = worked_example(tmp)
            continue
        seeds = ([int(x) for x in args.data_seed_list.split(",")] if args.data_seed_list
                 else list(range(1, args.data_seeds + 1)))
        results[name] = run_case(name, seeds)
    results["machine"] = "shared 2-core machine, other engineers' builds running; wall times good to a factor ~2"
    provenance.write_json(out, json.loads(json.dumps(results, default=float)), rec)
    if "example" in results and "example" in only:
        provenance.stamp_png(os.path.join(REPO, results["example"]["figure"]), rec,
                             data=os.path.relpath(out, REPO))
    for name in CASES:
        if name not in results:
            continue
        r = results[name]
        print(f"\n### {name} (model N_x = {r['model_nx']}, data N_x = {r['data_nx']})\n")
        print("| coefficient | truth | mean of fits | bias | sd over data seeds | mean reported se | within 2 se "
              "| within the 95 % interval |")
        print("|---|---|---|---|---|---|---|---|")
        print_summary(r["summary"])
        if r.get("continuum_summary"):
            print("\ncontinuum (model='continuum', with its model term):\n")
            print_summary(r["continuum_summary"])
        print("\nmodels chosen by auto: " + ", ".join(f["model"] for f in r["fits"]))
        walls = [f["wall"] for f in r["fits"]]
        ev = [f.get("ca_runs", f["evaluations"]) for f in r["fits"]]
        print(f"\ncost: {np.mean(ev):.0f} CA runs ({r['cell_updates_per_run']:.2g} cell-updates each), "
              f"{np.mean(walls):.1f} s per fit (min {min(walls):.1f}, max {max(walls):.1f})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
