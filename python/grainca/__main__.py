"""python -m grainca: run a scene to its output file and draw it, or draw any grainca file.

  python -m grainca SCENE.toml [-o DIR]       run the scene to DIR/NAME.h5 (the file
                                              `grainca run` writes, bit for bit, with its
                                              checkpoints) and draw DIR/NAME.png
  python -m grainca plot FILE [-o DIR]        the standard figures of a grainca file: a
                                              run's output, an unfinished run, a snapshot
                                              file or a sweep's index (grainca.figures)
  python -m grainca fit SCENE OBSERVED --param KEY=LO:HI ... [-o DIR]
                                              fit the scene's coefficients to observations
                                              (grainca.fit, docs/fitting.md)

Run again after Ctrl-C, SIGTERM or SIGHUP (exit code 3) to continue from the checkpoint;
a finished file of the same scene is not run again, only drawn. ``--model continuum``
solves the scene with grainca.continuum.solve instead and writes the same layout
(docs/continuum.md).

Exit codes as the executable's (docs/output.md): 0 done, 1 failed (a full disk: one line,
nothing half-written), 2 bad input (a bad scene, a damaged or hostile file: one line), 3
interrupted with a checkpoint written. Interrupted where there is nothing to checkpoint
(while Python starts, draws or fits): one line, 128 + the signal (130 for Ctrl-C), and
no half-written file.
"""

from __future__ import annotations

import argparse
import os
import signal
import sys
import threading
import time
import warnings

from . import __version__

from ._cli import EXIT_DONE, EXIT_FAILED, EXIT_INTERRUPTED
from ._cli import Parser as _Parser
from ._cli import error as _error


def _failed(e: OSError) -> int:
    """A write that failed (a full disk): one line, exit 1 (_durable's OSError names the file)."""
    return _error(e.strerror or e, EXIT_FAILED)


class _Stopped(BaseException):
    """SIGTERM or SIGHUP to a front end, raised where Python is (a BaseException, as
    KeyboardInterrupt, so that no ``except Exception`` swallows it): a file being
    written is removed on the way out (_durable), and the front end ends in one line.
    During a run grainca.run passes the signal on first and raises this once the
    executable has written its checkpoint."""

    def __init__(self, signum: int):
        super().__init__(signum)
        self.signum = signum


def _stop(signum, frame):
    raise _Stopped(signum)


_STOP_SIGNALS = tuple(getattr(signal, n) for n in ("SIGTERM", "SIGHUP") if hasattr(signal, n))


def _interrupted(code: int, what: str = "") -> int:
    print(f"grainca: interrupted{what}", file=sys.stderr)
    return code


def _depths(text: str):
    try:
        d = tuple(float(x) for x in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"depths are numbers separated by commas (got {text!r})") from None
    if not d or any(not 0 <= x <= 1 for x in d):
        raise argparse.ArgumentTypeError(f"depths are heights z / H in [0, 1] (got {text!r})")
    return d


def plot_main(argv) -> int:
    from . import figures

    p = _Parser(prog="python -m grainca plot", description="The standard figures of a grainca file "
                "(a run's output, an unfinished run, a snapshot file, a sweep's index) as PNGs.")
    p.add_argument("file", help="OUT.h5 (finished or unfinished), OUT.h5.run/, a snapshot_NNNNNN.h5 or a sweep's index.h5")
    p.add_argument("-o", "--out", default=None, help="output folder (default: the file's folder)")
    p.add_argument("--depths", type=_depths, default=figures.DEPTHS,
                   help="heights z / H of the grading panels, comma-separated (default: 0.9,0.5,0.1)")
    p.add_argument("--animate", nargs="?", const="gif", choices=("gif", "mp4"), default=None,
                   help="also an animation of the snapshots: gif (Pillow; the default) or mp4 (needs ffmpeg)")
    args = p.parse_args(argv)
    out_dir = args.out or os.path.dirname(os.path.abspath(args.file.rstrip("/")))
    try:
        written = figures.plot(args.file, out_dir, depths=args.depths, animate_to=args.animate)
    except (ValueError, FileNotFoundError) as e:   # not grainca's, damaged, hostile
        return _error(e)
    except OSError as e:   # a figure that cannot be written (a full disk): none is left half-written
        return _failed(e)
    for w in written:
        print(f"wrote {w}")
    return EXIT_DONE


def run_main(argv) -> int:
    from . import figures, io, runs
    from .scene import load_scene, rules_on

    p = _Parser(prog="python -m grainca", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("scene", help="TOML scene file (docs/scenes.md)")
    p.add_argument("-o", "--out", default="out", help="output folder (default: out)")
    p.add_argument("--threads", type=int, default=None, help="OpenMP threads (default: all)")
    p.add_argument("--force", action="store_true", help="run again even if DIR/NAME.h5 exists (replacing it)")
    p.add_argument("--model", choices=("ca", "continuum"), default="ca",
                   help="ca (the engine, default) or continuum (grainca.continuum.solve, docs/continuum.md): "
                        "the same file layout, solved in Python")
    p.add_argument("--form", choices=("ca", "paper"), default="ca", help="the continuum's closure (--model continuum)")
    p.add_argument("--version", action="version", version=f"grainca {__version__}")
    args = p.parse_args(argv)
    if args.model == "continuum":
        return _continuum(args)

    try:
        sc = load_scene(args.scene)
    except (ValueError, FileNotFoundError) as e:
        return _error(e)
    name = os.path.splitext(os.path.basename(args.scene))[0]
    if not os.path.isdir(args.out):
        try:
            os.makedirs(args.out)
        except OSError as e:
            return _error(f"cannot create {args.out}: {e.strerror}")
    data = os.path.join(args.out, name + ".h5")
    png = os.path.join(args.out, name + ".png")
    rules = [r for r, on in rules_on(sc).items() if on] or ["none"]
    nz, nx = sc["lattice"]["nz"], sc["lattice"]["nx"]
    stations = io.stations_of(sc)   # a flow scene's channel ([flow]), 0 for a closed column
    cells = f"{nz} x {nx} cells" if not stations else f"{stations} stations of {nz} x {nx} cells"

    start = time.perf_counter()
    try:
        ran = True
        if os.path.isdir(data + ".run") and not args.force:
            run_scene = os.path.join(data + ".run", "scene.toml")
            if os.path.isfile(run_scene) and io.scene_difference(load_scene(run_scene), sc):
                return _error(f"{data}.run/ holds an unfinished run of another scene "
                              f"({io.scene_difference(load_scene(run_scene), sc)} differs); --force discards it")
            print(f"grainca {__version__}: {data}: resuming the unfinished run in {data}.run/")
            out = runs.resume(data, threads=args.threads)
        elif os.path.exists(data) and not args.force:
            out = io.open(data)
            # Compared as scenes, not as text: a file whose scene text an older grainca wrote is the same scene.
            diff = io.scene_difference(sc, out.scene) or ("time.end" if sc["time"].get("end") != out.scene["time"].get("end")
                                                          else None)
            if out.status != "complete" or diff:
                diff = diff or "time.end"
                return _error(f"{data} holds another scene ({diff} differs); --force replaces it")
            print(f"grainca {__version__}: {data} is complete (the same scene); drawing it")
            ran = False
        else:
            print(f"grainca {__version__}: {args.scene}: {cells}, rules: {', '.join(rules)}, "
                  f"dt = {sc['time']['dt']} -> {data}")
            out = runs.run(args.scene, data, threads=args.threads, force=args.force)
    except ValueError as e:
        return _error(e)
    except (RuntimeError, FileNotFoundError) as e:   # a failed run; no executable installed
        return _error(e, EXIT_FAILED)
    except (KeyboardInterrupt, _Stopped):   # the executable has written its checkpoint
        print(f"grainca: interrupted; checkpoint written; the same command continues: python -m grainca "
              f"{args.scene} -o {args.out}", file=sys.stderr)
        return EXIT_INTERRUPTED
    wall = time.perf_counter() - start
    try:
        figures.overview(out, png)
    except OSError as e:
        return _error(f"{e.strerror} ({data} is complete: python -m grainca plot {data} draws it)", EXIT_FAILED)
    updates = out.steps * nz * nx * max(1, stations)
    speed = f" ({wall:.1f} s, {updates / max(wall, 1e-9) / 1e6:.1f} M cell-updates/s)" if ran else ""
    print(f"t = {out.lattice_time:g} after {out.steps} steps{speed}: {io.events(out.totals)}"
          + (f", {out.cycles_done} cycles" if "cycles" in sc else ""))
    if stations:
        for c in sorted({0, stations - 1}):
            print(f"station {c} (x = {out.station[c]:g}): {_row_means(out.mean_size[-1, c])}")
    else:
        print(_row_means(out.mean_size[-1]))
    print(f"wrote {data} and {png}")
    return EXIT_DONE


def _row_means(m) -> str:
    """The last record's row means in one line: bottom, middle and top of a column; one row's alone."""
    if m.size == 1:
        return f"mean size {m[0]:.4g} (one row)"
    return f"row mean size: bottom {m[0]:.4g}, middle {m[m.size // 2]:.4g}, top {m[-1]:.4g}"


def _continuum(args) -> int:
    """--model continuum: solve at the records the engine would take and write DIR/NAME.h5."""
    from . import _core, continuum, figures, io
    from .scene import load_scene

    try:
        sc = load_scene(args.scene)
        why = continuum.expressible(sc)
        if why:
            raise ValueError(f"the continuum cannot express this scene: {why}")
        dt, end = sc["time"]["dt"], sc["time"]["end"]
        # the engine's schedule (cpp/include/grainca/io/runner.hpp, docs/output.md "Records")
        end_steps = max(1, _core.step_at(end, dt))
        every = sc.get("output", {}).get("every")
        step = max(1, _core.step_at(every, dt)) if every else max(1, end_steps // 100)
        steps = sorted(set(list(range(0, end_steps, step)) + [end_steps]))
        name = os.path.splitext(os.path.basename(args.scene))[0]
        if args.form != "ca":  # each form its own file, so both can sit in one folder
            name += f"_{args.form}"
        data = os.path.join(args.out, name + ".h5")
        if os.path.exists(data) and not args.force:
            raise ValueError(f"{data} exists; --force replaces it")
        os.makedirs(args.out, exist_ok=True)
        start = time.perf_counter()
        res = continuum.solve(sc, [k * dt for k in steps], form=args.form)
    except (ValueError, FileNotFoundError) as e:
        return _error(e)
    except OSError as e:
        return _error(f"cannot create {args.out}: {e.strerror}")
    wall = time.perf_counter() - start
    png = os.path.join(args.out, name + ".png")
    try:
        res.write(data)
    except OSError as e:   # a full disk: written aside, so no half file is left
        return _failed(e)
    try:
        figures.overview(io.open(data), png)
    except OSError as e:
        return _error(f"{e.strerror} ({data} is complete: python -m grainca plot {data} draws it)", EXIT_FAILED)
    print(f"grainca {__version__}: {args.scene}: continuum (form = {args.form}), {res.z.size} rows, "
          f"{res.sizes.size} size classes, t = {res.t[-1]:g} in {wall:.2f} s")
    if res.station is not None:   # a channel: its first and last stations, as a run's
        for c in sorted({0, res.station.size - 1}):
            print(f"station {c} (x = {res.station[c]:g}): {_row_means(res.mean_size[-1, c])}")
    else:
        print(_row_means(res.mean_size[-1]))
    print(f"wrote {data} and {png}")
    return EXIT_DONE


COMMANDS = ("plot", "fit")


def _warning_line(message, category, filename, lineno, file=None, line=None):
    """A warning as one line, as the executable's (``grainca: warning: ...``)."""
    from .io import CheckpointWarning

    what = "" if issubclass(category, CheckpointWarning) else f"{category.__name__}: "
    print(f"grainca: warning: {what}{' '.join(str(message).split())}", file=sys.stderr)


def main(argv=None) -> int:
    from .io import CheckpointWarning

    argv = sys.argv[1:] if argv is None else list(argv)
    if argv and argv[0] not in COMMANDS and not argv[0].startswith("-") and not os.path.exists(argv[0]):
        import difflib

        close = difflib.get_close_matches(argv[0], COMMANDS, n=1, cutoff=0.5)
        if close and not argv[0].endswith(".toml"):
            return _error(f"unknown command {argv[0]!r} (did you mean {close[0]}?); a scene is a TOML file "
                          f"(see python -m grainca --help)")
    previous = {}
    if threading.current_thread() is threading.main_thread():
        for sig in _STOP_SIGNALS:   # a handler the caller installed (or an ignored signal) stays
            if signal.getsignal(sig) is signal.SIG_DFL:
                previous[sig] = signal.signal(sig, _stop)
    try:
        with warnings.catch_warnings():
            warnings.showwarning = _warning_line
            warnings.simplefilter("always", CheckpointWarning)   # what the command tells, not an error
            if argv and argv[0] == "plot":
                return plot_main(argv[1:])
            if argv and argv[0] == "fit":      # its own module (docs/fitting.md)
                from . import fit_cli

                return fit_cli.main(argv[1:])
            return run_main(argv)
    except KeyboardInterrupt:   # not in a run (one stops at a checkpoint, exit 3): nothing to keep
        return _interrupted(128 + signal.SIGINT)
    except _Stopped as e:
        return _interrupted(128 + e.signum, f" by {signal.Signals(e.signum).name}")
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)


if __name__ == "__main__":
    sys.exit(main())
