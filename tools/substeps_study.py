"""Segregation sub-steps: error against cost on long coupled runs (docs/accuracy.md,
"Long coupled runs: segregation sub-steps"; docs/model.md, "Sub-steps").

Runs each case of a study (a scene, a list of dt / c_max / strict variants, seeds) with
the Python engine on one thread, records the row means at fixed times, the gradings
at three depths at the end, the CPU time (time.process_time: less sensitive than wall
time to the other jobs on a shared machine; one thread, so it is the run's own work),
the sub-steps taken, and, at every record, the k each pair of rows would need on its
own (what a per-band choice of k would cost). Writes one JSON file per study.

    python tools/substeps_study.py coupled   # 50 x 800, all three rules, to t = 15
    python tools/substeps_study.py fig16     # figure 16's D = 0.005 member, 100 x 1000 to t = 10
    python tools/substeps_study.py coupled --summary   # print the comparison from the JSON

Per-band sub-steps (segregation.substep_k, docs/accuracy.md "Per-band sub-steps"): the
studies `default` (scenes/default.toml), `fig16-band` (figure 16's D = 0.05 member) and
`ks3` (30 x 1000, k_s = 3) each run the lattice-wide k, the per-band k and dt = 0.0001,
seed by seed in turn (A/B interleaved on the shared machine):

    python tools/substeps_study.py default    # then --summary
    python tools/substeps_study.py all       # every study: runs, charts, docs/accuracy.md's sections

A study's run (without --only) also draws its chart and rewrites its generated section of
docs/accuracy.md; runs already in the JSON are kept when the installed engine made them.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
import tomllib
from pathlib import Path

import numpy as np

import grainca
from grainca import provenance

ROOT = Path(__file__).resolve().parents[1]
OUT = ROOT / "docs" / "accuracy"

BASE = {
    "coupled": {
        "lattice": {"nz": 50, "nx": 800, "seed": 1},
        "time": {"dt": 0.002, "end": 15.0},
        "initial": {"kind": "powerlaw", "alpha": -2.0},
        "comminution": {"k_b": 1.0, "beta": 0.2},
        "segregation": {"k_s": 1.0},
        "mixing": {"D": 0.005},
    },
    "fig16": {
        "lattice": {"nz": 100, "nx": 1000, "seed": 1},
        "time": {"dt": 0.0005, "end": 10.0},
        "initial": {"kind": "powerlaw", "alpha": -2.0},
        "comminution": {"k_b": 1.0, "beta": 0.2},
        "segregation": {"k_s": 1.0},
        "mixing": {"D": 0.005},
    },
    # k_s = 3: the base needs tens of sub-steps a step by t = 8
    "ks3": {
        "lattice": {"nz": 30, "nx": 1000, "seed": 1},
        "time": {"dt": 0.002, "end": 8.0},
        "initial": {"kind": "powerlaw", "alpha": -1.5},
        "comminution": {"k_b": 1.0, "beta": 0.3},
        "segregation": {"k_s": 3.0},
        "mixing": {"D": 0.005},
    },
}


def scene_file(path, member=None):
    """A scene of scenes/ as the study's dict: a scene file as it is, or a figure's base
    with one member's dotted overrides (``"mixing.D" = 0.05``), so the study runs what the
    file says rather than a copy of it."""
    with open(ROOT / "scenes" / path, "rb") as f:
        doc = tomllib.load(f)
    if member is None:
        return {k: doc[k] for k in ("lattice", "time", "initial", "comminution", "segregation", "mixing") if k in doc}
    sc = json.loads(json.dumps(doc["base"]))
    sc.pop("schema", None)
    (m,) = [m for m in doc["member"] if m["name"] == member]
    for key, value in m.items():
        if key != "name":
            table, name = key.split(".")
            sc.setdefault(table, {})[name] = value
    return sc


BASE["default"] = scene_file("default.toml")
# figure 16's D = 0.05 member: ten times the default's mixing (k_s 1, D 0.05 against ks3's
# k_s 3, D 0.005), which carries coarse grains down among the fines the whole run
BASE["fig16-band"] = scene_file("paper/fig16_sturzstrom.toml", "D = 0.05")

# The per-band studies: the reference, then the lattice-wide and the per-band k at the scene's dt.
_BAND = {"default": 0.0005, "fig16-band": 0.0005, "ks3": 0.002}
# (label, dt, segregation overrides); the first is the fixed small-dt reference.
VARIANTS = {
    "coupled": [
        ("reference dt = 0.0001", 0.0001, {}),
        ("dt = 0.002, c_max = 0.2", 0.002, {"c_max": 0.2}),
        ("dt = 0.002, c_max = 0.5", 0.002, {"c_max": 0.5}),
        ("dt = 0.002, c_max = 1", 0.002, {"c_max": 1.0}),
        ("dt = 0.002, c_max = 0.1", 0.002, {"c_max": 0.1}),
        # control: comminution and mixing at a 4 times smaller dt, segregation's c_max the same
        ("dt = 0.0005, c_max = 0.2", 0.0005, {"c_max": 0.2}),
    ],
    "fig16": [
        ("reference dt = 0.0001", 0.0001, {}),
        ("dt = 0.0005, c_max = 0.2", 0.0005, {"c_max": 0.2}),
    ],
}
for _s, _dt in _BAND.items():
    VARIANTS[_s] = [("reference dt = 0.0001", 0.0001, {"substep_k": "lattice"}),
                    (f"dt = {_dt:g}, lattice-wide k", _dt, {"substep_k": "lattice"}),
                    (f"dt = {_dt:g}, per-band k", _dt, {"substep_k": "band"})]
SEEDS = {"coupled": [1, 2, 3, 4, 5, 6, 7, 8], "fig16": [1, 2, 3], "default": list(range(1, 9)),
         "fig16-band": list(range(1, 9)), "ks3": list(range(1, 9))}
RECORD_EVERY = {"coupled": 1.0, "fig16": 1.0, "default": 1.0, "fig16-band": 1.0, "ks3": 1.0}
DEPTHS = (0.9, 0.5, 0.1)
EDGES = np.logspace(-12, 0, 12 * 8 + 1)


def pair_c(s, scene):
    """The largest c = r dt of each pair of rows (lo, lo + 1), both half-steps (calibrated,
    row means, simple shear): the engine's expression."""
    nz, nx = s.shape
    k = scene["segregation"]["k_s"] * nz * scene["time"]["dt"]
    m = s.mean(axis=1)
    pm = 0.5 * (m[:-1] + m[1:])
    lo, hi = s[:-1], s[1:]
    c = k * (np.maximum(lo / pm[:, None] - 1, 0) + np.maximum(1 - hi / pm[:, None], 0))
    c[~(lo > hi)] = 0
    return c.max(axis=1)


def one_run(study, dt, seg, seed):
    sc = json.loads(json.dumps(BASE[study]))
    sc["time"]["dt"] = dt
    sc["lattice"]["seed"] = seed
    sc["segregation"].update(seg)
    c_max = sc["segregation"].get("c_max", 0.2)
    sim = grainca.Simulation(sc, threads=1)
    rec = {"t": [], "row_mean": [], "substeps": [], "steps": [], "cpu": [], "band_work": [], "kmax": []}
    end, every = sc["time"]["end"], RECORD_EVERY[study]
    cpu = 0.0
    for n in range(1, int(round(end / every)) + 1):
        t0 = time.process_time()
        try:
            sim.run(until=n * every)
        except ValueError as e:
            rec["refused"] = str(e)
            break
        cpu += time.process_time() - t0
        c = pair_c(np.asarray(sim.lattice), sim.scene)
        k_pair = np.where(c > c_max, np.ceil(c / c_max), 1.0)
        # Work of a per-band k (each pair of rows its own k) against one k for the lattice.
        rec["band_work"].append(float(k_pair.mean() / k_pair.max()))
        rec["kmax"].append(float(k_pair.max()))
        rec["t"].append(sim.time)
        rec["row_mean"].append(sim.row_mean().tolist())
        rec["substeps"].append(sim.segregation_substeps)
        # the pair-row sub-steps taken: (N_z - 1) K per step, less those per band skipped
        rec.setdefault("pair_substeps", []).append(
            (sim.scene["lattice"]["nz"] - 1) * sim.segregation_substeps - sim.counters["segregation_pair_substeps_skipped"])
        rec["steps"].append(sim.steps)
        rec["cpu"].append(cpu)
    s = np.asarray(sim.lattice)
    nz = s.shape[0]
    rec["grading"] = {str(d): (np.searchsorted(np.sort(s[min(nz - 1, int(d * nz))]), EDGES, side="right")
                               / s.shape[1]).tolist() for d in DEPTHS}
    return rec


def command(study):
    return provenance.command("python tools/substeps_study.py", [study])


def run_study(study, only=None, seeds=None):
    """Runs every variant and seed not yet in the study's JSON, saving after each run. Runs
    of another engine (version or commit) are not kept: the file holds one engine's runs.
    Seed by seed, every variant in turn, so that the variants' CPU times are interleaved (A/B)."""
    path = OUT / f"substeps_{study}.json"
    data = provenance.earlier_results(str(path), "resuming", command(study), discard=True)
    if path.exists() and not data:
        print(f"{path.name}: made by another engine: starting afresh", flush=True)
    rec = provenance.record(command(study))
    for seed, (label, dt, seg) in [(s, v) for s in (seeds or SEEDS[study]) for v in VARIANTS[study]]:
        key = f"{label} | seed {seed}"
        if (only and only not in label) or key in data:
            continue
        t0 = time.time()
        data[key] = {"label": label, "dt": dt, "seg": seg, "seed": seed, **one_run(study, dt, seg, seed)}
        r = data[key]
        print(f"{key}: cpu {r['cpu'][-1] if r['cpu'] else 0:.1f} s, wall {time.time() - t0:.1f} s, "
              f"steps {r['steps'][-1] if r['steps'] else 0}, substeps {r['substeps'][-1] if r['substeps'] else 0}"
              + (f", REFUSED {r['refused']}" if "refused" in r else ""), flush=True)
        provenance.write_json(str(path), data, rec, indent=None)
    return data


def l1_rel(a, b):
    return float(np.mean(np.abs(np.asarray(a) - np.asarray(b))) / np.mean(np.abs(np.asarray(b))))


def ks(a, b):
    return float(np.max(np.abs(np.asarray(a) - np.asarray(b))))


def finished_runs(study):
    """A study's JSON, its variants' labels (the reference first) and each label's finished
    runs (one per seed; a refused run is left out)."""
    data = json.loads((OUT / f"substeps_{study}.json").read_text())
    labels = [v[0] for v in VARIANTS[study]]
    runs = {lab: [r for k, r in data.items() if k != "provenance" and r["label"] == lab and "refused" not in r]
            for lab in labels}
    return data, labels, runs


def summary(study):
    data, labels, runs = finished_runs(study)
    ref = runs[labels[0]]
    if len(ref) < 2:
        print("reference needs two seeds")
        return
    # Seed spread of single runs: mean pairwise distance between the reference's seeds.
    def pairwise(rs, f):
        return [f(a, b) for i, a in enumerate(rs) for b in rs[i + 1:]]
    times = ref[0]["t"]
    rows = []
    pair_work = {}
    for lab in labels:
        rs = runs[lab]
        if not rs:
            print(f"{lab}: no finished run ({[r.get('refused') for k, r in data.items() if k != 'provenance' and r['label'] == lab]})")
            continue
        # Row-mean profile: the seed-mean of this variant against the reference's seed-mean,
        # at each record time, averaged over the times; the single-run spread for scale.
        d_prof, s_prof = [], []
        for k in range(len(times)):
            mean_v = np.mean([r["row_mean"][k] for r in rs], axis=0)
            mean_r = np.mean([r["row_mean"][k] for r in ref], axis=0)
            d_prof.append(l1_rel(mean_v, mean_r))
            s_prof.append(np.mean(pairwise(ref, lambda a, b: l1_rel(a["row_mean"][k], b["row_mean"][k]))))
        d_end = d_prof[-1]
        s_end = s_prof[-1]
        g = {d: ks(np.mean([r["grading"][d] for r in rs], axis=0), np.mean([r["grading"][d] for r in ref], axis=0))
             for d in map(str, DEPTHS)}
        gs = {d: float(np.mean(pairwise(ref, lambda a, b: ks(a["grading"][d], b["grading"][d])))) for d in map(str, DEPTHS)}
        cpu = np.mean([r["cpu"][-1] for r in rs])
        sub = np.mean([r["substeps"][-1] / r["steps"][-1] for r in rs])
        band = np.mean([np.mean(r["band_work"]) for r in rs])
        nz1 = len(rs[0]["row_mean"][-1]) - 1
        # pair-row sub-steps per step and pair-row: the segregation work actually done
        pair_k = np.mean([r["pair_substeps"][-1] / r["steps"][-1] / nz1 for r in rs]) if "pair_substeps" in rs[0] else sub
        rows.append((lab, len(rs), np.mean(d_prof), np.mean(s_prof), d_end, s_end, g, gs, cpu, sub, band,
                     np.mean([r["steps"][-1] for r in rs])))
        pair_work[lab] = pair_k
    cpu_ref = rows[0][8]
    n_ref = len(ref)
    print(f"study {study}: {n_ref} reference seeds. Distances between this run's seed mean and the reference's; "
          "'noise' = the distance two seed means of these sizes have by chance alone: the mean distance between two "
          "single reference runs times sqrt((1/n + 1/n_ref) / 2)")
    print("| run | seeds | row-mean L1 (mean over records) | noise | at the end | noise | grading KS at z = 0.9 / 0.5 / 0.1 |"
          " noise | CPU s | CPU / reference | seg sub-steps per step (largest k) | pair-row sub-steps per step and pair |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|")
    for lab, n, dp, sp, de, se, g, gs, cpu, sub, band, steps in rows:
        f = math.sqrt((1 / n + 1 / n_ref) / 2)
        print(f"| {lab} | {n} | {dp:.4f} | {sp * f:.4f} | {de:.4f} | {se * f:.4f} | "
              f"{' / '.join(f'{g[d]:.3f}' for d in map(str, DEPTHS))} | {' / '.join(f'{gs[d] * f:.3f}' for d in map(str, DEPTHS))} | "
              f"{cpu:.1f} | {cpu / cpu_ref:.3f} | {sub:.2f} | {pair_work[lab]:.2f} |")
    if len(rows) == 3 and study in _BAND:  # the per-band studies: per-band against lattice-wide, same seeds
        lat, band_row = rows[1], rows[2]
        ratios = [b["cpu"][-1] / a["cpu"][-1] for a in runs[labels[1]] for b in runs[labels[2]] if a["seed"] == b["seed"]]
        print(f"\nper-band / lattice-wide CPU, seed by seed: mean {np.mean(ratios):.3f} (range {min(ratios):.3f}-"
              f"{max(ratios):.3f}, {len(ratios)} seeds); per-band / reference {band_row[8] / cpu_ref:.3f}, "
              f"lattice-wide / reference {lat[8] / cpu_ref:.3f}")
    print()
    # The fits below model one lattice-wide k: not of the per-band studies, nor of a study
    # whose runs take the default (per-band) k.
    if study in _BAND or not all(v[2].get("substep_k") == "lattice" for v in VARIANTS[study][1:]):
        return
    # CPU = a steps + b sub-steps, least squares over the runs at the study's dt (not the reference)
    pts = [(r["steps"][-1], r["substeps"][-1], r["cpu"][-1]) for lab in labels[1:] for r in runs[lab]]
    A = np.array([[p[0], p[1]] for p in pts], float)
    # steps and sub-steps must vary independently over the runs for the two costs to be told apart
    if len(pts) >= 3 and np.linalg.matrix_rank(A / A.max(axis=0), tol=1e-3) == 2:
        (a, b), *_ = np.linalg.lstsq(A, np.array([p[2] for p in pts]), rcond=None)
        print(f"cost fit over {len(pts)} runs: CPU = {a * 1e3:.3f} ms per step + {b * 1e3:.3f} ms per segregation sub-step")
        for lab, n, dp, sp, de, se, g, gs, cpu, sub, band, steps in rows[1:]:
            print(f"{lab}: a per-band k would cost about {a * steps + b * band * sub * steps:.1f} CPU s "
                  f"(its segregation work {band:.2f} of the lattice-wide k's) against {cpu:.1f} s measured")
    print()
    for lab, n, dp, sp, de, se, g, gs, cpu, sub, band, steps in rows[1:]:
        # An adaptive global dt takes as many full steps as the sub-stepped run takes
        # segregation sub-steps; its cost at the reference's CPU per full step (estimate).
        per_step_ref = cpu_ref / rows[0][11]
        print(f"{lab}: per-band k would do {band:.2f} of the lattice-wide k's segregation work (mean over records); "
              f"adaptive global dt: about {sub * steps * per_step_ref:.0f} CPU s (estimate: {sub * steps:.0f} full steps "
              f"at the reference's {per_step_ref * 1e3:.2f} ms per step) against {cpu:.0f} s measured")


def plot(study):
    """docs/accuracy/substeps_STUDY.png: the row-mean profile at the end and the gradings at
    three depths, seed mean of each variant against the reference's seed mean +- sd."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    _, labels, runs = finished_runs(study)
    fig, axes = plt.subplots(1, 1 + len(DEPTHS), figsize=(4.2 * (1 + len(DEPTHS)), 3.8))
    nz = len(runs[labels[0]][0]["row_mean"][-1])
    z = (np.arange(nz) + 0.5) / nz
    for k, lab in enumerate(labels):
        rs = runs[lab]
        if not rs:
            continue
        prof = np.array([r["row_mean"][-1] for r in rs])
        kw = dict(color="black", lw=2) if k == 0 else dict(lw=1)
        axes[0].semilogx(prof.mean(axis=0), z, label=f"{lab} ({len(rs)} seeds)", **kw)
        if k == 0:
            axes[0].fill_betweenx(z, prof.mean(axis=0) - prof.std(axis=0, ddof=1),
                                  prof.mean(axis=0) + prof.std(axis=0, ddof=1), color="0.8")
        for a, d in zip(axes[1:], map(str, DEPTHS)):
            g = np.array([r["grading"][d] for r in rs])
            a.semilogx(EDGES, g.mean(axis=0), **kw)
            if k == 0:
                a.fill_between(EDGES, g.mean(axis=0) - g.std(axis=0, ddof=1), g.mean(axis=0) + g.std(axis=0, ddof=1),
                               color="0.8")
            a.set_title(f"grading at z = {d}, t = {rs[0]['t'][-1]:g}", fontsize=9)
            a.set_xlabel("s", fontsize=8)
            a.set_ylabel("F(s)", fontsize=8)
            a.set_xlim(1e-6, 1)
    axes[0].set_xlabel("row mean s", fontsize=8)
    axes[0].set_ylabel("z", fontsize=8)
    axes[0].set_title(f"row means at t = {runs[labels[0]][0]['t'][-1]:g} (grey: reference +- 1 sd over seeds)",
                      fontsize=9)
    axes[0].legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(OUT / f"substeps_{study}.png", dpi=100)
    plt.close(fig)
    data, _, _ = finished_runs(study)
    provenance.stamp_png(str(OUT / f"substeps_{study}.png"), data["provenance"],
                         data=f"docs/accuracy/substeps_{study}.json")


def write_section(study):
    """docs/accuracy.md's generated section of the study: the summary's tables and cost fit."""
    import contextlib
    import io

    text = io.StringIO()
    with contextlib.redirect_stdout(text):
        summary(study)
    # Markdown: the tables as they are, each line of prose an item of a list, a blank line
    # between the two kinds (a table must not run on from a paragraph).
    out, last = [], None
    for line in text.getvalue().splitlines():
        kind = "table" if line.startswith("|") else "prose" if line.strip() else None
        if kind is None:
            continue
        if last is not None and kind != last:
            out.append("")
        out.append(line if kind == "table" else f"- {line}")
        last = kind
    data, _, _ = finished_runs(study)
    provenance.replace_section(str(ROOT / "docs" / "accuracy.md"), f"tools/substeps_study.py {study}",
                               "\n".join(out), data["provenance"])


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("study", choices=sorted(BASE) + ["all"],
                    help="a study, or all: every study run, drawn and written into docs/accuracy.md")
    ap.add_argument("--summary", action="store_true")
    ap.add_argument("--plot", action="store_true", help="draw docs/accuracy/substeps_STUDY.png from the JSON")
    ap.add_argument("--only", help="run only the variants whose label contains this")
    ap.add_argument("--seeds", help="run only these seeds (comma-separated)")
    a = ap.parse_args(argv)
    studies = sorted(BASE) if a.study == "all" else [a.study]
    for study in studies:
        if a.plot:
            plot(study)
        elif a.summary:
            summary(study)
        else:
            run_study(study, a.only, [int(s) for s in a.seeds.split(",")] if a.seeds else None)
            if not (a.only or a.seeds):
                plot(study)
                write_section(study)
    return 0


if __name__ == "__main__":
    sys.exit(main())
