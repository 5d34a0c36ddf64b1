#!/usr/bin/env python3
"""Convergence, cost and stability of the CA and the finite-volume schemes (docs/accuracy.md).

    python tools/accuracy.py --all [--quick] [--threads N]    # the whole study (what the docs show)
    python tools/accuracy.py [--quick] [--threads N]          # the bidisperse problems and stability map only

For each reference problem it measures the L1 error of the row-mean size
sbar(z, t) against the reference, averaged over the cells of each row, and the
wall time of the solve (time.perf_counter around the solve only), as the CA's
N_x, N_z and dt vary and as each finite-volume scheme's grid varies. Then it
maps where each method stays bounded and within 1 % of the reference. It writes
docs/accuracy/*.png and the results, in one place: python/grainca/data/accuracy.json,
the package data grainca.advise reads (full runs only; a quick run writes
docs/accuracy/results_quick.json, never shipped), rewrites the generated section of
docs/accuracy.md and prints a table.

Reference problems (sizes 0.5 / 1, k_s = 1, simple shear, t in TIMES):
  segregation         phi0 = 0.5 homogeneous start, no diffusion; exact shock solution
  segregation-mixing  the same with D = 0.01; MUSCL at N_REF cells
  mixing              layered start (smalls below z = 0.5), D = 0.01; Fourier series
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import sys
import time

import numpy as np

import grainca
from grainca import continuum as C
from grainca import provenance

ROOT = os.path.abspath(os.path.join(os.path.dirname(__file__), ".."))
OUT = os.path.join(ROOT, "docs", "accuracy")
# The one copy of the study's results: package data, so advise has it after pip install.
RESULTS = os.path.join(ROOT, "python", "grainca", "data", "accuracy.json")
QUICK_RESULTS = os.path.join(OUT, "results_quick.json")

S_SMALL, S_LARGE, PHI0, K_S, D_MIX = 0.5, 1.0, 0.5, 1.0, 0.01
TIMES = (0.5, 1.0, 2.0)
PROBLEMS = {
    "segregation": {"k_s": K_S, "D": 0.0, "initial": "bidisperse"},
    "segregation-mixing": {"k_s": K_S, "D": D_MIX, "initial": "bidisperse"},
    "mixing": {"k_s": 0.0, "D": D_MIX, "initial": "layered"},
}
SCHEMES = ("godunov", "lax-wendroff", "muscl")
SUB = 256                     # quadrature points per row for the exact cell averages

# CA N_z are even so that round(phi0 N_z) = phi0 N_z: an odd N_z changes the mass.
# Sweeps. Full: < 30 min on two shared cores (measured ~10 min); quick: < 2 min.
FULL = dict(
    seeds=(1, 2, 3, 4), n_ref=1600,
    ca_nz=(20, 50, 100, 200, 400), ca_nx=(10, 30, 100, 300, 1000, 3000), ca_max_cells=600_000,
    ca_c=(0.025, 0.05, 0.1, 0.2, 0.5, 1.0, 2.0), ca_c_grid=(100, 1000),
    fv_n=(25, 50, 100, 200, 400, 800),
    map_cfl=(0.2, 0.4, 0.5, 0.6, 0.8, 1.0, 1.2, 1.6), map_n=(25, 50, 100, 200, 400),
    map_dn=(0.1, 0.25, 0.4, 0.5, 0.6, 1.0),
    map_c=(0.05, 0.1, 0.2, 0.5, 1.0, 1.5, 2.0, 3.0), map_lam=(0.05, 0.1, 0.3, 1.0, 3.0, 10.0),
    map_nz=(20, 50, 100, 200), map_nx=(3, 10, 30, 100, 300, 1000), map_seeds=(1, 2),
)
QUICK = dict(
    seeds=(1, 2), n_ref=400,
    ca_nz=(20, 50, 100), ca_nx=(10, 100, 1000), ca_max_cells=100_000,
    ca_c=(0.05, 0.1, 0.5, 2.0), ca_c_grid=(50, 300),
    fv_n=(25, 50, 100, 200),
    map_cfl=(0.5, 1.0, 1.2), map_n=(50, 100), map_dn=(0.25, 0.6),
    map_c=(0.1, 1.0, 3.0), map_lam=(0.1, 1.0, 10.0),
    map_nz=(20, 50), map_nx=(10, 100), map_seeds=(1,),
)


def sbar_of_phi(phi):
    return phi * S_SMALL + (1.0 - phi) * S_LARGE


# --------------------------------------------------------------------------- #
# References: cell averages of sbar over each row [z_i - dz/2, z_i + dz/2]
# --------------------------------------------------------------------------- #

def _cell_average(fun, nz):
    q = (np.arange(nz * SUB) + 0.5) / (nz * SUB)
    return fun(q).reshape(nz, SUB).mean(axis=1)


_FV_REF = {}


def reference(problem, t, nz, n_ref):
    """Row averages of the reference sbar(z, t) on nz rows."""
    if problem == "segregation":
        # piecewise constant: place the two shocks exactly instead of sampling
        sh = C.bidisperse_shocks(t, PHI0, S_SMALL, S_LARGE, K_S)
        edges = np.arange(nz + 1) / nz
        below = np.clip(sh.z_lower - edges[:-1], 0, 1.0 / nz) * nz       # fraction of the row with phi = 1
        above = np.clip(edges[1:] - sh.z_upper, 0, 1.0 / nz) * nz        # fraction with phi = 0
        phi = below + PHI0 * np.clip(1.0 - below - above, 0, 1)
        if t >= sh.t_meet:
            phi = np.clip(sh.z_final - edges[:-1], 0, 1.0 / nz) * nz
        return sbar_of_phi(phi)
    if problem == "mixing":
        return sbar_of_phi(_cell_average(lambda q: C.mixing_exact(q, t, PHI0, D_MIX), nz))
    key = (round(t, 12), n_ref)
    if key not in _FV_REF:
        _FV_REF[key] = C.finite_volume("muscl", n_ref, t, PHI0, D=D_MIX, s_small=S_SMALL,
                                       s_large=S_LARGE, k_s=K_S)[1]
    fine = _FV_REF[key]
    if n_ref % nz:
        raise ValueError(f"N_z={nz} must divide N_REF={n_ref}")
    return sbar_of_phi(fine.reshape(nz, n_ref // nz).mean(axis=1))


def l1(a, b):
    return float(np.mean(np.abs(np.asarray(a) - np.asarray(b))))


def reference_norm(problem, n_ref):
    """Integral of sbar: errors divided by it are the relative L1 errors advise uses."""
    return float(np.mean([np.mean(reference(problem, t, 100, n_ref)) for t in TIMES]))


# --------------------------------------------------------------------------- #
# The CA
# --------------------------------------------------------------------------- #

def ca_dt(problem, nz, c):
    """dt for which the largest pair probability parameter is about c.

    Segregation: the largest drive of a pair of these sizes is about 1, so c = k_s dt/dz.
    Mixing: lam = D dt/dz^2. With both, the smaller dt.
    """
    p = PROBLEMS[problem]
    dz = 1.0 / nz
    limits = []
    if p["k_s"]:
        limits.append(c * dz / p["k_s"])
    if p["D"]:
        limits.append(c * dz * dz / p["D"])
    return min(limits)


def whole_end(dt):
    """The first whole step at or after the last of TIMES: a scene's time.end must be a
    whole number of steps; the runs stop at their own times (run(until=t)), so this end
    changes nothing they compute."""
    return math.ceil(max(TIMES) / dt - 1e-9) * dt


def ca_scene(problem, nz, nx, dt, seed, conversion="calibrated", substeps="auto"):
    p = PROBLEMS[problem]
    sc = {"lattice": {"nz": nz, "nx": nx, "seed": seed}, "time": {"dt": dt, "end": whole_end(dt)},
          "initial": {"kind": p["initial"], "small": S_SMALL, "large": S_LARGE, "fraction_small": PHI0},
          "rates": {"conversion": conversion}}
    if p["k_s"]:
        # The draw layout and bits are the defaults (segregation.draws = "auto",
        # rates.draw_bits = 16): the study measures the engine users run, whose advice
        # (grainca.advise) it feeds.
        sc["segregation"] = {"k_s": p["k_s"], "mean": "row", "substeps": substeps}
    if p["D"]:
        sc["mixing"] = {"D": p["D"]}
    return sc


def ca_run(problem, nz, nx, dt, seed, n_ref, threads, times=TIMES, conversion="calibrated", substeps="auto"):
    """Errors at each time and the wall time of the whole solve; None if the engine refuses."""
    try:
        sim = grainca.Simulation(ca_scene(problem, nz, nx, dt, seed, conversion, substeps), threads=threads)
        errors, wall = [], 0.0
        for t in times:
            t0 = time.perf_counter()
            sim.run(until=t)
            wall += time.perf_counter() - t0
            errors.append(l1(sim.row_mean(), reference(problem, sim.time, nz, n_ref)))
    except ValueError as e:
        return {"refused": str(e)}
    return {"errors": errors, "wall": wall, "steps": sim.steps, "cell_updates": sim.steps * nz * nx,
            "substeps": sim.segregation_substeps}


def summarise(runs):
    """Mean over seeds of the time-averaged error, its seed spread, mean wall time."""
    e = np.array([np.mean(r["errors"]) for r in runs])
    per_t = np.array([r["errors"] for r in runs])
    return {"error": float(e.mean()), "error_sd": float(e.std(ddof=1)) if e.size > 1 else 0.0,
            "error_t": per_t.mean(axis=0).tolist(), "error_t_sd": (per_t.std(axis=0, ddof=1).tolist()
                                                                   if e.size > 1 else [0.0] * len(TIMES)),
            "wall": float(np.mean([r["wall"] for r in runs])),
            "cell_updates": int(runs[0]["cell_updates"]), "steps": int(runs[0]["steps"]),
            "seeds": len(runs)}


def ca_point(problem, nz, nx, c, cfg, threads, seeds=None, conversion="calibrated"):
    dt = ca_dt(problem, nz, c)
    runs = [ca_run(problem, nz, nx, dt, s, cfg["n_ref"], threads, conversion=conversion)
            for s in (seeds or cfg["seeds"])]
    if any("refused" in r for r in runs):
        return {"method": "ca", "nz": nz, "nx": nx, "c": c, "dt": dt, "conversion": conversion,
                "refused": next(r["refused"] for r in runs if "refused" in r)}
    return {"method": "ca", "nz": nz, "nx": nx, "c": c, "dt": dt, "conversion": conversion, **summarise(runs)}


# --------------------------------------------------------------------------- #
# Finite volumes
# --------------------------------------------------------------------------- #

def fv_solve(problem, scheme, n, t, cfl=0.5, dn=0.25, allow_unstable=False):
    p = PROBLEMS[problem]
    return C.finite_volume(scheme, n, t, PHI0, D=p["D"], cfl=cfl, diffusion_number=dn, s_small=S_SMALL,
                           s_large=S_LARGE, k_s=p["k_s"] if p["k_s"] else 0.0,
                           initial="layered" if p["initial"] == "layered" else None,
                           allow_unstable=allow_unstable)[1]


def fv_point(problem, scheme, n, cfg, cfl=0.5):
    errors = []
    wall = 0.0
    for t in TIMES:
        t0 = time.perf_counter()
        phi = fv_solve(problem, scheme, n, t, cfl=cfl)
        w = time.perf_counter() - t0
        errors.append(l1(sbar_of_phi(phi), reference(problem, t, n, cfg["n_ref"])))
    wall = w   # the run to the last time passes the earlier ones: its cost is the cost of the history
    return {"method": scheme, "n": n, "cfl": cfl, "error": float(np.mean(errors)), "error_sd": 0.0,
            "error_t": errors, "wall": wall}


# --------------------------------------------------------------------------- #
# Orders
# --------------------------------------------------------------------------- #

def slope(x, y):
    """Least-squares order p of y ~ x^-p."""
    x, y = np.log(np.asarray(x, float)), np.log(np.asarray(y, float))
    return float(-np.polyfit(x, y, 1)[0])


def orders(results, cfg):
    out = {}
    for problem, res in results.items():
        o = {}
        for scheme in SCHEMES:
            pts = sorted((r for r in res["fv"] if r["method"] == scheme), key=lambda r: r["n"])
            fine = pts[len(pts) // 2 - 1:]   # the finer half: the asymptotic range
            o[scheme] = slope([r["n"] for r in fine], [r["error"] for r in fine])
        ca = [r for r in res["ca_grid"] if "error" in r]
        nzs = sorted({r["nz"] for r in ca})
        # noise: error against N_x at the finest N_z, over the N_x still well above the floor
        nz_top = max(nzs)
        row = sorted((r for r in ca if r["nz"] == nz_top), key=lambda r: r["nx"])
        o["ca_nx_small"] = slope([r["nx"] for r in row[:3]], [r["error"] for r in row[:3]])
        # floor: error at the largest N_x run at each N_z, against N_z
        floor = []
        for nz in nzs:
            row = sorted((r for r in ca if r["nz"] == nz), key=lambda r: r["nx"])
            floor.append((nz, row[-1]["nx"], row[-1]["error"], row[-1]["error_sd"]))
        o["ca_floor"] = floor
        o["ca_floor_nz"] = slope([f[0] for f in floor], [f[2] for f in floor])
        fl = [f for f in floor if f[0] >= 50] or floor
        o["ca_floor_nz_fine"] = slope([f[0] for f in fl], [f[2] for f in fl])
        out[problem] = o
    return out


# --------------------------------------------------------------------------- #
# Stability map
# --------------------------------------------------------------------------- #

def stability(cfg, threads, old=None):
    """The stability map. With `old` (an earlier map), only the CA maps whose engine rules
    changed with segregation sub-steps are run again (segregation, literal mixing); the FV
    maps, calibrated mixing and small N_x (c = 0.1: no step is split) are kept."""
    t_map = 1.0
    if old is not None:
        return {**old, "ca": {**old["ca"], **ca_maps(cfg, threads, t_map, ("segregation-calibrated",
                "segregation-strict", "segregation-literal", "mixing-literal"))}}
    norm = reference_norm("segregation", cfg["n_ref"])
    fv = []
    for scheme in SCHEMES:
        for cfl in cfg["map_cfl"]:
            for n in cfg["map_n"]:
                with np.errstate(all="ignore"):
                    phi = fv_solve("segregation", scheme, n, t_map, cfl=cfl, allow_unstable=True)
                finite = bool(np.all(np.isfinite(phi)))
                rec = {"scheme": scheme, "cfl": cfl, "n": n, "finite": finite}
                if finite:
                    rec["overshoot"] = float(max(phi.max() - 1.0, -phi.min(), 0.0))
                    rec["bounded"] = bool(np.max(np.abs(phi)) < 10)
                    rec["rel_error"] = l1(sbar_of_phi(phi), reference("segregation", t_map, n, cfg["n_ref"])) / norm
                fv.append(rec)
    norm_mix = reference_norm("mixing", cfg["n_ref"])
    fv_diff = []
    for dn in cfg["map_dn"]:
        for n in cfg["map_n"]:
            with np.errstate(all="ignore"):
                phi = fv_solve("mixing", "godunov", n, t_map, dn=dn, allow_unstable=True)
            finite = bool(np.all(np.isfinite(phi)))
            rec = {"scheme": "godunov", "diffusion_number": dn, "n": n, "finite": finite}
            if finite:
                rec["overshoot"] = float(max(phi.max() - 1.0, -phi.min(), 0.0))
                rec["bounded"] = bool(np.max(np.abs(phi)) < 10)
                rec["rel_error"] = l1(sbar_of_phi(phi), reference("mixing", t_map, n, cfg["n_ref"])) / norm_mix
            fv_diff.append(rec)

    ca = ca_maps(cfg, threads, t_map, ("segregation-calibrated", "segregation-strict", "segregation-literal",
                                       "mixing-calibrated", "mixing-literal"))
    small = []
    for nx in cfg["map_nx"]:
        for nz in cfg["map_nz"]:
            runs = [ca_run("segregation", nz, nx, ca_dt("segregation", nz, 0.1), s, cfg["n_ref"], threads,
                           times=(t_map,)) for s in cfg["seeds"]]
            e = np.array([r["errors"][0] for r in runs]) / norm
            small.append({"nx": nx, "nz": nz, "rel_error": float(e.mean()),
                          "rel_error_sd": float(e.std(ddof=1)) if e.size > 1 else 0.0})
    ca["small-nx"] = small
    return {"t": t_map, "fv": fv, "fv_diffusion": fv_diff, "ca": ca}



# --------------------------------------------------------------------------- #
# Polydisperse and comminution problems (grainca.continuum.solve against the CA)
# --------------------------------------------------------------------------- #

# Each is a scene; the reference is the converged continuum mean field (form="ca", fine in
# z and s) where the CA converges on it (polydisperse segregation, docs/continuum.md
# section 10), and a much larger CA run where it does not (comminution: the continuum
# forgets neighbours and keeps crushing, so only the CA can be the reference).
EXTRA = {
    "polydisperse-segregation": {"reference": "continuum", "nz0": 50,
                                 "rules": {"segregation": {"k_s": 1.0}}},
    "polydisperse-segregation-mixing": {"reference": "continuum", "nz0": 50,
                                        "rules": {"segregation": {"k_s": 1.0}, "mixing": {"D": 0.01}}},
    "comminution": {"reference": "ca", "nz0": 1,
                    "rules": {"comminution": {"k_b": 1.0, "beta": 0.2}}},
    "comminution-coupled": {"reference": "ca", "nz0": 40,
                            "rules": {"comminution": {"k_b": 1.0, "beta": 0.2}, "segregation": {"k_s": 1.0},
                                      "mixing": {"D": 0.005}}},
}
EXTRA_FULL = dict(
    seeds=(1, 2, 3), ref_nz=800, ref_cpd=40, max_cells=300_000,
    poly_nz=(20, 50, 100, 200), poly_nx=(10, 30, 100, 300, 1000, 3000), poly_c=(0.05, 0.2, 0.5, 1.0),
    cont_cpd=(10, 20, 40), closed_cpd=(5, 10, 20),
    closed_ref=(10**6, 0.0125, (101, 102)), closed_nx=(100, 1000, 10**4, 10**5), closed_dt=(0.2, 0.1, 0.025),
    coupled_ref=(80, 2000, 0.00025, (101, 102)), coupled_nz=(20, 40, 80), coupled_nx=(100, 300, 1000),
    coupled_dt=(0.002, 0.001, 0.00025), coupled_base_dt=0.0005, coupled_cpd=(5, 10),
)
EXTRA_QUICK = dict(
    seeds=(1, 2), ref_nz=200, ref_cpd=20, max_cells=40_000,
    poly_nz=(20, 50), poly_nx=(10, 100, 1000), poly_c=(0.5,),
    cont_cpd=(10, 20), closed_cpd=(5,),
    closed_ref=(10**5, 0.025, (101,)), closed_nx=(100, 10**4), closed_dt=(0.1,),
    coupled_ref=(40, 400, 0.0005, (101,)), coupled_nz=(20, 40), coupled_nx=(100,),
    coupled_dt=(0.001,), coupled_base_dt=0.0005, coupled_cpd=(5,),
)


def extra_scene(problem, nz, nx, dt, seed):
    sc = {"lattice": {"nz": nz, "nx": nx, "seed": seed}, "time": {"dt": dt, "end": whole_end(dt)},
          "initial": {"kind": "powerlaw", "alpha": -2.0}}
    sc.update(json.loads(json.dumps(EXTRA[problem]["rules"])))
    return sc


def _blocks(fine, nz):
    fine = np.asarray(fine)
    if fine.shape[-1] % nz:
        raise ValueError(f"N_z = {nz} must divide the reference's {fine.shape[-1]} rows")
    return fine.reshape(fine.shape[:-1] + (nz, fine.shape[-1] // nz)).mean(axis=-1)


def extra_reference(problem, cfg, threads):
    """Row means (times x rows) of the reference, and how it was made."""
    p = EXTRA[problem]
    if p["reference"] == "continuum":
        t0 = time.perf_counter()
        r = C.solve(extra_scene(problem, p["nz0"], 1000, 0.001, 1), TIMES, form="ca", nz=cfg["ref_nz"],
                    classes_per_decade=cfg["ref_cpd"])
        return r.mean_size, {"kind": "continuum form='ca'", "nz": cfg["ref_nz"], "cpd": cfg["ref_cpd"],
                             "wall": time.perf_counter() - t0}
    if problem == "comminution":
        nz, (nx, dt, seeds) = 1, cfg["closed_ref"]
    else:
        nz, nx, dt, seeds = cfg["coupled_ref"]
    runs = []
    for seed in seeds:
        sim = grainca.Simulation(extra_scene(problem, nz, nx, dt, seed), threads=threads)
        m = []
        for t in TIMES:
            if not sim.absorbing():
                sim.run(until=t)
            m.append(sim.row_mean().copy())
        runs.append(np.array(m))
    return np.mean(runs, axis=0), {"kind": "CA", "nz": nz, "nx": nx, "dt": dt, "seeds": list(seeds),
                                   "seed_l1": l1(runs[0], runs[-1]) if len(runs) > 1 else None}


def extra_ca_point(problem, nz, nx, dt, ref, cfg, threads, c=None):
    runs = []
    for seed in cfg["seeds"]:
        try:
            sim = grainca.Simulation(extra_scene(problem, nz, nx, dt, seed), threads=threads)
            errors, wall = [], 0.0
            for k, t in enumerate(TIMES):
                t0 = time.perf_counter()
                if not sim.absorbing():
                    sim.run(until=t)
                wall += time.perf_counter() - t0
                errors.append(l1(sim.row_mean(), _blocks(ref[k], nz)))
        except ValueError as e:
            return {"method": "ca", "nz": nz, "nx": nx, "dt": dt, "c": c, "refused": str(e)}
        runs.append({"errors": errors, "wall": wall, "steps": sim.steps, "cell_updates": sim.steps * nz * nx})
    return {"method": "ca", "nz": nz, "nx": nx, "dt": dt, "c": c, "conversion": "calibrated", **summarise(runs)}


def extra_continuum_point(problem, form, nz, cpd, ref, scene=None):
    sc = scene or extra_scene(problem, EXTRA[problem]["nz0"], 1000, 0.001, 1)
    t0 = time.perf_counter()
    r = C.solve(sc, TIMES, form=form, nz=nz, classes_per_decade=cpd)
    wall = time.perf_counter() - t0
    errors = [l1(r.mean_size[k], _blocks(ref[k], nz) if ref[k].size != nz else ref[k]) for k in range(len(TIMES))]
    return {"method": f"continuum-{form}", "form": form, "n": nz, "cpd": cpd, "error": float(np.mean(errors)),
            "error_sd": 0.0, "error_t": errors, "wall": wall, "classes": r.info["classes"]}


def run_extra(cfg, threads, start):
    results = {}
    for problem, p in EXTRA.items():
        ref, how = extra_reference(problem, cfg, threads)
        res = {"fv": [], "ca_grid": [], "ca_dt": [], "continuum": [], "reference": how,
               "norm": float(np.mean(ref))}
        if problem.startswith("polydisperse"):
            for nz in cfg["poly_nz"]:
                for nx in cfg["poly_nx"]:
                    if nz * nx <= cfg["max_cells"] or nx == min(cfg["poly_nx"]):
                        res["ca_grid"].append(extra_ca_point(problem, nz, nx, 0.1 / nz, ref, cfg, threads, c=0.1))
            for c in cfg["poly_c"]:
                res["ca_dt"].append(extra_ca_point(problem, 100 if 100 in cfg["poly_nz"] else cfg["poly_nz"][-1],
                                                   1000 if 100 in cfg["poly_nz"] else 100,
                                                   c / (100 if 100 in cfg["poly_nz"] else cfg["poly_nz"][-1]),
                                                   ref, cfg, threads, c=c))
            for form in C.FORMS:
                for nz in cfg["poly_nz"]:
                    for cpd in cfg["cont_cpd"]:
                        res["continuum"].append(extra_continuum_point(problem, form, nz, cpd, ref))
        elif problem == "comminution":
            for nx in cfg["closed_nx"]:
                res["ca_grid"].append(extra_ca_point(problem, 1, nx, 0.05, ref, cfg, threads))
            for dt in cfg["closed_dt"]:
                res["ca_dt"].append(extra_ca_point(problem, 1, cfg["closed_nx"][-1], dt, ref, cfg, threads))
            for form in C.FORMS:
                for cpd in cfg["closed_cpd"]:
                    res["continuum"].append(extra_continuum_point(problem, form, 1, cpd, ref))
        else:
            dt0 = cfg["coupled_base_dt"]
            for nz in cfg["coupled_nz"]:
                for nx in cfg["coupled_nx"]:
                    if nz * nx <= cfg["max_cells"]:
                        res["ca_grid"].append(extra_ca_point(problem, nz, nx, dt0, ref, cfg, threads))
            for dt in cfg["coupled_dt"]:
                res["ca_dt"].append(extra_ca_point(problem, 40, cfg["coupled_nx"][-1], dt, ref, cfg, threads))
            for form in C.FORMS:
                for nz in cfg["coupled_nz"]:
                    for cpd in cfg["coupled_cpd"]:
                        res["continuum"].append(extra_continuum_point(problem, form, nz, cpd, ref))
        results[problem] = res
        print(f"[{time.perf_counter() - start:6.0f} s] {problem} done", file=sys.stderr, flush=True)
    return results


def continuum_on_bidisperse(cfg_old):
    """solve() on the three bidisperse problems, against their own references (Pareto charts)."""
    out = {}
    for problem, p in PROBLEMS.items():
        rows = []
        sc = ca_scene(problem, 100, 1000, 0.001, 1)
        for form in C.FORMS:
            for n in (25, 50, 100, 200, 400):
                t0 = time.perf_counter()
                r = C.solve(sc, TIMES, form=form, nz=n)
                wall = time.perf_counter() - t0
                errors = [l1(r.mean_size[k], reference(problem, t, n, cfg_old["n_ref"])) for k, t in enumerate(TIMES)]
                rows.append({"method": f"continuum-{form}", "form": form, "n": n, "cpd": None,
                             "error": float(np.mean(errors)), "error_sd": 0.0, "error_t": errors, "wall": wall})
        out[problem] = rows
    return out


def extra_figures(results, label):
    """The Pareto charts of the --extra problems; returns the PNGs written."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    os.makedirs(OUT, exist_ok=True)
    written = []
    for problem in EXTRA:
        res = results[problem]
        fig, ax = plt.subplots(figsize=(6.4, 4.6))
        pts = []
        for form, colour in (("ca", "tab:purple"), ("paper", "tab:brown")):
            rows = sorted((r for r in res["continuum"] if r["form"] == form), key=lambda r: (r["n"], r["cpd"]))
            ax.loglog([max(r["wall"], 1e-5) for r in rows], [r["error"] for r in rows], "o", color=colour, ms=4,
                      label=f"continuum form='{form}' (N = {rows[0]['n']}..{rows[-1]['n']}, "
                            f"{rows[0]['cpd']:g}..{rows[-1]['cpd']:g} classes/decade)")
            pts += [(max(r["wall"], 1e-5), r["error"]) for r in rows]
        ca = [r for r in res["ca_grid"] if "error" in r]
        for nz in sorted({r["nz"] for r in ca}):
            row = sorted((r for r in ca if r["nz"] == nz), key=lambda r: r["nx"])
            ax.errorbar([r["wall"] for r in row], [r["error"] for r in row], yerr=[r["error_sd"] for r in row],
                        fmt="s:", ms=3, color="tab:red", alpha=0.35 + 0.65 * nz / max(r["nz"] for r in ca),
                        label=f"CA N_z = {nz}, N_x = {row[0]['nx']}..{row[-1]['nx']}")
        pts += [(r["wall"], r["error"]) for r in ca + [r for r in res["ca_dt"] if "error" in r]]
        front = pareto_front(pts)
        ax.loglog(*zip(*front), "k-", lw=2, alpha=0.3, label="Pareto front")
        ref = res["reference"]
        ax.set_title(f"{problem}{label}\nreference: {ref['kind']}"
                     + (f" N_z = {ref['nz']}, N_x = {ref.get('nx')}" if ref["kind"] == "CA" else f" N = {ref['nz']}"),
                     fontsize=9)
        ax.set_xlabel("wall time of the solve to t = 2 [s] (one core, shared machine)")
        ax.set_ylabel("L1 error of sbar, mean over t = 0.5, 1, 2")
        ax.legend(fontsize=6)
        fig.tight_layout()
        written.append(os.path.join(OUT, f"pareto_{problem}.png"))
        fig.savefig(written[-1], dpi=110)
        plt.close(fig)
    return written


def extra_markdown(data):
    res = data.get("results_extra")
    if not res:
        return ""
    out = ["", "Polydisperse and comminution problems (`--extra`, run "
           f"{data.get('generated_extra', '?')}): error of the cheapest run of each method within a relative "
           "error (wall time of the solve to t = 2, s); the reference is named per problem.", "",
           "| problem | reference | tolerance | continuum 'ca' | continuum 'paper' | CA |", "|---|---|---|---|---|---|"]
    for p, r in res.items():
        ref = r["reference"]
        refs = f"{ref['kind']} " + (f"{ref['nz']}x{ref['nx']}, dt={ref['dt']:g}" if ref["kind"] == "CA" else f"N={ref['nz']}")
        for tol in (0.03, 0.01, 0.003):
            cells = []
            for m in ("continuum-ca", "continuum-paper", "ca"):
                pts = [x for x in (r["continuum"] if m != "ca" else r["ca_grid"] + r["ca_dt"])
                       if "error" in x and x["method"] == m and (x["error"] + 2 * x["error_sd"]) / r["norm"] <= tol]
                if not pts:
                    cells.append("none")
                    continue
                b = min(pts, key=lambda x: x["wall"])
                lab = (f"N={b['n']}, {b['cpd']:g}/dec" if m != "ca" else f"{b['nz']}x{b['nx']}, dt={b['dt']:g}")
                cells.append(f"{lab}: {b['wall']:.3g} s")
            out.append(f"| {p} | {refs} | {tol:.1%} | " + " | ".join(cells) + " |")
    out += ["", "Smallest error each method reached (relative, mean + 2 sd for the CA):", "",
            "| problem | continuum 'ca' | continuum 'paper' | CA |", "|---|---|---|---|"]
    for p, r in res.items():
        cells = []
        for m in ("continuum-ca", "continuum-paper", "ca"):
            pts = [x for x in (r["continuum"] if m != "ca" else r["ca_grid"] + r["ca_dt"]) if "error" in x and x["method"] == m]
            b = min(pts, key=lambda x: x["error"] + 2 * x["error_sd"])
            lab = (f"N={b['n']}, {b['cpd']:g}/dec" if m != "ca" else f"{b['nz']}x{b['nx']}, dt={b['dt']:g}")
            cells.append(f"{(b['error'] + 2 * b['error_sd']) / r['norm']:.2%} ({lab}, {b['wall']:.3g} s)")
        out.append(f"| {p} | " + " | ".join(cells) + " |")
    return "\n".join(out)


def ca_maps(cfg, threads, t_map, keys):
    """The CA panels of the stability map: relative error at t_map against the requested
    c = k_s dt/dz (segregation; calibrated and literal sub-step to pair c <= c_max, the
    strict mode keeps fixed steps and is refused beyond its limit) or lam = D dt/dz^2."""
    norm = {"segregation": reference_norm("segregation", cfg["n_ref"]), "mixing": reference_norm("mixing", cfg["n_ref"])}
    how = {"segregation-calibrated": ("segregation", "map_c", "calibrated", "auto"),
           "segregation-strict": ("segregation", "map_c", "calibrated", "off"),
           "segregation-literal": ("segregation", "map_c", "literal", "auto"),
           "mixing-calibrated": ("mixing", "map_lam", "calibrated", "auto"),
           "mixing-literal": ("mixing", "map_lam", "literal", "auto")}
    out = {}
    for key in keys:
        problem, coeffs, conversion, substeps = how[key]
        recs = []
        for c in cfg[coeffs]:
            for nz in cfg["map_nz"]:
                nx = 1000
                runs = [ca_run(problem, nz, nx, ca_dt(problem, nz, c), s, cfg["n_ref"], threads, times=(t_map,),
                               conversion=conversion, substeps=substeps) for s in cfg["map_seeds"]]
                rec = {"c": c, "nz": nz, "nx": nx, "conversion": conversion, "substeps": substeps}
                bad = [r for r in runs if "refused" in r]
                if bad:
                    rec["refused"] = bad[0]["refused"]
                else:
                    rec["rel_error"] = float(np.mean([r["errors"][0] for r in runs])) / norm[problem]
                    rec["substeps_per_step"] = float(np.mean([r["substeps"] / r["steps"] for r in runs]))
                recs.append(rec)
        out[key] = recs
    return out


# --------------------------------------------------------------------------- #
# Figures
# --------------------------------------------------------------------------- #

def pareto_front(points):
    pts = sorted(points, key=lambda p: p[0])
    front, best = [], math.inf
    for w, e in pts:
        if e < best:
            front.append((w, e))
            best = e
    return front


def figures(results, stab, label):
    """The Pareto charts of the bidisperse problems, the CA's convergence and the stability
    maps; returns the PNGs written."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    os.makedirs(OUT, exist_ok=True)
    written = []
    colours = {"godunov": "tab:blue", "lax-wendroff": "tab:orange", "muscl": "tab:green", "ca": "tab:red"}
    for problem, res in results.items():
        fig, ax = plt.subplots(figsize=(6.4, 4.6))
        allpts = []
        for scheme in SCHEMES:
            pts = sorted((r for r in res["fv"] if r["method"] == scheme), key=lambda r: r["n"])
            ax.loglog([max(r["wall"], 1e-5) for r in pts], [r["error"] for r in pts], "o-", color=colours[scheme],
                      label=f"{scheme} (N = {pts[0]['n']}..{pts[-1]['n']})", ms=4)
            allpts += [(max(r["wall"], 1e-5), r["error"]) for r in pts]
        for form, colour in (("ca", "tab:purple"), ("paper", "tab:brown")):
            pts = sorted((r for r in res.get("continuum", []) if r["form"] == form), key=lambda r: r["n"])
            if pts:
                ax.loglog([max(r["wall"], 1e-5) for r in pts], [r["error"] for r in pts], "^--", color=colour, ms=4,
                          label=f"continuum.solve form='{form}' (N = {pts[0]['n']}..{pts[-1]['n']})")
                allpts += [(max(r["wall"], 1e-5), r["error"]) for r in pts]
        ca = [r for r in res["ca_grid"] + res["ca_dt"] if "error" in r]
        for nz in sorted({r["nz"] for r in ca}):
            row = sorted((r for r in res["ca_grid"] if r["nz"] == nz and "error" in r), key=lambda r: r["nx"])
            ax.errorbar([r["wall"] for r in row], [r["error"] for r in row], yerr=[r["error_sd"] for r in row],
                        fmt="s:", ms=3, color=colours["ca"], alpha=0.35 + 0.65 * nz / max(r["nz"] for r in ca),
                        label=f"CA N_z = {nz}, N_x = {row[0]['nx']}..{row[-1]['nx']}")
        allpts += [(r["wall"], r["error"]) for r in ca]
        front = pareto_front(allpts)
        ax.loglog(*zip(*front), "k-", lw=2, alpha=0.3, label="Pareto front")
        ax.set_xlabel("wall time of the solve to t = 2 [s] (one core, shared machine)")
        ax.set_ylabel("L1 error of sbar, mean over t = 0.5, 1, 2")
        ax.set_title(f"{problem}{label}")
        ax.legend(fontsize=6.5)
        fig.tight_layout()
        written.append(os.path.join(OUT, f"pareto_{problem}.png"))
        fig.savefig(written[-1], dpi=110)
        plt.close(fig)

    # convergence: CA error against N_x at each N_z, and the floor against N_z
    fig, axes = plt.subplots(1, 4, figsize=(17, 4))
    for k, problem in enumerate(results):
        ax = axes[k]
        ca = [r for r in results[problem]["ca_grid"] if "error" in r]
        for nz in sorted({r["nz"] for r in ca}):
            row = sorted((r for r in ca if r["nz"] == nz), key=lambda r: r["nx"])
            ax.errorbar([r["nx"] for r in row], [r["error"] for r in row], yerr=[r["error_sd"] for r in row],
                        fmt="o-", ms=3, label=f"N_z = {nz}")
        ax.set_xscale("log"); ax.set_yscale("log")
        ax.set_xlabel("N_x"); ax.set_ylabel("L1 error of sbar")
        ax.set_title(f"CA, {problem}{label}", fontsize=9)
        ax.legend(fontsize=7)
    ax = axes[3]
    ords = orders(results, None)
    for problem in results:
        fl = ords[problem]["ca_floor"]
        ax.errorbar([f[0] for f in fl], [f[2] for f in fl], yerr=[f[3] for f in fl], fmt="o-", ms=3,
                    label=f"{problem}: order {ords[problem]['ca_floor_nz_fine']:.2f} (N_z >= 50)")
    ax.set_xscale("log"); ax.set_yscale("log")
    nz_ticks = sorted({f[0] for o in ords.values() for f in o["ca_floor"]})
    ax.set_xticks(nz_ticks); ax.set_xticks([], minor=True)
    ax.set_xticklabels([str(n) for n in nz_ticks])
    ax.set_xlabel("N_z"); ax.set_ylabel("L1 error at the largest N_x run")
    ax.set_title(f"CA floor against N_z{label}", fontsize=9)
    ax.legend(fontsize=7)
    fig.tight_layout()
    written.append(os.path.join(OUT, "ca_convergence.png"))
    fig.savefig(written[-1], dpi=110)
    plt.close(fig)

    # stability map
    fig, axes = plt.subplots(2, 5, figsize=(20, 7.5))
    cmap = plt.get_cmap("viridis")
    norm = matplotlib.colors.LogNorm(1e-3, 1e-1)

    def panel(ax, recs, xkey, ykey, title, xlabel):
        xs = sorted({r[xkey] for r in recs}); ys = sorted({r[ykey] for r in recs})
        for r in recs:
            x, y = xs.index(r[xkey]), ys.index(r[ykey])
            if "refused" in r:
                ax.add_patch(plt.Rectangle((x - .5, y - .5), 1, 1, color="0.85"))
                ax.text(x, y, "refused", ha="center", va="center", fontsize=6)
                continue
            if not r.get("finite", True) or not r.get("bounded", True):
                ax.add_patch(plt.Rectangle((x - .5, y - .5), 1, 1, color="black"))
                ax.text(x, y, "blew up", ha="center", va="center", fontsize=6, color="white")
                continue
            e = r["rel_error"]
            ax.add_patch(plt.Rectangle((x - .5, y - .5), 1, 1, color=cmap(norm(np.clip(e, 1e-3, 1e-1)))))
            txt = f"{100 * e:.1f}%"
            if r.get("overshoot", 0) > 1e-3:
                txt += f"\nosc {r['overshoot']:.2f}"
            ax.text(x, y, txt, ha="center", va="center", fontsize=6, color="white" if e < 0.01 else "black",
                    fontweight="bold" if e <= 0.01 else "normal")
        ax.set_xlim(-.5, len(xs) - .5); ax.set_ylim(-.5, len(ys) - .5)
        ax.set_xticks(range(len(xs))); ax.set_xticklabels([f"{x:g}" for x in xs], fontsize=7)
        ax.set_yticks(range(len(ys))); ax.set_yticklabels([f"{y:g}" for y in ys], fontsize=7)
        ax.set_xlabel(xlabel, fontsize=8); ax.set_ylabel("N (FV) / N_z (CA)", fontsize=8)
        ax.set_title(title, fontsize=8)

    for k, scheme in enumerate(SCHEMES):
        panel(axes[0, k], [r for r in stab["fv"] if r["scheme"] == scheme], "cfl", "n",
              f"{scheme}, segregation t = 1 (limit {C.STABILITY_LIMITS[scheme]:g})", "CFL number")
    panel(axes[0, 3], stab["fv_diffusion"], "diffusion_number", "n", "FV diffusion, mixing t = 1 (limit 0.5)",
          "D dt/dz^2")
    axes[0, 4].axis("off")
    titles = {"segregation-calibrated": "CA segregation, calibrated (sub-steps)",
              "segregation-strict": "CA segregation, calibrated, strict fixed dt",
              "segregation-literal": "CA segregation, literal (sub-steps)"}
    keys = [k for k in ["segregation-calibrated", "segregation-strict", "segregation-literal", "mixing-calibrated",
                        "mixing-literal"] if k in stab["ca"]]
    for k, key in enumerate(keys):
        xl = "requested c = k_s dt/dz (dt = c dz / k_s)" if key.startswith("seg") else "lam = D dt/dz^2"
        panel(axes[1, k], stab["ca"][key], "c", "nz", f"{titles.get(key, 'CA ' + key)}, N_x = 1000, t = 1", xl)
    fig.suptitle("relative L1 error of sbar at t = 1 (bold: within 1 %)" + label, fontsize=10)
    fig.tight_layout()
    written.append(os.path.join(OUT, "stability.png"))
    fig.savefig(written[-1], dpi=110)
    plt.close(fig)

    fig, ax = plt.subplots(figsize=(5.5, 4))
    panel(ax, stab["ca"]["small-nx"], "nx", "nz", "CA segregation, c = 0.1, t = 1: small N_x", "N_x")
    fig.tight_layout()
    written.append(os.path.join(OUT, "stability_small_nx.png"))
    fig.savefig(written[-1], dpi=110)
    plt.close(fig)
    return written


# --------------------------------------------------------------------------- #

def table(results, ords):
    lines = []
    for problem, res in results.items():
        lines.append(f"\n== {problem}: L1 error of sbar (mean over t = {', '.join(map(str, TIMES))}), wall [s]")
        lines.append(f"{'method':>14} {'resolution':>22} {'error':>10} {'sd':>9} {'wall':>9}")
        for r in sorted(res["fv"], key=lambda r: (r["method"], r["n"])):
            lines.append(f"{r['method']:>14} {'N=%d' % r['n']:>22} {r['error']:10.5f} {'':>9} {r['wall']:9.4f}")
        for r in sorted(res["ca_grid"] + res["ca_dt"], key=lambda r: (r["nz"], r["nx"], r["c"])):
            res_s = f"Nz={r['nz']} Nx={r['nx']} c={r['c']:g}"
            if "refused" in r:
                lines.append(f"{'ca':>14} {res_s:>22} refused")
            else:
                lines.append(f"{'ca':>14} {res_s:>22} {r['error']:10.5f} {r['error_sd']:9.5f} {r['wall']:9.4f}")
        o = ords[problem]
        lines.append("orders: " + ", ".join(f"{s} {o[s]:.2f}" for s in SCHEMES)
                     + f"; CA in N_x (small N_x, N_z = max) {o['ca_nx_small']:.2f}"
                     + f"; CA floor in N_z {o['ca_floor_nz']:.2f} (N_z >= 50: {o['ca_floor_nz_fine']:.2f})")
    return "\n".join(lines)


DOC = os.path.join(ROOT, "docs", "accuracy.md")
SECTION = "tools/accuracy.py"     # the generated section's key in docs/accuracy.md (grainca.provenance)


def markdown(data):
    """The generated part of docs/accuracy.md: orders, floor and the best run of each method."""
    res, ords = data["results"], data["orders"]
    out = [f"Run: {data['generated']}, {'QUICK' if data['quick'] else 'full'} sweep, {len(data['seeds'])} seeds, "
           f"CA on {data['threads']} thread(s); {data['machine']}. Errors are L1 of sbar (sizes 0.5 / 1, "
           f"so sbar spans 0.5..1), mean over t = 0.5, 1, 2; 'rel' divides by the integral of sbar.", "",
           "| problem | Godunov | Lax-Wendroff | MUSCL | CA in N_x (3 smallest N_x, largest N_z) "
           "| CA floor in N_z (all) | CA floor in N_z (N_z >= 50) |", "|---|---|---|---|---|---|---|"]
    for p, o in ords.items():
        out.append(f"| {p} | {o['godunov']:.2f} | {o['lax-wendroff']:.2f} | {o['muscl']:.2f} | "
                   f"{o['ca_nx_small']:.2f} | {o['ca_floor_nz']:.2f} | {o['ca_floor_nz_fine']:.2f} |")
    out += ["", "CA floor (error at the largest N_x run at each N_z; mean +- sd over seeds; "
            "per time t = 0.5 / 1 / 2):", "", "| problem | N_z | N_x | error | sd | t = 0.5 | t = 1 | t = 2 |",
            "|---|---|---|---|---|---|---|---|"]
    for p, r in res.items():
        for nz, nx, e, sd in ords[p]["ca_floor"]:
            row = next(x for x in r["ca_grid"] if x["nz"] == nz and x["nx"] == nx)
            et = " | ".join(f"{v:.5f}" for v in row["error_t"])
            out.append(f"| {p} | {nz} | {nx} | {e:.5f} | {sd:.5f} | {et} |")
    out += ["", "Cheapest run of each method within a relative error (wall time of the solve to t = 2, s):", "",
            "| problem | tolerance | " + " | ".join(SCHEMES) + " | CA |", "|---|---|---|---|---|---|"]
    for p, r in res.items():
        for tol in (0.03, 0.01, 0.003, 0.001):
            cells = []
            for m in SCHEMES + ("ca",):
                pts = [x for x in (r["fv"] if m != "ca" else r["ca_grid"] + r["ca_dt"])
                       if "error" in x and (x["method"] == m) and x["error"] / r["norm"] <= tol]
                if not pts:
                    cells.append("none")
                    continue
                b = min(pts, key=lambda x: x["wall"])
                lab = f"N={b['n']}" if m != "ca" else f"{b['nz']}x{b['nx']}, c={b['c']:g}"
                cells.append(f"{lab}: {b['wall']:.3g} s")
            out.append(f"| {p} | {tol:.1%} | " + " | ".join(cells) + " |")
    return "\n".join(out) + extra_markdown(data)


def write_doc(data):
    """Rewrites the generated section of docs/accuracy.md, headed by the results' provenance."""
    provenance.replace_section(DOC, SECTION, markdown(data), data["provenance"])


def canonical_command(quick=False, threads=1):
    """The one command that regenerates the whole study (the results, charts and section)."""
    return provenance.command("python tools/accuracy.py", ["--all"] + (["--quick"] if quick else [])
                              + (["--threads", str(threads)] if threads != 1 else []))


def results_path(quick, extra_only=False):
    """Where results go: the package data for a full study, never a quick one (advise must
    never ship a quick sweep)."""
    if not quick:
        return RESULTS
    return os.path.join(OUT, "results_quick_extra.json") if extra_only else QUICK_RESULTS


def publish(data, rec, path, figures_too=True):
    """The results with their provenance, then every chart stamped with it and pointing at
    them, then (full results only) the generated section of docs/accuracy.md."""
    data["provenance"] = rec
    provenance.write_json(path, data, rec)
    if not figures_too:
        return
    label = " (QUICK run)" if data["quick"] else ""
    pngs = figures(data["results"], data["stability"], label)
    if data.get("results_extra"):
        pngs += extra_figures(data["results_extra"], " (QUICK run)" if data.get("quick_extra") else "")
    for png in pngs:
        provenance.stamp_png(png, rec, data=os.path.relpath(path, ROOT))
    if path == RESULTS:
        write_doc(data)


def load_for_merge(what):
    """The shipped results, for a partial rerun that merges into them: only if the installed
    engine made them, or the file would mix two engines' numbers under one provenance."""
    try:
        data = provenance.earlier_results(RESULTS, what, canonical_command())
    except ValueError as e:
        sys.exit(f"accuracy.py: error: {e}")
    if not data:
        sys.exit(f"accuracy.py: error: no {RESULTS} to merge {what} into; run `{canonical_command()}`")
    return data


def run_bidisperse(cfg, threads):
    """The bidisperse problems (FV and CA sweeps, orders) and the stability map: the study's data."""
    start = time.perf_counter()
    results = {}
    from grainca._progress import Bar   # a bar on a terminal, quiet in a log

    bar = Bar(len(PROBLEMS) + 1, "problem")
    for problem in PROBLEMS:
        bar.describe(problem)
        res = {"fv": [], "ca_grid": [], "ca_dt": [], "norm": reference_norm(problem, cfg["n_ref"])}
        for scheme in SCHEMES:
            for n in cfg["fv_n"]:
                if n <= cfg["n_ref"] // 2:
                    res["fv"].append(fv_point(problem, scheme, n, cfg))
        nzs = [nz for nz in cfg["ca_nz"] if not (problem != "segregation" and nz > 200)]
        for nz in nzs:
            for nx in cfg["ca_nx"]:
                if nz * nx <= cfg["ca_max_cells"] or nx == min(cfg["ca_nx"]):
                    res["ca_grid"].append(ca_point(problem, nz, nx, 0.1, cfg, threads))
        nz, nx = cfg["ca_c_grid"]
        for c in cfg["ca_c"]:
            if c != 0.1:
                res["ca_dt"].append(ca_point(problem, nz, nx, c, cfg, threads))
        results[problem] = res
        bar.to(bar.n + 1)
    ords = orders(results, cfg)
    bar.describe("stability map")
    stab = stability(cfg, threads)
    bar.to(bar.n + 1)
    bar.close()
    quick = cfg is QUICK
    print(f"[{time.perf_counter() - start:6.0f} s] bidisperse problems and stability map done", file=sys.stderr,
          flush=True)
    return {"quick": quick, "generated": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()),
            "machine": f"{platform.machine()}, {os.cpu_count()} cores shared with other jobs; "
                       f"load average at start {os.getloadavg()[0]:.1f}",
            "threads": threads,
            "problems": {k: {**v, "phi0": PHI0, "s_small": S_SMALL, "s_large": S_LARGE, "times": TIMES}
                         for k, v in PROBLEMS.items()},
            "n_ref": cfg["n_ref"], "seeds": list(cfg["seeds"]),
            "results": results, "orders": ords, "stability": stab}


def add_extra(data, quick, threads):
    """The polydisperse and comminution problems, and continuum.solve on the bidisperse ones,
    merged into ``data``."""
    start = time.perf_counter()
    for problem, rows in continuum_on_bidisperse(QUICK if data["quick"] else FULL).items():
        data["results"][problem]["continuum"] = rows
    data["results_extra"] = run_extra(EXTRA_QUICK if quick else EXTRA_FULL, threads, start)
    data["generated_extra"] = (time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime())
                               + (" QUICK" if quick else "") + f", load average {os.getloadavg()[0]:.1f}")
    data["quick_extra"] = bool(quick)
    return data


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--all", action="store_true",
                    help="the whole study in one run: the bidisperse problems and the stability map, then the "
                         "--extra problems; what the shipped results, the charts and docs/accuracy.md are made by")
    ap.add_argument("--quick", action="store_true", help="a small sweep (< 2 min), for checking the tool")
    ap.add_argument("--threads", type=int, default=1, help="CA threads (default 1: one-core wall times)")
    ap.add_argument("--from-results", action="store_true",
                    help="redraw the figures and docs/accuracy.md from the results (python/grainca/data/accuracy.json), no runs")
    ap.add_argument("--extra", action="store_true",
                    help="only the polydisperse and comminution problems and solve() on the bidisperse ones, "
                         "merged into the existing results (the bidisperse CA runs are kept as they are; "
                         "only if the installed engine made them)")
    ap.add_argument("--extra-continuum", default=None, metavar="PROBLEMS",
                    help="re-measure only continuum.solve on these --extra problems (comma-separated), "
                         "recomputing their reference, and replace those points in the results")
    ap.add_argument("--stability-only", action="store_true",
                    help="run again only the CA panels of the stability map that segregation sub-steps changed, "
                         "keep the rest of the results, redraw")
    args = ap.parse_args(argv)
    start = time.perf_counter()
    # What regenerates the results, whichever part of the study this run redoes.
    rec = provenance.record(canonical_command(args.quick, args.threads))
    if args.from_results:
        with open(RESULTS) as f:
            data = json.load(f)
        if "provenance" not in data:
            sys.exit(f"accuracy.py: error: {os.path.relpath(RESULTS, ROOT)} records no provenance (an older "
                     f"grainca's): run the whole study: {canonical_command()}")
        publish(data, data["provenance"], RESULTS)   # redrawn: the record of the engine that made the numbers
        print(table(data["results"], data["orders"]))
        return
    if args.extra_continuum:
        data = load_for_merge("--extra-continuum")
        cfg = EXTRA_FULL
        for problem in args.extra_continuum.split(","):
            ref, _ = extra_reference(problem, cfg, args.threads)
            res = data["results_extra"][problem]
            rows = []
            for form in C.FORMS:
                if problem.startswith("polydisperse"):
                    rows += [extra_continuum_point(problem, form, nz, cpd, ref) for nz in cfg["poly_nz"]
                             for cpd in cfg["cont_cpd"]]
                elif problem == "comminution":
                    rows += [extra_continuum_point(problem, form, 1, cpd, ref) for cpd in cfg["closed_cpd"]]
                else:
                    rows += [extra_continuum_point(problem, form, nz, cpd, ref) for nz in cfg["coupled_nz"]
                             for cpd in cfg["coupled_cpd"]]
            res["continuum"] = rows
            res["continuum_remeasured"] = time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime())
            print(f"[{time.perf_counter() - start:6.0f} s] {problem}: continuum re-measured", file=sys.stderr)
        publish(data, rec, RESULTS)
        print(extra_markdown(data))
        return
    if args.extra:
        data = load_for_merge("--extra")
        add_extra(data, args.quick, args.threads)
        publish(data, rec, results_path(args.quick, extra_only=True), figures_too=not args.quick)
        if args.quick:
            extra_figures(data["results_extra"], " (QUICK run)")
        print(extra_markdown(data))
        print(f"total {time.perf_counter() - start:.0f} s")
        return
    if args.stability_only:
        data = load_for_merge("--stability-only")
        cfg = QUICK if args.quick else FULL
        data["stability"] = stability(cfg, args.threads, old=data["stability"])
        data["stability_generated"] = (f"{time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}, "
                                       f"{'QUICK' if args.quick else 'full'}, load average at start {os.getloadavg()[0]:.1f}")
        print(f"[{time.perf_counter() - start:6.0f} s] stability map done", file=sys.stderr, flush=True)
        if not args.quick:
            publish(data, rec, RESULTS)
        else:
            figures(data["results"], data["stability"], " (QUICK run)")
        return
    data = run_bidisperse(QUICK if args.quick else FULL, args.threads)
    if args.all:
        add_extra(data, args.quick, args.threads)
    path = results_path(args.quick)
    publish(data, rec, path)
    print(table(data["results"], data["orders"]))
    if args.all:
        print(extra_markdown(data))
    print(f"\ntotal {time.perf_counter() - start:.0f} s; wrote {OUT}/*.png and {path}")


if __name__ == "__main__":
    main()
