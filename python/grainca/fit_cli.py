"""python -m grainca fit SCENE OBSERVED --param KEY=LO:HI ... [-o DIR]: fit a scene's
coefficients to observations (docs/fitting.md) and write the fitted scene (TOML), a
figure of the data against the fitted model (PNG) and the result (JSON)."""

from __future__ import annotations

import argparse
import json
import math
import os
import sys

from . import __version__
from ._cli import EXIT_FAILED, Parser, error


def _param(text: str):
    key, sep, bounds = text.partition("=")
    lo, sep2, hi = bounds.partition(":")
    if not sep or not sep2 or not key:
        raise argparse.ArgumentTypeError(f"--param {text!r}: write KEY=LO:HI, e.g. segregation.k_s=0.2:5")
    try:
        return key.strip(), (float(lo), float(hi))
    except ValueError:
        raise argparse.ArgumentTypeError(f"--param {text!r}: LO and HI must be numbers") from None


def _seeds(text: str):
    try:
        return [int(s) for s in text.split(",") if s.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(f"--seeds {text!r}: a comma-separated list of integers") from None


def _finite(x):
    return x if isinstance(x, float) and math.isfinite(x) else None


def main(argv=None) -> int:
    p = Parser(prog="python -m grainca fit", description=__doc__)
    p.add_argument("scene", help="the base TOML scene (docs/scenes.md)")
    p.add_argument("observed", help="observations: a grainca output file (.h5) or an .npz with time, z, "
                                    "mean_size (and optionally cdf or grading with size)")
    p.add_argument("--param", action="append", type=_param, required=True, metavar="KEY=LO:HI",
                   help="a coefficient to fit and its bounds, e.g. segregation.k_s=0.2:5 (repeat for more)")
    p.add_argument("-o", "--out", default="out", help="output folder (default: out)")
    p.add_argument("--model", choices=("auto", "ca", "continuum"), default="auto",
                   help="auto: the continuum only where its measured difference from the CA at its fitted values "
                        "is within the tolerance, else the CA (docs/fitting.md)")
    p.add_argument("--tolerance", type=float, default=None,
                   help="auto: the relative L1 error of sbar the continuum must meet against the CA (default: "
                        "the tolerance implied by the data's noise)")
    p.add_argument("--check-seeds", type=int, default=8,
                   help="CA runs of the continuum's check (default 8; 0 with --model continuum omits it)")
    p.add_argument("--seeds", type=_seeds, default=None, help="the CA's seeds, e.g. 1,2 (default: the scene's)")
    p.add_argument("--bootstrap", type=int, default=4, help="CA: fits with fresh seeds for the seed term (default 4)")
    p.add_argument("--use", default=None, help="mean_size, grading or mean_size,grading (default: see docs)")
    p.add_argument("--threads", type=int, default=1, help="OpenMP threads of each CA run (default 1)")
    p.add_argument("--workers", type=int, default=None,
                   help="CA runs at once, the bootstrap's re-fits and the check's (default: the CPUs this process "
                        "may use; the result does not depend on it)")
    p.add_argument("--version", action="version", version=f"grainca {__version__}")
    args = p.parse_args(argv)

    from .fitting import fit

    params = {}
    for key, bounds in args.param:
        if key in params:
            return error(f"--param {key} is given twice")
        params[key] = bounds
    try:
        res = fit(args.scene, args.observed, params, model=args.model, seeds=args.seeds, bootstrap=args.bootstrap,
                  use=args.use.split(",") if args.use else None, threads=args.threads, tolerance=args.tolerance,
                  check_seeds=args.check_seeds, workers=args.workers)
    except (ValueError, FileNotFoundError, TypeError) as e:
        return error(e)
    name = os.path.splitext(os.path.basename(args.scene))[0] + "_fit"
    toml, png, js = (os.path.join(args.out, name + ext) for ext in (".toml", ".png", ".json"))
    try:
        write_outputs(res, summary(res, args), toml, png, js)
    except OSError as e:   # a full disk, a folder that cannot be made: nothing of the three is left
        return error(e.strerror or e, EXIT_FAILED)
    print(res)
    print(f"wrote {toml}, {png} and {js}")
    return 0


def write_outputs(res, summary: dict, toml: str, png: str, js: str) -> None:
    """The fitted scene, the figure and the summary, all or none: each is written aside
    and the three are renamed into place only once all are whole (grainca._durable).
    Raises OSError naming the file that could not be written."""
    from . import _durable

    folder = os.path.dirname(toml) or "."
    try:
        os.makedirs(folder, exist_ok=True)
    except OSError as e:
        raise OSError(e.errno, f"cannot create {folder}: {e.strerror}") from None
    with _durable.asides([toml, png, js]) as (t_toml, t_png, t_js):
        res.write_scene(t_toml)
        res.figure(t_png)
        _durable.write_text(t_js, json.dumps(summary, indent=1))


def summary(res, args) -> dict:
    """What python -m grainca fit writes as NAME_fit.json."""
    return {
        "scene": os.path.abspath(args.scene), "observed": os.path.abspath(args.observed),
        "model": res.model, "model_reason": res.model_reason, "values": res.values,
        "uncertainty": {k: _finite(v) for k, v in res.uncertainty.items()},
        "uncertainty_parts": {n: {k: _finite(v) for k, v in d.items()} for n, d in res.uncertainty_parts.items()},
        "interval": res.interval, "uncertainty_method": res.uncertainty_method, "cost": res.cost,
        "seeds": res.seeds, "bootstrap_fits": res.bootstrap_fits, "evaluations": res.n_evaluations,
        "wall_time": res.wall_time, "notes": res.notes, "grainca_version": __version__,
        "model_check": None if res.model_check is None else {
            k: ({kk: _finite(float(vv)) for kk, vv in v.items()} if isinstance(v, dict) else
                [_finite(float(x)) for x in v] if k.startswith("shift_unit") else
                _finite(float(v)) if isinstance(v, float) else v)
            for k, v in res.model_check.items()},
    }


if __name__ == "__main__":
    sys.exit(main())
