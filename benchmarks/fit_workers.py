"""What ``grainca.fit(..., workers=N)`` buys in wall time: issue 27's held-out case (the
"segregation+mixing at 40 x 1000" case of tools/fit_recovery.py: k_s and D of a 40 x 1000
model, observations to t = 4 from data at N_x = 4000), fitted on 1 and on 2 workers in
turn (A B A B ...) in one process, so that both see the same machine.

    python benchmarks/fit_workers.py [--pairs 2] [--workers 1 2] [--data-seed 101]
    python benchmarks/fit_workers.py --package /tmp/old --workers 1   # another build's python package

Prints, per fit, the wall time, the process's CPU time over it (its own threads; the
engine runs in-process), the CA runs, and whether the answer is the first fit's to the
last bit (it must be: docs/fitting.md, "On several cores"); then the wall-time ratio of
each pair. Ratios within this run only: the load average is printed beside them. Not a
test: it asserts nothing but prints what differs.
"""

from __future__ import annotations

import argparse
import copy
import inspect
import os
import platform
import sys
import time

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
# --package DIR: that directory's grainca (an older build, pip install --target DIR), for
# a before-and-after in turn; set before grainca is first imported.
if "--package" in sys.argv[1:-1]:
    sys.path.insert(0, sys.argv[sys.argv.index("--package") + 1])
import grainca  # noqa: E402

sys.path.insert(0, os.path.join(os.path.dirname(HERE), "tools"))
try:
    from grainca import provenance  # noqa: E402,F401
except ImportError:
    # A build from before provenance (issue 28): fit_recovery imports it only to stamp
    # what it writes, which this program does not ask of it.
    import types

    sys.modules["grainca.provenance"] = grainca.provenance = types.ModuleType("grainca.provenance")
import fit_recovery  # noqa: E402  (the case's one definition)

CASE = "segregation+mixing at 40 x 1000"


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--pairs", type=int, default=2)
    ap.add_argument("--workers", type=int, nargs="+", default=[1, 2])
    ap.add_argument("--data-seed", type=int, default=101)
    ap.add_argument("--package", default=None, help="a directory holding another build's grainca package")
    a = ap.parse_args(argv)
    parallel = "workers" in inspect.signature(grainca.fit).parameters   # before 0.3.0's fit: one worker
    scene, params, start, times, sizes = fit_recovery.CASES[CASE]
    s = a.data_seed - 100
    obs = fit_recovery.synthetic(scene, a.data_seed, 4 * scene["lattice"]["nx"], times, sizes)
    base = copy.deepcopy(scene)
    for k, v in start.items():
        base[k.split(".")[0]][k.split(".")[1]] = v
    provenance = grainca.provenance
    if hasattr(provenance, "record"):
        rec = provenance.record(provenance.command("python benchmarks/fit_workers.py", argv))
        who = f"{provenance.cpu()}, grainca {rec['grainca']} ({rec['commit'][:7]})"
    else:   # a build from before provenance (issue 28)
        who = f"{platform.processor() or platform.machine()}, grainca {grainca.__version__} from {a.package}"
    print(f"{CASE}, data seed {a.data_seed}, model seed {1000 * s}; {who}")
    print("| fit | workers | wall s | CPU s | CA runs | load average | answer |")
    print("|---|---|---|---|---|---|---|")
    first, walls = None, {w: [] for w in a.workers}
    k = 0
    for _ in range(a.pairs):
        for w in a.workers:
            k += 1
            load = os.getloadavg()[0]
            t0, c0 = time.perf_counter(), time.process_time()
            extra = {"workers": w} if parallel else {}
            if w != 1 and not parallel:
                sys.exit(f"fit_workers: this grainca's fit ({grainca.__file__}) has no workers")
            res = grainca.fit(base, obs, params, seeds=[1000 * s], **extra)
            wall, cpu = time.perf_counter() - t0, time.process_time() - c0
            answer = (res.values, res.uncertainty, fit_recovery.ca_runs(res))
            if first is None:
                first, same = answer, "the first"
            else:
                same = "the same bits" if all(np.array_equal(x[q], y[q]) for x, y in zip(answer[:2], first[:2])
                                              for q in x) and answer[2] == first[2] else "DIFFERS"
            walls[w].append(wall)
            print(f"| {k} | {w} | {wall:.1f} | {cpu:.1f} | {answer[2]} | {load:.2f} | {same} |", flush=True)
    ref = a.workers[0]
    for w in a.workers[1:]:
        ratios = [x / y for x, y in zip(walls[w], walls[ref])]
        print(f"wall on {w} workers / on {ref}, pair by pair: " + ", ".join(f"{r:.2f}" for r in ratios)
              + f" (machine {platform.node()})")


if __name__ == "__main__":
    main()
