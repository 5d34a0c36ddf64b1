"""Reproduce the paper's figures and numbers: ``python -m grainca.reproduce``.

Reads the figure files in ``scenes/paper/`` (scenes/paper/README.md), runs every
member with every seed in parallel worker processes, then writes one PNG per paper
figure and ``report.md``, a table of every number the paper quotes beside
grainca's measurement (mean +- standard deviation over seeds).

``--quick`` applies each figure file's ``[quick]`` overrides (smaller lattices,
shorter runs) so the whole set takes about 25 s of CPU time; the full mode is what
docs/paper/ is made from. ``--estimate`` times the first moments of every full-size
member and prints what the full run would cost, without running it.
"""

from __future__ import annotations

import argparse
import multiprocessing as mp
import os
import pickle
import sys
import time
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool

from .. import provenance
from .._progress import Bar
from .figfile import figure_files, load_figure
from .results import Failed, Run
from .runners import CONTINUUM_SUFFIX, Task

__all__ = ["main", "run_figures"]

_PROGRESS = None   # shared array of cell-updates done, one slot per task (workers)


def _init_worker(progress):
    global _PROGRESS
    _PROGRESS = progress


def _work(args):
    slot, task = args

    def report(done):
        _PROGRESS[slot] = float(done)

    t0 = time.perf_counter()
    try:
        res = task.run(report)
    except Exception as e:  # one failed member must not lose the others' hours of work
        res = Failed(f"{type(e).__name__}: {e}")
    res.wall_total = time.perf_counter() - t0
    return slot, res


def _fmt_time(s):
    if s != s or s == float("inf"):
        return "--:--"
    s = int(round(s))
    return f"{s // 3600}:{s % 3600 // 60:02d}:{s % 60:02d}" if s >= 3600 else f"{s // 60:d}:{s % 60:02d}"


def run_figures(figs, jobs=2, threads=1, progress=True, quick=False):
    """Run every member and seed of ``figs``; return {figure: {member name: [result per seed]}}.

    Figures whose module registers a ``continuum`` also get, per member, one continuum solve
    of its first seed's scene (deterministic), stored under ``member name + CONTINUUM_SUFFIX``;
    in quick mode only the first and last members, at 5 classes per decade.
    """
    tasks, where = [], []
    for fig in figs:
        for runs in fig.members:
            for m in runs:
                tasks.append(Task(fig.kind, m.scene, fig.record, threads))
                where.append((fig.figure, m.name, m.seed))
        mirror = fig.code.continuum
        if mirror:
            members = fig.members if not quick else [fig.members[0], fig.members[-1]][:len(fig.members)]
            for runs in {id(r): r for r in members}.values():
                tasks.append(Task(mirror, runs[0].scene, fig.record, threads, continuum=True, quick=quick))
                where.append((fig.figure, runs[0].name + CONTINUUM_SUFFIX, 0))
    weights = [t.cost() for t in tasks]
    order = sorted(range(len(tasks)), key=lambda k: -weights[k])   # longest first
    ctx = mp.get_context("spawn")
    shared = ctx.Array("d", len(tasks), lock=False)
    # The work in millions of cell-updates: the rate the bar shows is then M cell-updates/s.
    bar = Bar(round(sum(weights) / 1e6, 1), "M cell-updates") if progress else None
    results = {}
    done = 0
    # A process pool that reports a worker that died (BrokenProcessPool) instead of
    # replacing it for ever, as multiprocessing.Pool does: a worker that cannot even
    # import grainca must end the run with an error, not hang it.
    with ProcessPoolExecutor(max_workers=max(1, jobs), mp_context=ctx, initializer=_init_worker,
                             initargs=(shared,)) as pool:
        futures = {pool.submit(_work, (k, tasks[k])): k for k in order}
        finished = [False] * len(tasks)
        remaining = set(futures)
        while remaining:
            ready, remaining = wait(remaining, timeout=0.5, return_when=FIRST_COMPLETED)
            for fut in ready:
                slot, res = fut.result()
                finished[slot] = True
                done += 1
                name, member, seed = where[slot]
                res.seed = seed
                results.setdefault(name, {}).setdefault(member, []).append(res)
                if isinstance(res, Failed):
                    message = f"{name}, {member}, seed {seed}: {res.error}"
                    bar.write(message) if bar else print(message, file=sys.stderr)
            if bar:
                work = sum(weights[k] if finished[k] else min(shared[k], weights[k]) for k in range(len(tasks)))
                bar.to(round(work / 1e6, 1), f"{done}/{len(tasks)} runs")
    if bar:
        bar.close()
    # seeds in file order, whatever order they finished in
    for name in results:
        for member in results[name]:
            results[name][member].sort(key=lambda r: r.seed)
    return results


def estimate(figs, budget=3.0, threads=1, jobs=2, stream=sys.stdout):
    """Time each member (first seed) for up to ``budget`` seconds; extrapolate to the run."""
    from ..simulation import Simulation

    rows, all_tasks = [], []
    for fig in figs:
        fig_wall, fig_tasks = 0.0, []
        for runs in fig.members:
            m = runs[0]
            sim = Simulation(m.scene, threads=threads)
            t0 = time.perf_counter()
            if fig.kind == "cycles":
                count = m.scene["cycles"]["count"]
                k = 0
                while time.perf_counter() - t0 < budget and k < count:
                    sim.run(cycles=1)
                    k += 1
                wall = (time.perf_counter() - t0) / k * count
                note = f"{k} of {count} cycles timed, {sim.steps / k:.0f} steps per cycle"
            else:
                end_step = max(1, round(m.scene["time"]["end"] / m.scene["time"]["dt"]))
                chunk = max(1, min(end_step, 10))
                while time.perf_counter() - t0 < budget and sim.steps < end_step and not sim.absorbing():
                    sim.run(steps=min(chunk, end_step - sim.steps))
                    chunk = min(chunk * 2, 10**6)
                el = time.perf_counter() - t0
                finished = sim.steps >= end_step or sim.absorbing()
                wall = el if finished else el * end_step / max(1, sim.steps)
                note = ("ran to the end" if finished else
                        f"{sim.steps} of {end_step} steps timed "
                        f"({sim.steps * sim.lattice.size / el / 1e6:.0f} M cell-updates/s)")
            member_wall = wall * len(runs)
            fig_wall += member_wall
            fig_tasks += [wall] * len(runs)
            rows.append((fig.figure, m.name, member_wall, note))
            stream.write(f"  {fig.figure:24s} {m.name:28s} {_fmt_time(member_wall):>9s}  ({note})\n")
            stream.flush()
        all_tasks += fig_tasks
        span = _makespan(fig_tasks, jobs)
        rows.append((fig.figure, "TOTAL", fig_wall, f"{_fmt_time(span)} on {jobs} processes"))
        stream.write(f"  {fig.figure:24s} {'TOTAL (one core)':28s} {_fmt_time(fig_wall):>9s}  "
                     f"-> {_fmt_time(span)} on {jobs} processes alone\n")
    total = sum(r[2] for r in rows if r[1] == "TOTAL")
    stream.write(f"  all figures: {_fmt_time(total)} of one core, about {_fmt_time(_makespan(all_tasks, jobs))} "
                 f"on {jobs} processes (longest run first, as the run schedules them); engine time only, "
                 f"the analysis adds seconds per member\n")
    return rows


def _makespan(walls, jobs):
    """Wall time of running tasks longest first on ``jobs`` processes (greedy)."""
    loads = [0.0] * max(1, jobs)
    for w in sorted(walls, reverse=True):
        loads[loads.index(min(loads))] += w
    return max(loads)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m grainca.reproduce", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--quick", action="store_true", help="small lattices and short runs (CI)")
    p.add_argument("--scenes", default=os.path.join("scenes", "paper"), help="folder of figure files")
    p.add_argument("-o", "--out", default=None, help="output folder (default: out/paper or out/paper-quick)")
    p.add_argument("-j", "--jobs", type=int, default=min(2, os.cpu_count() or 1), help="worker processes")
    p.add_argument("--threads", type=int, default=1, help="OpenMP threads per worker")
    p.add_argument("--only", default=None, help="comma-separated figure names or prefixes (fig03,fig08)")
    p.add_argument("--estimate", action="store_true", help="time each member briefly and print the cost")
    p.add_argument("--budget", type=float, default=3.0, help="seconds per member for --estimate")
    p.add_argument("--replot", action="store_true", help="redo figures and report from saved data")
    args = p.parse_args(argv)

    from . import paper

    try:
        files = figure_files(args.scenes)
        figs = [load_figure(f, quick=args.quick) for f in files]
    except (ValueError, FileNotFoundError) as e:
        print(f"grainca.reproduce: error: {e}", file=sys.stderr)
        return 2
    if args.only:
        keys = [k.strip() for k in args.only.split(",") if k.strip()]
        figs = [f for f in figs if any(f.figure.startswith(k) for k in keys)]
        if not figs:
            print(f"grainca.reproduce: error: no figure matches --only {args.only}", file=sys.stderr)
            return 2
    if args.estimate:
        print(f"estimating the {'quick' if args.quick else 'full'} run ({args.budget:g} s per member, "
              f"threads = {args.threads}):")
        estimate(figs, budget=args.budget, threads=args.threads, jobs=args.jobs)
        return 0

    out = args.out or os.path.join("out", "paper-quick" if args.quick else "paper")
    os.makedirs(os.path.join(out, "data"), exist_ok=True)
    n_runs = sum(len(r) for f in figs for r in f.members)
    start = time.perf_counter()
    meta_path = os.path.join(out, "data", "_run.pkl")
    if args.replot:
        results = {}
        for f in figs:
            saved = os.path.join(out, "data", f.figure + ".pkl")
            with open(saved, "rb") as fh:
                results[f.figure] = pickle.load(fh)
            if not all(isinstance(r, Run) for rr in results[f.figure].values() for r in rr):
                print(f"grainca.reproduce: error: {saved} holds the untyped results of an older grainca: "
                      "run without --replot", file=sys.stderr)
                return 2
        meta = {}
        if os.path.isfile(meta_path):
            with open(meta_path, "rb") as fh:
                meta = pickle.load(fh)
            start -= meta.get("wall", 0.0)   # report the run's wall time, not the replot's
        # The figures and report say which engine made the numbers: the run's, not this process's.
        rec = meta.get("provenance")
        if rec is None:
            print(f"grainca.reproduce: error: {meta_path} does not say which engine made the saved data "
                  "(an older grainca): run without --replot", file=sys.stderr)
            return 2
    else:
        print(f"grainca.reproduce: {len(figs)} figures, {n_runs} runs, {args.jobs} processes"
              f"{' (quick)' if args.quick else ''} -> {out}", file=sys.stderr)
        try:
            results = run_figures(figs, jobs=args.jobs, threads=args.threads, quick=args.quick)
        except BrokenProcessPool as e:
            print(f"grainca.reproduce: error: a worker process died ({e}); can it import grainca?", file=sys.stderr)
            return 1
        for f in figs:
            with open(os.path.join(out, "data", f.figure + ".pkl"), "wb") as fh:
                pickle.dump(results.get(f.figure, {}), fh)
        # The command that regenerates these files: this one, without --replot's redraw.
        rec = provenance.record(provenance.command("python -m grainca.reproduce",
                                                   [a for a in (sys.argv[1:] if argv is None else argv)
                                                    if a != "--replot"]))
        with open(meta_path, "wb") as fh:
            pickle.dump({"wall": time.perf_counter() - start, "jobs": args.jobs, "provenance": rec}, fh)
    wall = time.perf_counter() - start
    pngs = []
    for f in figs:
        res = results.get(f.figure, {})
        if paper.failures(res):
            continue
        written = paper.plot(f, res, os.path.join(out, f.figure + ".png"), quick=args.quick)
        # Each figure's numbers beside its PNGs, and the PNGs pointing at them.
        data = provenance.write_json(os.path.join(out, f.figure + ".json"),
                                     {"figure": f.figure, "title": f.title, "figure_file": os.path.relpath(f.path),
                                      "quick": args.quick, "members": res}, rec, indent=None)
        for png in written:
            provenance.stamp_png(png, rec, data=os.path.basename(data))
        pngs += written
    report = paper.write_report(figs, results, os.path.join(out, "report.md"), rec, quick=args.quick, wall=wall,
                                jobs=args.jobs, replot=args.replot)
    print(f"wrote {len(pngs)} figures and {report} in {_fmt_time(wall)}", file=sys.stderr)
    failed = [f.figure for f in figs if paper.failures(results.get(f.figure, {}))]
    if failed:
        print(f"grainca.reproduce: runs failed in {', '.join(failed)} (see report.md)", file=sys.stderr)
        return 1
    return 0
