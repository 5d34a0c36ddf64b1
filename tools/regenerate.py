#!/usr/bin/env python3
"""Regenerate every artefact the documentation quotes, with the installed engine.

    python tools/regenerate.py                  # every generator, in order
    python tools/regenerate.py --only paper     # one (or several: --only accuracy,continuum)
    python tools/regenerate.py --list           # the generators, their commands and outputs

ARTEFACTS below is the one list of what a program generates for the documentation: each
generator's command (run from the repository's root with this Python) and the files, and
generated sections of hand-written pages, it writes. docs/README.md describes each with
its cost on this project's machine; tests/python/test_provenance.py opens every output
named here and fails when one was not made by this version of grainca (its provenance,
grainca.provenance), so after the version is raised (ARCHITECTURE.md: whenever the bits of
a seeded run change) the test stays red until this has been run and its outputs committed.

Before it runs anything it checks that the installed engine was built from this
checkout's engine as it is now (the build's commit, grainca._core.build_commit, against
the checkout's HEAD and working tree): artefacts from a stale build would carry a commit
that is not the engine they describe. --allow-stale-build runs anyway.

Each generator's output goes to out/regenerate/NAME.log; one line says when each starts
and ends, with its wall time, and whether every output it owns now carries the current
version's provenance. The last line is the total.
"""

from __future__ import annotations

import argparse
import fnmatch
import glob
import os
import subprocess
import sys
import time
from dataclasses import dataclass, field
from typing import List, Optional, Tuple

ROOT = os.path.abspath(os.path.join(os.path.dirname(__file__), ".."))
LOGS = os.path.join(ROOT, "out", "regenerate")
# What the engine is made of, for the stale-build check (cmake/build_commit.cmake's list).
ENGINE_PATHS = ["cpp", "python", "CMakeLists.txt", "pyproject.toml", "cmake", ":(exclude)python/grainca/data"]


@dataclass(frozen=True)
class Output:
    """A file (or a glob of files) a generator writes, or a generated section of a page."""
    path: str                        # from the repository's root; may hold * (at least one file must match)
    section: Optional[str] = None    # the generated section's key in a Markdown page

    def files(self) -> List[str]:
        return sorted(glob.glob(os.path.join(ROOT, self.path)))

    def __str__(self) -> str:
        return self.path + (f" (section {self.section})" if self.section else "")


@dataclass(frozen=True)
class Generator:
    name: str
    command: Tuple[str, ...]         # after "python"
    outputs: Tuple[Output, ...]
    doc: str                         # what it measures, for --list
    before: Tuple[Tuple[str, ...], ...] = field(default=())   # commands to run first (a build it needs)

    def shell(self) -> str:
        return "python " + " ".join(self.command)


# In order of cost, the cheapest first (docs/README.md): a failure shows early, and a run
# stopped part-way has done the most generators.
ARTEFACTS: Tuple[Generator, ...] = (
    Generator("continuum-speed", ("tools/continuum_speed.py",),
              (Output("docs/accuracy/continuum_speed.json"), Output("docs/accuracy.md", "tools/continuum_speed.py")),
              "the 50-row polydisperse solve: continuum against CA, interleaved repeats (docs/accuracy.md)"),
    Generator("continuum", ("tools/continuum_vs_ca.py",),
              (Output("docs/continuum/results.json"), Output("docs/continuum.md", "tools/continuum_vs_ca.py")),
              "the continuum model against the CA (docs/continuum.md section 12)"),
    Generator("flow", ("tools/flow_vs_continuum.py",),
              (Output("docs/flow/results.json"), Output("docs/flow/accuracy_cost.png")),
              "a flowing channel's CA against the continuum with advection, accuracy against cost (docs/flow.md)"),
    Generator("benchmarks", ("benchmarks/run.py",),
              (Output("benchmarks/results.json"), Output("docs/performance.md", "benchmarks/run.py")),
              "cell-updates per second against the memory and Philox limits and NumPy (docs/performance.md)"),
    Generator("mpi", ("benchmarks/mpi_scaling.py", "--reps", "5"),
              (Output("benchmarks/mpi_results.json"), Output("docs/hpc.md", "benchmarks/mpi_scaling.py")),
              "strong, weak and thread scaling of one lattice over MPI ranks (docs/hpc.md)",
              # the MPI build tools/test.sh makes (same folder, generator and options: one build)
              before=(("cmake", "-S", ".", "-B", "build/mpi", "-G", "Ninja", "-DCMAKE_BUILD_TYPE=Release",
                       "-DGRAINCA_MPI=ON", "-DGRAINCA_TESTS=OFF"),
                      ("cmake", "--build", "build/mpi"))),
    Generator("substeps", ("tools/substeps_study.py", "all"),
              (Output("docs/accuracy/substeps_*.json"), Output("docs/accuracy/substeps_*.png"),
               Output("docs/accuracy.md", "tools/substeps_study.py coupled"),
               Output("docs/accuracy.md", "tools/substeps_study.py fig16"),
               Output("docs/accuracy.md", "tools/substeps_study.py default"),
               Output("docs/accuracy.md", "tools/substeps_study.py fig16-band"),
               Output("docs/accuracy.md", "tools/substeps_study.py ks3")),
              "segregation sub-steps against fixed small steps on long coupled runs (docs/accuracy.md)"),
    Generator("fitting", ("tools/fit_recovery.py",),
              (Output("docs/fitting/recovery.json"), Output("docs/fitting/fig14_fit.png")),
              "grainca.fit's recovery of known coefficients and the worked example (docs/fitting.md)"),
    Generator("accuracy", ("tools/accuracy.py", "--all"),
              (Output("python/grainca/data/accuracy.json"), Output("docs/accuracy/pareto_*.png"),
               Output("docs/accuracy/ca_convergence.png"), Output("docs/accuracy/stability*.png"),
               Output("docs/accuracy.md", "tools/accuracy.py")),
              "convergence, cost and stability of the CA and the continuum solvers; grainca.advise's table"),
    Generator("paper", ("-m", "grainca.reproduce", "-o", "docs/paper"),
              # each figure's numbers (fig*.json, 4-7 MB each at full size) are written beside the
              # PNGs but not tracked (.gitignore): the report and the PNGs carry the provenance
              (Output("docs/paper/report.md"), Output("docs/paper/fig*.png")),
              "the paper's figures and report, every member with three seeds (docs/paper)"),
)


def by_name(names: str) -> List[Generator]:
    known = {g.name: g for g in ARTEFACTS}
    chosen = [n.strip() for n in names.split(",") if n.strip()]
    unknown = [n for n in chosen if n not in known]
    if unknown:
        raise ValueError(f"no generator {', '.join(map(repr, unknown))} (there are {', '.join(known)})")
    return [g for g in ARTEFACTS if g.name in chosen]


def is_artefact(path: str) -> bool:
    """Whether a file is one of ARTEFACTS' outputs (tracked, so present in every clone)."""
    path = os.path.abspath(path)
    return any(out.section is None and fnmatch.fnmatch(path, os.path.join(ROOT, out.path))
               for gen in ARTEFACTS for out in gen.outputs)


def output_problems(out: Output) -> List[str]:
    """What is wrong with the provenance of an output: the provenance test's check."""
    from grainca import provenance

    files = out.files()
    if not files:
        return [f"{out.path}: no such file"]
    found = []
    for path in files:
        rel = os.path.relpath(path, ROOT)
        try:
            recs = provenance.read(path, out.section)
        except (OSError, ValueError) as e:
            found.append(str(e))
            continue
        if not recs:
            found.append(f"{rel}{f' (section {out.section})' if out.section else ''}: records no provenance")
        found += [f"{rel}: {p}" for rec in recs for p in provenance.problems(rec)]
        if path.endswith(".png") and recs and recs[0].get("data"):
            # the figure's data: beside it or from the root, made by the same run
            data = os.path.join(os.path.dirname(path), recs[0]["data"])
            data = data if os.path.isfile(data) else os.path.join(ROOT, recs[0]["data"])
            if not os.path.isfile(data):
                # a figure's data that is itself an artefact (accuracy.json) must be there;
                # one that is only a run's output (the paper's fig*.json, not tracked) is
                # absent from a clone and checked only where a run has left it
                if is_artefact(data):
                    found.append(f"{rel}: its data {recs[0]['data']} is missing")
            elif provenance.read(data) != [{k: recs[0][k] for k in provenance.FIELDS}]:
                found.append(f"{rel}: its data {recs[0]['data']} is from another run")
    return found


def stale_build() -> Optional[str]:
    """Why the installed engine is not this checkout's engine, or None when it is."""
    from grainca import provenance

    built = provenance.engine_commit()
    if built == provenance.UNKNOWN:
        return "the installed engine was not built from a git checkout (commit unknown)"
    if built.endswith("-dirty"):
        return f"the installed engine was built with uncommitted engine changes ({built}): commit, then reinstall"

    def git(*args):
        return subprocess.run(["git", "-C", ROOT, *args], capture_output=True, text=True)

    if git("cat-file", "-e", f"{built}^{{commit}}").returncode != 0:
        return f"the installed engine's commit {built} is not in this checkout"
    changed = git("diff", "--name-only", built, "--", *ENGINE_PATHS)
    if changed.returncode != 0:
        return f"cannot compare the installed engine's commit {built} with this checkout: {changed.stderr.strip()}"
    if changed.stdout.strip():
        files = changed.stdout.split()
        return (f"the engine changed since the installed build ({built[:12]}): {', '.join(files[:5])}"
                f"{' ...' if len(files) > 5 else ''}; reinstall (pip install .)")
    return None


def run(gen: Generator, python: str, log: str) -> int:
    with open(log, "w", encoding="utf-8") as f:
        for cmd in gen.before + ((python,) + gen.command,):
            f.write(f"$ {' '.join(cmd)}\n")
            f.flush()
            code = subprocess.run(cmd, cwd=ROOT, stdout=f, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL).returncode
            if code:
                return code
    return 0


def fmt(seconds: float) -> str:
    s = int(round(seconds))
    return f"{s // 3600}:{s % 3600 // 60:02d}:{s % 60:02d}"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--only", help="comma-separated generators (--list names them)")
    ap.add_argument("--list", action="store_true", help="list the generators, their commands and outputs; run nothing")
    ap.add_argument("--allow-stale-build", action="store_true",
                    help="run even when the installed engine is not this checkout's (its artefacts then say so)")
    args = ap.parse_args(argv)
    try:
        gens = by_name(args.only) if args.only else list(ARTEFACTS)
    except ValueError as e:
        print(f"regenerate.py: error: {e}", file=sys.stderr)
        return 2
    if args.list:
        for g in gens:
            print(f"{g.name}: {g.shell()}\n    {g.doc}")
            for c in g.before:
                print(f"    first: {' '.join(c)}")
            for o in g.outputs:
                print(f"    -> {o}")
        return 0
    import grainca

    why = stale_build()
    if why and not args.allow_stale_build:
        print(f"regenerate.py: error: {why} (--allow-stale-build runs anyway)", file=sys.stderr)
        return 2
    os.makedirs(LOGS, exist_ok=True)
    print(f"regenerate.py: {len(gens)} generator(s) with grainca {grainca.__version__} "
          f"(engine commit {grainca._core.build_commit}), logs in {os.path.relpath(LOGS, ROOT)}/", flush=True)
    start = time.perf_counter()
    failed, walls = [], {}
    for k, g in enumerate(gens, 1):
        log = os.path.join(LOGS, f"{g.name}.log")
        print(f"[{k}/{len(gens)}] {time.strftime('%H:%M:%S')} {g.name}: {g.shell()}", flush=True)
        t0 = time.perf_counter()
        code = run(g, sys.executable, log)
        walls[g.name] = time.perf_counter() - t0
        bad = [p for o in g.outputs for p in output_problems(o)]
        if code or bad:
            failed.append(g.name)
        state = f"FAILED (exit {code})" if code else ("done, but: " + "; ".join(bad[:3]) if bad else "done")
        print(f"[{k}/{len(gens)}] {g.name}: {state} in {fmt(walls[g.name])}"
              f"{'' if not (code or bad) else f' (log: {os.path.relpath(log, ROOT)})'}", flush=True)
    total = time.perf_counter() - start
    print(f"regenerate.py: total {fmt(total)} ("
          + ", ".join(f"{n} {fmt(w)}" for n, w in walls.items()) + ")"
          + (f"; FAILED: {', '.join(failed)}" if failed else "; every output carries this version's provenance"),
          flush=True)
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
