"""python -m grainca SCENE.toml [-o DIR]: run a scene from Python, save its row-mean
history and final lattice (NumPy .npz) and a figure (.png), and say what it did."""

from __future__ import annotations

import argparse
import math
import os
import sys
import time

import numpy as np

from . import Simulation, __version__, figures


def _progress_line(sim, start, end_time):
    def report(steps, t):
        wall = time.perf_counter() - start
        nz, nx = sim.lattice.shape
        rate = steps * nz * nx / wall if wall > 0 else 0.0
        eta = (end_time - t) / t * wall if t > 0 and end_time else float("nan")
        sys.stderr.write(f"\r  step {steps:>8d}  t = {t:9.4f}  {rate / 1e6:7.1f} M cell-updates/s  ETA {eta:6.1f} s ")
        sys.stderr.flush()
    return report


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m grainca", description=__doc__)
    p.add_argument("scene", help="TOML scene file (docs/scenes.md)")
    p.add_argument("-o", "--out", default="out", help="output folder (default: out)")
    p.add_argument("--threads", type=int, default=None, help="OpenMP threads (default: all)")
    p.add_argument("--records", type=int, default=100,
                   help="row-mean records over the run when the scene's [output] every is not set")
    p.add_argument("--model", choices=("ca", "continuum"), default="ca",
                   help="ca (the engine) or continuum (grainca.continuum.solve, docs/continuum.md); "
                        "the continuum writes OUT/NAME.h5 in the engine's layout")
    p.add_argument("--form", choices=("ca", "paper"), default="ca", help="the continuum's closure (--model continuum)")
    p.add_argument("--version", action="version", version=f"grainca {__version__}")
    args = p.parse_args(argv)
    if args.model == "continuum":
        return _continuum(args)

    try:
        sim = Simulation(args.scene, threads=args.threads)
    except (ValueError, FileNotFoundError) as e:
        print(f"grainca: error: {e}", file=sys.stderr)
        return 2
    sc = sim.scene
    name = os.path.splitext(os.path.basename(args.scene))[0]
    os.makedirs(args.out, exist_ok=True)
    end = sc["time"].get("end")
    rules = [r for r in ("comminution", "segregation", "mixing") if r in sc] or ["none"]
    nz, nx = sc["lattice"]["nz"], sc["lattice"]["nx"]
    print(f"grainca {__version__}: {args.scene}: {nz} x {nx} cells, rules: {', '.join(rules)}, "
          f"dt = {sc['time']['dt']}, threads = {sim.threads}")

    start = time.perf_counter()
    report = _progress_line(sim, start, end) if sys.stderr.isatty() else None
    times, means = [sim.time], [sim.row_mean()]
    if "cycles" in sc:
        for _ in range(sc["cycles"]["count"]):
            before = sim.cycles_done
            sim.run(cycles=1, progress=report)
            times.append(sim.cycles_done), means.append(sim.row_mean())
            if sim.cycles_done == before:
                break
        time_label = "cycle"
    else:
        every = sc.get("output", {}).get("every") or end / max(1, args.records)
        t = 0.0
        while sim.time < end - 1e-12 and not sim.absorbing():
            t = min(end, t + every)
            sim.run(until=t, progress=report)
            times.append(sim.time), means.append(sim.row_mean())
        time_label = "t"
    wall = time.perf_counter() - start
    if report:
        sys.stderr.write("\n")

    z = (np.arange(nz) + 0.5) / nz
    data = os.path.join(args.out, name + ".npz")
    tmp = data + ".part.npz"
    np.savez_compressed(tmp, time=np.array(times), z=z, mean_size=np.array(means), lattice=sim.lattice,
                        scene=sim.scene_text)
    os.replace(tmp, data)
    png = figures.row_mean_and_gradings(np.array(times), z, np.array(means), sim.lattice,
                                        os.path.join(args.out, name + ".png"), title=f"{name} ({time_label})")
    updates = sim.steps * nz * nx
    print(f"ran {sim.steps} steps to t = {sim.time:g} in {wall:.1f} s "
          f"({updates / wall / 1e6:.1f} M cell-updates/s): {sim.crushes} crushes, "
          f"{sim.segregation_swaps} segregation swaps, {sim.mixing_swaps} mixing swaps"
          + (f", {sim.cycles_done} cycles" if "cycles" in sc else "")
          + (" (absorbing state reached)" if sim.absorbing() else ""))
    m = sim.row_mean()
    print(f"row mean size: bottom {m[0]:.4g}, middle {m[nz // 2]:.4g}, top {m[-1]:.4g}")
    print(f"wrote {data} and {png}")
    return 0


def _continuum(args) -> int:
    from . import continuum, load_scene
    try:
        sc = load_scene(args.scene)
        end = sc["time"].get("end")
        if end is None:
            raise ValueError("the continuum cannot express this scene: [cycles] has no end time")
        every = sc.get("output", {}).get("every") or end / max(1, args.records)
        n = int(math.floor(end / every + 1e-9))
        times = np.unique(np.concatenate([[0.0], np.arange(1, n + 1) * every, [end]]))
        start = time.perf_counter()
        res = continuum.solve(sc, times[times <= end], form=args.form)
    except (ValueError, FileNotFoundError) as e:
        print(f"grainca: error: {e}", file=sys.stderr)
        return 2
    name = os.path.splitext(os.path.basename(args.scene))[0]
    os.makedirs(args.out, exist_ok=True)
    path = res.write(os.path.join(args.out, name + ".h5"))
    m = res.mean_size[-1]
    print(f"grainca {__version__}: {args.scene}: continuum (form = {args.form}), {res.z.size} rows, "
          f"{res.sizes.size} size classes, to t = {res.t[-1]:g} in {time.perf_counter() - start:.2f} s")
    print(f"row mean size: bottom {m[0]:.4g}, middle {m[m.size // 2]:.4g}, top {m[-1]:.4g}")
    print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
