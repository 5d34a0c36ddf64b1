#!/usr/bin/env python3
"""grainca's performance, measured against its limits and against NumPy, in one run.

    python benchmarks/run.py [--quick] [--reps 5] [--out benchmarks/results.json]

Measures, on this machine and in this run: memory bandwidth and the Philox rate
(limits.cpp, compiled here), grainca's cell-updates per second for each rule and a
full step on 100 x 10^4, 1000 x 10^4 and 1 x 10^6 lattices with 1 and all threads,
the same for the NumPy implementation in numpy_rules.py (dense and event drawing),
the small-probability full step, closed comminution to the absorbing state, cycles of
crushing, and the cost per cell from 10^4 to 10^8 cells. Prints Markdown tables
(each figure as a ratio to the memory bound, the RNG bound and NumPy; medians of
repetitions with their spread) and writes every number to JSON. docs/performance.md
explains each column. Nothing here asserts on time: targets are reported, not enforced.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import shutil
import statistics
import subprocess
import sys
import tempfile
import time

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
REPO = os.path.dirname(HERE)
sys.path.insert(0, HERE)

from numpy_rules import NumpySimulation  # noqa: E402

try:
    import grainca
    from grainca import provenance
except ImportError as e:  # pragma: no cover
    sys.exit(f"run.py: grainca is not importable ({e}); install it first (docs/performance.md)")

RULES = {
    "comminution": {"comminution": {"k_b": 1.0, "beta": 0.2}},
    "segregation": {"segregation": {"k_s": 1.0}},
    "mixing": {"mixing": {"D": 0.01}},
}
WORKLOADS = ["comminution", "segregation", "mixing", "full"]


def log(msg: str) -> None:
    print(f"[{time.strftime('%H:%M:%S')}] {msg}", file=sys.stderr, flush=True)


# -- accounting: bytes and draws per cell-update ------------------------------------

def pair_fraction(nz: int):
    """Fraction of cells in a pair in half-steps 0 and 1 (brick wall)."""
    return [2 * ((nz - h) // 2) / nz for h in (0, 1)]


def bytes_as_built(workload: str, nz: int) -> float:
    """Lattice and mask bytes read + written per cell per step by the engine's passes
    (cpp/include/grainca as of the fused kernels: one pass per half-step), counting every
    lattice line a pass may write as written (an upper bound when events are sparse).
    docs/performance.md derives each figure; update both when a kernel's passes change."""
    f = pair_fraction(nz)
    # alone (closed): mark (read s 8, write mask 1) | apply (read mask 1; breaks are few).
    # In the full step (open) every row's p < 1/32 here, so eligibility is judged at the
    # candidates only: no pass at all (the few candidates' lines are not counted).
    comm = (8 + 1) + 1
    # once a step: row sums, largest and smallest (read s 8); per half-step one fused pass
    # over the pairs drawn a word per pair: read + write both cells (16 f_h), counted for
    # every pair (an upper bound: pairs drawn by events touch only their candidates' lines)
    seg = 8 + sum(fh * 16 for fh in f)
    mix = sum(fh * 16 for fh in f)  # draw and swap in one pass, read + write s
    return {"comminution": comm, "segregation": seg, "mixing": mix, "full": seg + mix}[workload]


FLOOR_BYTES = 16.0  # read every cell once and write it once per step: no kernel that moves cells does less


def draws_per_cell(workload: str, nz: int) -> float:
    """Philox words per cell per step when every decision draws (one per cell for
    comminution; half a word per pair per half-step for segregation and mixing, whose
    decisions read 16-bit halves with rates.draw_bits = 16, the default of new scenes;
    a sub-stepped segregation draws once per sub-step, which this does not count)."""
    pairs = sum(pair_fraction(nz)) / 2  # pairs per cell over both half-steps
    d = {"comminution": 1.0, "segregation": pairs / 2, "mixing": pairs / 2}
    return d[workload] if workload != "full" else sum(d.values())


# -- statistics ---------------------------------------------------------------------

def summary(values):
    v = sorted(values)
    if not v:
        return None
    med = statistics.median(v)
    return {"median": med, "min": v[0], "max": v[-1], "n": len(v),
            "spread": (v[-1] - v[0]) / med if med else float("nan")}


def fmt_spread(s):
    return "—" if s is None else f"{100 * s['spread']:.0f}% (n={s['n']})"


def fmt_g(x, digits=3):
    if x is None or (isinstance(x, float) and math.isnan(x)):
        return "—"
    return f"{x:.{digits}g}"


# -- the machine ----------------------------------------------------------------------

def _value(x):
    return x() if callable(x) else x


def machine():
    # The version, the engine's commit, the date and the CPU's name are the provenance's
    # (res["provenance"], grainca.provenance); this is the rest of the machine.
    info = {"nproc": os.cpu_count(), "platform": platform.platform(), "python": platform.python_version(),
            "numpy": np.__version__, "grainca_path": os.path.dirname(grainca.__file__),
            "grainca_openmp": bool(_value(getattr(grainca, "have_openmp", False)))}
    info["omp_env"] = {k: v for k, v in os.environ.items() if k.startswith(("OMP_", "GOMP_"))}
    try:
        info["affinity"] = len(os.sched_getaffinity(0))
    except AttributeError:  # pragma: no cover
        info["affinity"] = os.cpu_count()
    try:
        with open("/proc/cpuinfo") as f:
            cpu = f.read()
        for key in ("cache size", "cpu MHz"):
            for line in cpu.splitlines():
                if line.startswith(key):
                    info[key.replace(" ", "_")] = line.split(":", 1)[1].strip()
                    break
        flags = next((ln for ln in cpu.splitlines() if ln.startswith("flags")), "")
        info["simd"] = " ".join(x for x in ("sse4_2", "avx2", "avx512f") if f" {x}" in flags)
    except OSError:
        pass
    try:
        with open("/proc/meminfo") as f:
            info["mem_total"] = f.readline().split(":", 1)[1].strip()
    except OSError:
        pass
    return info


def loadavg():
    try:
        return os.getloadavg()[0]
    except OSError:  # pragma: no cover
        return float("nan")


# -- the limits ---------------------------------------------------------------------------

def build_limits(args, workdir):
    if args.limits_exe:
        return args.limits_exe
    cxx = args.cxx or os.environ.get("CXX") or shutil.which("g++") or "c++"
    exe = os.path.join(workdir, "grainca_limits")
    cmd = [cxx, "-O3", "-std=c++17", "-fopenmp", "-ffp-contract=off", f"-I{args.include}",
           os.path.join(HERE, "limits.cpp"), "-o", exe]
    if args.native:
        cmd.insert(1, "-march=native")
    for extra in ([], ["-DGRAINCA_BENCH_NO_BATCH"]):  # a philox_batch that does not compile is skipped
        r = subprocess.run(cmd + extra, capture_output=True, text=True)
        if r.returncode == 0:
            return exe
        log(f"limits: {' '.join(cmd + extra)} failed:\n{r.stderr[-2000:]}")
    sys.exit("run.py: could not compile benchmarks/limits.cpp (see above)")


def run_limits(args, threads, workdir):
    exe = build_limits(args, workdir)
    cmd = [exe, "--mb", str(args.mb), "--reps", str(args.reps), "--rng-calls", str(args.rng_calls),
           "--threads", ",".join(map(str, threads))]
    log(f"limits: {' '.join(cmd[1:])}")
    r = subprocess.run(cmd, capture_output=True, text=True, check=True)
    lim = json.loads(r.stdout)
    # The same kernels on 3 arrays of an 8 MB lattice's size: what a cache-resident lattice sees.
    cmd = [exe, "--mb", "2.67", "--reps", str(args.reps), "--threads", ",".join(map(str, threads)), "--no-rng"]
    r = subprocess.run(cmd, capture_output=True, text=True, check=True)
    lim["bandwidth_cache"] = json.loads(r.stdout)["bandwidth"]
    lim["flags"] = (f"prebuilt {args.limits_exe}" if args.limits_exe
                    else "-O3 -fopenmp" + (" -march=native" if args.native else " (portable)"))
    return lim


def bandwidth(lim, t):
    b = lim["bandwidth"][str(t)]
    return max(b[k]["median"] for k in ("copy", "scale", "triad"))


def rng_rate(lim, t):
    r = lim["rng"][str(t)]
    return max(r[k]["median"] for k in ("r123", "batch") if k in r)


# -- timing -------------------------------------------------------------------------------

MAX_STEPS = 500  # steps a simulation runs before it is rebuilt from its initial lattice


def timed_rates(make, cells, reps, min_time, max_total=MAX_STEPS):
    """Cell-updates/s of `reps` repetitions, each of enough steps to take about min_time.

    make() builds a simulation (anything with .run(steps=n) and .steps); a run that
    stops at an absorbing state counts only the steps it took. The first step is a
    warm-up that also sizes the repetitions. No simulation runs more than max_total
    steps: long runs crush the grains until segregation's c passes its limit (the
    engine then refuses to go on, rightly) and would measure another state anyway,
    so it is rebuilt, outside the timing, from its initial lattice."""
    sim = make()
    s0 = sim.steps
    t0 = time.perf_counter()
    sim.run(steps=1)
    per_step = max(time.perf_counter() - t0, 1e-6)
    if sim.steps == s0:
        return None
    n = int(max(1, min(max_total - 1, math.ceil(min_time / per_step))))
    rates, since = [], sim.steps - s0
    # A machine that slows down mid-measurement must not stall the run: stop repeating
    # once the repetitions have taken four times what the warm-up promised (n says how many ran).
    stop_at = time.perf_counter() + 4 * reps * max(min_time, n * per_step) + 1.0
    for _ in range(reps):
        if rates and time.perf_counter() > stop_at:
            break
        if since + n > max_total:
            sim = make()
            since = 0
        s0 = sim.steps
        t0 = time.perf_counter()
        sim.run(steps=n)
        dt = time.perf_counter() - t0
        done = sim.steps - s0
        since += done
        if done > 0:
            rates.append(cells * done / dt)
    out = summary(rates)
    if out:
        out["steps_per_rep"] = n
    return out


def first_then(obj, make):
    """A factory that returns obj the first time (already built) and make() after."""
    box = [obj]

    def f():
        return box.pop() if box else make()
    return f


def rule_params(nz):
    """dt and D of the rules workloads. dt = 0.002, D = 0.01 are not admissible on 1000 rows
    (segregation's c = k_s dt / dz (s_lo - s_hi) / sbar reaches 2.4 > 2), so for N_z > 100
    dt and D shrink by 100 / N_z, which keeps k_s dt / dz and D dt / dz^2, hence every
    segregation and mixing probability, those of N_z = 100 (comminution's p shrinks)."""
    f = min(1.0, 100.0 / nz)
    return 0.002 * f, 0.01 * f


def scene(nz, nx, dt=0.002, workload="full", D=0.01, seed=1, **extra):
    sc = {"lattice": {"nz": nz, "nx": nx, "seed": seed}, "time": {"dt": dt, "end": 1e9 * dt},
          "initial": {"kind": "powerlaw", "alpha": -2.0}}
    for r in (RULES if workload == "full" else [workload]):
        sc.update(json.loads(json.dumps(RULES[r])))
    if "mixing" in sc:
        sc["mixing"]["D"] = D
    sc.update(extra)
    return sc


def engine_rates(sc, threads, reps, min_time):
    nz, nx = sc["lattice"]["nz"], sc["lattice"]["nx"]
    sim = grainca.Simulation(sc, threads=threads[0])
    init = np.array(sim.lattice, copy=True)
    out = {}
    for t in threads:
        def fresh(t=t):
            return grainca.Simulation(sc, lattice=init, threads=t)
        out[t] = timed_rates(first_then(sim, fresh) if t == threads[0] else fresh, nz * nx, reps, min_time)
    return out, init


def has_draws_key():
    """Does this engine know segregation.draws (the event layout, and its dense A/B)?"""
    try:
        grainca.Simulation(scene(2, 3, segregation={"k_s": 1.0, "draws": "dense"}))
        return True
    except Exception:  # noqa: BLE001 - an older engine refuses the key
        return False


def has_draw_bits_key():
    """Does this engine know rates.draw_bits (16-bit decisions)?"""
    try:
        grainca.Simulation(scene(2, 3, rates={"draw_bits": 32}))
        return True
    except Exception:  # noqa: BLE001 - an older engine refuses the key
        return False


def engine_rates_ab(sc, threads, reps, min_time):
    """The engine (segregation.draws = "auto", rates.draw_bits = 16) and its dense layout
    (grainca <= 0.2.0's draws: draws = "dense", draw_bits = 32) from the same initial lattice, their repetitions interleaved A, B, A, B, ... so
    that a machine whose load changes slows both alike: their ratio is the A/B figure."""
    nz, nx = sc["lattice"]["nz"], sc["lattice"]["nx"]
    dense = json.loads(json.dumps(sc))
    dense["segregation"]["draws"] = "dense"
    if has_draw_bits_key():  # and the 32-bit decisions of grainca <= 0.2.0
        dense.setdefault("rates", {})["draw_bits"] = 32
    init = np.array(grainca.Simulation(sc, threads=threads[0]).lattice, copy=True)
    out_a, out_b = {}, {}
    for t in threads:
        ra, rb, steps = [], [], 0
        for _ in range(reps):
            for scene_, acc in ((sc, ra), (dense, rb)):
                r = timed_rates(lambda s=scene_, t=t: grainca.Simulation(s, lattice=init, threads=t), nz * nx, 1,
                                min_time)
                if r:
                    acc.append(r["median"])
                    steps = r["steps_per_rep"]
        for rates, out in ((ra, out_a), (rb, out_b)):
            out[t] = summary(rates)
            if out[t]:
                out[t]["steps_per_rep"] = steps
    return out_a, out_b, init


def numpy_rates(sc, init, events, reps, min_time):
    nz, nx = sc["lattice"]["nz"], sc["lattice"]["nx"]
    return timed_rates(lambda: NumpySimulation(sc, lattice=init, events=events), nz * nx, reps, min_time)


# -- sections -------------------------------------------------------------------------------

def rules_section(cfg, threads, lim):
    rows = []
    for (nz, nx) in cfg["sizes"]:
        for w in WORKLOADS:
            if nz < 2 and w in ("segregation", "mixing"):
                rows.append({"workload": w, "nz": nz, "nx": nx, "impl": "grainca", "note": "one row: no pairs"})
                continue
            dt, D = rule_params(nz)
            sc = scene(nz, nx, dt=dt, D=D, workload=w)
            rows += measure(f"rules: {w} {nz}x{nx} (dt {dt:g}, D {D:g})", w, sc, threads, cfg, lim)
    return rows


def table_rows(w, nz, nx, eng, npd, npe, lim, dt, D, dense=None):
    best_np = max((r["median"] for r in (npd, npe) if r), default=None)
    rows = []
    for t, r in eng.items():
        x = row(w, nz, nx, "grainca", t, r, lim, best_np, dt, D, npe_rate=npe["median"] if npe else None)
        b = (dense or {}).get(t)
        if r and b:
            x["x_dense_layout"] = r["median"] / b["median"]
        rows.append(x)
    for t, r in (dense or {}).items():
        rows.append(row(w, nz, nx, "grainca dense layout", t, r, lim, best_np, dt, D,
                        npe_rate=npe["median"] if npe else None))
    rows.append(row(w, nz, nx, "numpy dense", 1, npd, lim, best_np, dt, D))
    rows.append(row(w, nz, nx, "numpy events", 1, npe, lim, best_np, dt, D))
    return rows


def row(w, nz, nx, impl, t, r, lim, best_np, dt, D, npe_rate=None):
    x = {"workload": w, "nz": nz, "nx": nx, "dt": dt, "D": D, "impl": impl, "threads": t, "rate": r,
         "bytes_as_built": bytes_as_built(w, nz), "draws": draws_per_cell(w, nz)}
    if r:
        med = r["median"]
        x["x_mem_built"] = med / (bandwidth(lim, t) / x["bytes_as_built"])
        x["x_mem_floor"] = med / (bandwidth(lim, t) / FLOOR_BYTES)
        x["x_rng"] = med / (rng_rate(lim, t) / x["draws"]) if x["draws"] else None
        x["x_numpy"] = med / best_np if best_np else None
        x["x_numpy_events"] = med / npe_rate if npe_rate else None
    return x


def small_p_section(cfg, threads, lim):
    nz, nx = cfg["small_p_size"]
    sc = scene(nz, nx, dt=0.0005, D=0.001)
    return measure(f"small p: full {nz}x{nx} dt=0.0005 D=0.001", "full", sc, threads, cfg, lim)


def measure(what, w, sc, threads, cfg, lim):
    """grainca on every thread count, then NumPy dense and event drawing from the same
    initial lattice. An error (a scene this engine refuses, say) is recorded, not fatal."""
    nz, nx = sc["lattice"]["nz"], sc["lattice"]["nx"]
    dt, D = sc["time"]["dt"], sc.get("mixing", {}).get("D")
    log(f"{what}: grainca threads {threads}")
    dense = None
    try:
        if "segregation" in sc and has_draws_key():
            eng, dense, init = engine_rates_ab(sc, threads, cfg["reps"], cfg["min_time"])
        else:
            eng, init = engine_rates(sc, threads, cfg["reps"], cfg["min_time"])
    except Exception as e:  # noqa: BLE001 - report whatever the engine says
        log(f"{what}: grainca failed: {e}")
        return [{"workload": w, "nz": nz, "nx": nx, "dt": dt, "D": D, "impl": "grainca",
                 "note": f"error: {type(e).__name__}: {e}"}]
    log(f"{what}: numpy dense / events")
    npd = numpy_rates(sc, init, False, cfg["reps"], cfg["min_time"])
    npe = numpy_rates(sc, init, True, cfg["reps"], cfg["min_time"])
    return table_rows(w, nz, nx, eng, npd, npe, lim, dt=dt, D=D, dense=dense)


def closed_scene(nx, beta, cycles=None):
    sc = {"lattice": {"nz": 1, "nx": nx, "seed": 1}, "time": {"dt": 0.05},
          "initial": {"kind": "powerlaw", "alpha": -2.0}, "comminution": {"k_b": 1.0, "beta": beta}}
    if cycles:
        sc["cycles"] = {"count": cycles}
    else:
        sc["time"]["end"] = 1e5
    return sc


def closed_section(cfg, threads):
    nx = cfg["closed_nx"]
    sc = closed_scene(nx, 0.05)
    out = {"nx": nx, "beta": 0.05, "k_b": 1.0, "dt": 0.05, "alpha_i": -2.0, "grainca": {}, "numpy": {}}
    init = None
    for t in threads:
        log(f"closed comminution: 1x{nx} grainca threads {t}")
        times, builds, steps = [], [], set()
        for _ in range(cfg["reps"] + 1):  # the first is a warm-up
            t0 = time.perf_counter()
            sim = grainca.Simulation(sc, threads=t)
            builds.append(time.perf_counter() - t0)
            if init is None:
                init = np.array(sim.lattice, copy=True)
            t1 = time.perf_counter()
            sim.run()
            t2 = time.perf_counter()
            times.append(t2 - t1)
            steps.add(sim.steps)
        out["grainca"][t] = {"run_s": summary(times[1:]), "build_s": summary(builds[1:]), "steps": sorted(steps),
                             "absorbing": bool(sim.absorbing())}
    for events in (False, True):
        name = "events" if events else "dense"
        log(f"closed comminution: 1x{nx} numpy {name}")
        times, steps = [], []
        for rep in range(cfg["np_reps"]):
            ns = NumpySimulation(sc, lattice=init, events=events, seed=rep)
            t0 = time.perf_counter()
            steps.append(ns.run_to_absorbing())
            times.append(time.perf_counter() - t0)
        out["numpy"][name] = {"run_s": summary(times), "steps": steps}
    return out


def cycles_section(cfg, threads):
    nx, n = cfg["cycles_nx"], cfg["cycles"]
    # leave the scaling section its budget before the run's deadline
    budget = min(cfg["cycles_budget"],
                 max(0.1 * cfg["cycles_budget"], cfg["deadline"] - time.perf_counter() - cfg["scaling_budget"]))
    sc = closed_scene(nx, 0.2, cycles=500)
    t = threads[-1]
    log(f"cycles: 1x{nx} beta=0.2, up to {n} cycles or {budget:.0f} s, grainca threads {t}")
    sim = grainca.Simulation(sc, threads=t)
    init = np.array(sim.lattice, copy=True)
    per, steps = [], []
    start = time.perf_counter()
    while len(per) < n and time.perf_counter() - start < budget:
        s0 = sim.steps
        t0 = time.perf_counter()
        sim.run(cycles=1)
        per.append(time.perf_counter() - t0)
        steps.append(sim.steps - s0)
    out = {"nx": nx, "beta": 0.2, "k_b": 1.0, "dt": 0.05, "alpha_i": -2.0, "threads": t,
           "grainca": {"cycles": len(per), "per_cycle_s": per, "steps": steps, "per_cycle": summary(per),
                       "projection_500_s": 500 * statistics.fmean(per) if per else None},
           "numpy": {}}
    k = min(cfg["np_cycles"], len(per))
    out["compare_cycles"] = k
    for events in (False, True):
        name = "events" if events else "dense"
        log(f"cycles: numpy {name}, {k} cycles")
        ns = NumpySimulation(sc, lattice=init, events=events)
        t0 = time.perf_counter()
        ns.run_cycles(k)
        out["numpy"][name] = {"cycles": k, "total_s": time.perf_counter() - t0, "steps": ns.steps}
    out["grainca"]["first_k_s"] = sum(per[:k])
    return out


def scaling_section(cfg, threads):
    """Full step from 10^4 to 10^8 cells. The largest lattices get fewer repetitions,
    or are skipped, when the cost per cell measured so far says they would not fit
    the section's time budget."""
    t = threads[-1]
    rows = []
    start, ns_cell = time.perf_counter(), None
    for nx in cfg["scaling_nx"]:
        nz = 100
        cells = nz * nx
        reps = cfg["scaling_reps"]
        left = min(cfg["scaling_budget"] - (time.perf_counter() - start), cfg["deadline"] - time.perf_counter())
        if ns_cell is not None:
            step_s = ns_cell * 1e-9 * cells
            if step_s * 3 > left:
                log(f"scaling: {nz}x{nx} skipped (about {step_s:.0f} s a step, {left:.0f} s of budget left)")
                rows.append({"nz": nz, "nx": nx, "cells": cells, "threads": t, "rate": None, "build_s": None,
                             "note": "skipped: over the time budget"})
                continue
            reps = int(max(1, min(reps, left / step_s - 2)))
        sc = scene(nz, nx)
        log(f"scaling: full {nz}x{nx} ({cells:.0e} cells), threads {t}, {reps} reps")
        try:
            t0 = time.perf_counter()
            sim = grainca.Simulation(sc, threads=t)
            build = time.perf_counter() - t0
            # one thread below parallel_min_cells, whatever is asked (an engine before
            # threads_used does not say)
            used = getattr(sim, "threads_used", t)
            init = np.array(sim.lattice, copy=True) if cells <= 10**7 else None
            make = first_then(sim, lambda: grainca.Simulation(sc, lattice=init, threads=t) if init is not None
                              else grainca.Simulation(sc, threads=t))
            del sim
            r = timed_rates(make, cells, reps, cfg["min_time"])
        except Exception as e:  # noqa: BLE001 - report whatever the engine says
            log(f"scaling: {nz}x{nx} failed: {e}")
            rows.append({"nz": nz, "nx": nx, "cells": cells, "threads": t, "rate": None, "build_s": None,
                         "note": f"error: {type(e).__name__}: {e}"})
            continue
        rows.append({"nz": nz, "nx": nx, "cells": cells, "threads": t, "threads_used": used,
                     "rate": r, "build_s": build})
        if r:
            ns_cell = 1e9 / r["median"]
    return rows


# -- the tables -------------------------------------------------------------------------------

def md_table(head, rows):
    out = ["| " + " | ".join(head) + " |", "|" + "|".join("---" for _ in head) + "|"]
    out += ["| " + " | ".join(str(c) for c in r) + " |" for r in rows]
    return "\n".join(out)


def lattice_name(nz, nx):
    e = int(round(math.log10(nx))) if nx > 0 else 0
    return f"{nz} x 10^{e}" if 10**e == nx else f"{nz} x {nx}"


def report(res, cfg):
    L = []
    m = res["machine"]
    L.append("## grainca benchmark" + (" (--quick: tiny sizes, a smoke test, not results)" if cfg["quick"] else ""))
    L.append("")
    p = res["provenance"]
    L.append(f"- machine: {p['cpu']} usable of {m['nproc']} logical, {m.get('mem_total', '?')}, SIMD {m.get('simd', '?')}")
    L.append(f"- grainca {p['grainca']} ({'OpenMP' if m['grainca_openmp'] else 'serial'}) from {m['grainca_path']}; "
             f"engine commit {p['commit']}; NumPy {m['numpy']}; Python {m['python']}; {p['date']}")
    L.append(f"- OpenMP environment: {' '.join(f'{k}={v}' for k, v in m['omp_env'].items()) or 'none set'}")
    la = res["load"]
    busy = max(la["start"], la["end"]) > 0.5
    L.append(f"- load average (1 min) at start {la['start']:.2f}, at end {la['end']:.2f}"
             + (" - THE MACHINE WAS BUSY: these figures are noisy" if busy else ""))
    for name, err in res.get("errors", {}).items():
        L.append(f"- SECTION FAILED: {name}: {err}")
    L.append(f"- medians of {cfg['reps']} repetitions (each >= {cfg['min_time']} s of steps); spread = (max - min) / median")
    L.append("")

    lim = res["limits"]
    L.append(f"### Limits (limits.cpp, {lim['flags']}, arrays {lim['array_bytes'] / 1e6:.0f} MB x 3)")
    L.append("")
    rows = []
    for t in res["threads"]:
        b, r = lim["bandwidth"][str(t)], lim["rng"][str(t)]
        rows.append([t] + [f"{b[k]['median'] / 1e9:.1f} ({100 * (b[k]['max'] - b[k]['min']) / b[k]['median']:.0f}%)"
                           for k in ("copy", "scale", "triad")]
                    + [f"{r[k]['median'] / 1e9:.3f}" if k in r else "absent"
                       for k in ("r123", "grainca", "batch", "lanes")])
    for t in res["threads"]:
        b = lim.get("bandwidth_cache", {}).get(str(t))
        if b:
            rows.append([f"{t}, 3 x 2.7 MB (for reference)"]
                        + [f"{b[k]['median'] / 1e9:.1f} ({100 * (b[k]['max'] - b[k]['min']) / b[k]['median']:.0f}%)"
                           for k in ("copy", "scale", "triad")] + ["", "", "", ""])
    L.append(md_table(["threads", "copy GB/s", "scale GB/s", "triad GB/s", "Philox r123 G uniforms/s",
                       "grainca::philox", "grainca::philox_batch", "16-lane Philox (reference)"], rows))
    L.append("")
    L.append("Memory bound of a kernel = best of copy/scale/triad on the large arrays / (bytes per cell); "
             "RNG bound = best Philox rate / (uniforms per cell). The 2.7 MB rows (3 arrays the size of an "
             "8 MB lattice, cache-resident) and the 16-lane Philox (the same bits from loops the compiler "
             "vectorises: what a SIMD generator reaches here) are not used in any ratio.")
    L.append("")

    def rule_table(rows_in, title):
        L.append(title)
        L.append("")
        out = []
        for x in rows_in:
            lat = lattice_name(x["nz"], x["nx"])
            if "note" in x:
                out.append([x["workload"], lat, x["impl"], "—", x["note"], "", "", "", "", "", "", ""])
                continue
            r = x["rate"]
            out.append([x["workload"], lat, x["impl"], x["threads"],
                        fmt_g(r["median"] / 1e9) if r else "—", fmt_spread(r),
                        fmt_g(x.get("x_mem_built"), 2), fmt_g(x.get("x_mem_floor"), 2), fmt_g(x.get("x_rng"), 2),
                        fmt_g(x.get("x_numpy"), 3), fmt_g(x.get("x_numpy_events"), 3),
                        fmt_g(x.get("x_dense_layout"), 3)])
        L.append(md_table(["workload", "lattice", "implementation", "threads", "G cell-updates/s", "spread",
                           "x mem bound (as built)", "x mem bound (16 B floor)", "x RNG bound", "x best NumPy",
                           "x NumPy events", "x dense layout (A/B)"], out))
        L.append("")

    rule_table(res["rules"], "### Rules and full step (k_b = k_s = 1, beta = 0.2, alpha_i = -2; dt and D below)")
    per = {}
    for x in res["rules"]:
        if x["workload"] == "full" and "dt" in x:
            per[x["nz"]] = (x["dt"], x["D"])
    L.append("dt, D by N_z: " + "; ".join(f"N_z = {nz}: dt = {dt:g}, D = {D:g}" for nz, (dt, D) in sorted(per.items()))
             + ". For N_z > 100, dt and D are scaled by 100/N_z: dt = 0.002 is not admissible for segregation "
               "on 1000 rows; the scaling keeps every segregation and mixing probability that of N_z = 100.")
    L.append("")
    acc = sorted({(x["workload"], x["nz"]) for x in res["rules"] if "note" not in x},
                 key=lambda k: (k[1], WORKLOADS.index(k[0])))
    L.append(md_table(["workload", "N_z", "bytes/cell as built", "floor", "uniforms/cell"],
                      [[w, nz, f"{bytes_as_built(w, nz):.1f}", f"{FLOOR_BYTES:g}", f"{draws_per_cell(w, nz):.3g}"]
                       for w, nz in acc]))
    L.append("")
    rule_table(res["small_p"], "### Small per-step probabilities (full step, dt = 0.0005, D = 0.001)")

    c = res["closed"] or {"nx": cfg["closed_nx"], "beta": 0.05, "grainca": {}, "numpy": {}}
    L.append(f"### Closed comminution to the absorbing state ({lattice_name(1, c['nx'])}, beta = {c['beta']}, k_b = 1, dt = 0.05, "
             "alpha_i = -2)")
    L.append("")
    rows = []
    best = min((g["run_s"]["median"] for g in c["numpy"].values()), default=float("nan"))
    for t, g in c["grainca"].items():
        rows.append([f"grainca, {t} thread(s)", f"{g['run_s']['median']:.3g}", fmt_spread(g["run_s"]),
                     "/".join(map(str, g["steps"])), f"{g['build_s']['median']:.3g}",
                     f"{best / g['run_s']['median']:.3g}"])
    for name, g in c["numpy"].items():
        rows.append([f"numpy {name}", f"{g['run_s']['median']:.3g}", fmt_spread(g["run_s"]),
                     "/".join(map(str, g["steps"])), "—", f"{best / g['run_s']['median']:.3g}"])
    L.append(md_table(["implementation", "run to absorbing, s", "spread", "steps", "construction, s",
                       "x best NumPy (its time / this time)"], rows))
    L.append("")

    y = res["cycles"] or {"nx": cfg["cycles_nx"], "threads": res["threads"][-1], "grainca": {"per_cycle": None}}
    g = y["grainca"]
    L.append(f"### Cycles of crushing ({lattice_name(1, y['nx'])}, beta = 0.2, k_b = 1, dt = 0.05, alpha_i = -2, "
             f"{y['threads']} threads)")
    L.append("")
    if not g["per_cycle"]:
        L.append("- not measured" + (f" ({res['errors']['cycles']})" if "cycles" in res.get("errors", {}) else ""))
    else:
        pc = g["per_cycle"]
        L.append(f"- measured {g['cycles']} cycles: per cycle median {pc['median']:.3g} s "
                 f"(min {pc['min']:.3g}, max {pc['max']:.3g}), mean {statistics.fmean(g['per_cycle_s']):.3g} s, "
                 f"steps per cycle {min(g['steps'])}..{max(g['steps'])}")
        L.append(f"- PROJECTION (not measured): 500 cycles = 500 x mean per-cycle cost = "
                 f"{g['projection_500_s']:.3g} s, assuming later cycles cost what these did")
        k = y["compare_cycles"]
        for name, n in y["numpy"].items():
            ratio = n["total_s"] / g["first_k_s"] if g["first_k_s"] else float("nan")
            L.append(f"- first {k} cycle(s): grainca {g['first_k_s']:.3g} s ({sum(g['steps'][:k])} steps), "
                     f"numpy {name} {n['total_s']:.3g} s ({n['steps']} steps): x NumPy {name} = {ratio:.3g}")
    L.append("")

    L.append(f"### Cost per cell, full step (N_z = 100, {res['threads'][-1]} threads)")
    L.append("")
    sc = [x for x in res["scaling"] if x["rate"]]
    ref = next((x for x in sc if x["cells"] == 10**6), sc[len(sc) // 2] if sc else None)
    rows = []
    for x in res["scaling"]:
        r = x["rate"]
        if not r:
            rows.append([f"{x['cells']:.0e}", lattice_name(x["nz"], x["nx"]), "—", "—", x.get("note", "—"), "—",
                         "—", "—"])
            continue
        ns = 1e9 / r["median"]
        rows.append([f"{x['cells']:.0e}", lattice_name(x["nz"], x["nx"]), x.get("threads_used", "?"),
                     r["steps_per_rep"], f"{ns:.3g}", fmt_spread(r), f"{ns / (1e9 / ref['rate']['median']):.2f}",
                     f"{x['build_s']:.3g}"])
    L.append(md_table(["cells", "lattice", "threads used", "steps/rep", "ns per cell-update", "spread",
                       f"relative to {ref['cells']:.0e} cells" if ref else "relative", "construction, s"], rows))
    L.append("")

    L.append("### Targets (2 threads)" + (" - not measured with --quick (sizes differ)" if cfg["quick"] else ""))
    L.append("")
    L.append(md_table(["target", "measured", "verdict"], [[a, b, c] for a, b, c in targets(res, cfg)]))
    L.append("")
    return "\n".join(L)


def targets(res, cfg):
    t2 = 2 if 2 in res["threads"] else res["threads"][-1]

    def rule(w, nz, nx, impl, rows, t=t2):
        return next((x for x in rows if x["workload"] == w and x["nz"] == nz and x["nx"] == nx and x["impl"] == impl
                     and x.get("threads") == t and x.get("rate")), None)

    def verdict(ok):
        return "—" if cfg["quick"] or ok is None else ("met" if ok else "NOT met")

    # The targets of issue 14, all ratios measured in this run.
    out = []
    for nz, need in ((100, 0.35), (1000, 0.3)):
        x = rule("full", nz, 10**4, "grainca", res["rules"])
        v = x.get("x_mem_floor") if x else None
        g = f" ({x['rate']['median'] / 1e9:.3g} G/s)" if x else ""
        out.append([f"full step {nz} x 10^4 >= {need:g} of the 16 B/cell floor" + (" (aim 0.5)" if nz == 100 else ""),
                    f"{v:.3g}{g}" if v else "—", verdict(v >= need if v else None)])
    for title, rows, key, need in (("full step 100 x 10^4 >= 20x best NumPy", res["rules"], "x_numpy", 20),
                                   ("small p (dt = 0.0005, D = 0.001) >= 10x NumPy event drawing", res["small_p"],
                                    "x_numpy_events", 10)):
        x = rule("full", 100, 10**4, "grainca", rows)
        v = x.get(key) if x else None
        out.append([title, f"{v:.3g}x" if v else "—", verdict(v >= need if v else None)])
    closed = res["closed"] or {}
    c = closed.get("grainca", {}).get(t2)
    v = c["run_s"]["median"] if c and c["run_s"] else None
    out.append(["closed comminution 1 x 10^6 to absorbing <= 0.1 s",
                f"{v:.3g} s ({lattice_name(1, closed['nx'])})" if v else "—",
                verdict(v <= 0.1 if v is not None and closed["nx"] == 10**6 else None)])
    cyc = res["cycles"] or {}
    g = cyc.get("grainca", {})
    v = g.get("projection_500_s")
    out.append(["cycles of crushing 1 x 10^6, 500 cycles <= 60 s",
                f"{v:.3g} s PROJECTED from {g['cycles']} cycles ({lattice_name(1, cyc['nx'])})" if v else "—",
                verdict(v <= 60 if v is not None and cyc["nx"] == 10**6 else None)])
    sc = [x for x in res["scaling"] if x["rate"]]
    if sc:
        # Lattices below parallel_min_cells run on one thread by design: their cost per
        # cell is a one-thread cost, so linearity is judged over the lattices that share
        # the loops, and the ratio over all of them is printed beside it.
        used = [x.get("threads_used", x["threads"]) for x in sc]
        ns_all = [1e9 / x["rate"]["median"] for x in sc]
        t = max(used)
        shared = [x for x, u in zip(sc, used) if u == t]
        ns = [n for n, u in zip(ns_all, used) if u == t]
        ratio = max(ns) / min(ns)
        span = f"{shared[0]['cells']:.0e}..{shared[-1]['cells']:.0e}"
        alone = [f"{x['cells']:.0e}" for x, u in zip(sc, used) if u != t]
        note = (f"; with {', '.join(alone)} (one thread, below {grainca._core.parallel_min_cells} cells) "
                f"{max(ns_all) / min(ns_all):.2f}" if alone else "")
        full = shared[0]["cells"] <= 10**5 and shared[-1]["cells"] >= 10**8
        out.append([f"cost linear in cells 10^4..10^8 on {t} threads (this driver's tolerance: max/min ns per "
                    f"cell <= 2)", f"max/min = {ratio:.2f} over {span}{note}", verdict(ratio <= 2 if full else None)])
    return out


# -- main ------------------------------------------------------------------------------------------

def config(args):
    if args.quick:
        cfg = {"sizes": [(10, 1000), (40, 1000), (1, 10**4)], "small_p_size": (10, 1000), "min_time": 0.01,
               "closed_nx": 10**4, "cycles_nx": 10**4, "cycles": 3, "cycles_budget": 5.0, "np_cycles": 1,
               "scaling_nx": [10, 100, 1000], "scaling_reps": 3, "scaling_budget": 10.0, "mb": 32, "rng_calls": 1 << 20}
    else:
        cfg = {"sizes": [(100, 10**4), (1000, 10**4), (1, 10**6)], "small_p_size": (100, 10**4), "min_time": 0.3,
               "closed_nx": 10**6, "cycles_nx": 10**6, "cycles": 20, "cycles_budget": 120.0, "np_cycles": 2,
               "scaling_nx": [10**2, 10**3, 10**4, 10**5, 10**6], "scaling_reps": 3, "scaling_budget": 240.0, "mb": 400,
               "rng_calls": 1 << 25}
    cfg["quick"] = args.quick
    cfg["reps"] = args.reps if args.reps else (3 if args.quick else 5)
    cfg["np_reps"] = min(cfg["reps"], 3)
    if args.mb:
        cfg["mb"] = args.mb
    if args.cycles:
        cfg["cycles"] = args.cycles
    return cfg


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true", help="tiny sizes: a smoke test (< 1 minute), not results")
    ap.add_argument("--reps", type=int, default=None, help="repetitions per figure (default 5; 3 with --quick)")
    ap.add_argument("--threads", type=int, default=None, help="'all threads' (default: the CPUs this process may use)")
    ap.add_argument("--out", default=None, help="JSON output (default benchmarks/results.json; "
                    "benchmarks/results-quick.json with --quick, so a smoke test never overwrites the full numbers)")
    ap.add_argument("--cycles", type=int, default=None, help="cycles of crushing to measure (default 20)")
    ap.add_argument("--mb", type=float, default=None, help="MB per bandwidth array (default 400; 32 with --quick)")
    ap.add_argument("--native", action="store_true", help="compile limits.cpp with -march=native (match a GRAINCA_NATIVE engine)")
    ap.add_argument("--cxx", default=None, help="C++ compiler for limits.cpp (default $CXX or g++)")
    ap.add_argument("--include", default=os.path.join(REPO, "cpp", "include"), help="grainca headers for limits.cpp")
    ap.add_argument("--limits-exe", default=None, help="a prebuilt limits binary (cmake -DGRAINCA_BENCHMARKS=ON)")
    args = ap.parse_args(argv)
    if args.out is None:
        args.out = os.path.join(HERE, "results-quick.json" if args.quick else "results.json")
    if args.reps is not None and args.reps < 1:
        ap.error("--reps must be >= 1")
    cfg = config(args)
    args.reps, args.mb, args.rng_calls = cfg["reps"], cfg["mb"], cfg["rng_calls"]
    try:
        usable = len(os.sched_getaffinity(0))
    except AttributeError:  # pragma: no cover
        usable = os.cpu_count() or 1
    allt = args.threads or usable
    threads = sorted({1, min(2, allt), allt})

    t_start = time.perf_counter()
    cfg["deadline"] = t_start + (50 if args.quick else 13 * 60)  # the budget sections shrink to fit
    res = {"provenance": provenance.record(provenance.command("python benchmarks/run.py", argv)),
           "config": {k: v for k, v in cfg.items() if k != "deadline"}, "threads": threads, "machine": machine(),
           "load": {"start": loadavg()}}
    with tempfile.TemporaryDirectory(prefix="grainca-bench-") as wd:
        res["limits"] = run_limits(args, threads, wd)
    for name, fn, empty in (("rules", lambda: rules_section(cfg, threads, res["limits"]), []),
                            ("small_p", lambda: small_p_section(cfg, threads, res["limits"]), []),
                            ("closed", lambda: closed_section(cfg, threads), None),
                            ("cycles", lambda: cycles_section(cfg, threads), None),
                            ("scaling", lambda: scaling_section(cfg, threads), [])):
        try:
            res[name] = fn()
        except Exception as e:  # noqa: BLE001 - one failed section must not lose the others
            log(f"{name}: failed: {type(e).__name__}: {e}")
            res[name] = empty
            res.setdefault("errors", {})[name] = f"{type(e).__name__}: {e}"
    res["load"]["end"] = loadavg()
    res["wall_s"] = time.perf_counter() - t_start
    res["targets"] = targets(res, cfg)
    text = report(res, cfg)
    print(text)
    print(f"(benchmark wall time {res['wall_s']:.0f} s; all numbers in {os.path.relpath(args.out)})")
    provenance.write_json(args.out, json.loads(json.dumps(res, default=str)), res["provenance"])
    if os.path.abspath(args.out) == os.path.join(HERE, "results.json"):
        # the tracked results: docs/performance.md shows their report
        # (its headings one level down, under the page's "The benchmark's output")
        body = "\n".join("#" + ln if ln.startswith("#") else ln for ln in text.splitlines())
        provenance.replace_section(os.path.join(REPO, "docs", "performance.md"), "benchmarks/run.py",
                                   f"{body}\n\n(benchmark wall time {res['wall_s']:.0f} s; all numbers in "
                                   "benchmarks/results.json)", res["provenance"])
    return 0


if __name__ == "__main__":
    sys.exit(main())
