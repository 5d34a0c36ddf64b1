"""The paper's figures and the report: one module per figure (``figNN.py``) holds its
plot, its report rows and the explanation printed when a row of it differs, and
registers them with :func:`register`. A figure file (scenes/paper/) is tied to its
module when it is loaded (figfile.load_figure calls :func:`code_for`), so a figure
without a module, or with the wrong kind of runs, is refused before anything runs.

Every number in the report is computed from the results of the run; the only
constants are the paper's own quoted values (the "paper" column) and the tolerances
that decide the verdict column, stated beside each row.
"""

from __future__ import annotations

import importlib
import inspect
import os
from dataclasses import dataclass
from typing import Callable, Dict, Optional

from ... import provenance
from ..results import Failed
from ..runners import CONTINUUM_SUFFIX, RUNNERS
from ._common import Row

__all__ = ["FigureCode", "register", "code_for", "plot", "rows", "failures", "write_report", "Row"]


@dataclass(frozen=True)
class FigureCode:
    key: str                  # "fig03": the figure file's name up to the first "_"
    kind: str                 # the runner whose results plot and rows read (figfile.KINDS)
    plot: Callable            # plot(fig, res, path, quick) -> path
    rows: Callable            # rows(fig, res, quick) -> [Row]
    explanation: str          # what we think lies behind a row that differs
    continuum: Optional[str]  # the runner a continuum member mirrors, or None for no continuum member


_REGISTRY: Dict[str, FigureCode] = {}


def register(key, *, kind, plot, rows, explanation, continuum=None) -> FigureCode:
    """Called once by each figure module, with what it provides; checked here."""
    if kind not in RUNNERS:
        raise ValueError(f"figure {key}: kind {kind!r} is no runner ({sorted(RUNNERS)})")
    if continuum is not None and continuum not in RUNNERS:
        raise ValueError(f"figure {key}: continuum {continuum!r} is no runner to mirror")
    for name, f, params in (("plot", plot, ["fig", "res", "path", "quick"]), ("rows", rows, ["fig", "res", "quick"])):
        if list(inspect.signature(f).parameters) != params:
            raise TypeError(f"figure {key}: {name} must take ({', '.join(params)})")
    if not explanation or not explanation.strip():
        raise ValueError(f"figure {key}: an explanation is needed, for the report's rows that differ")
    code = FigureCode(key, kind, plot, rows, " ".join(explanation.split()), continuum)
    _REGISTRY[key] = code
    return code


def code_for(figure: str, kind: str, where: str) -> FigureCode:
    """The registered module of the figure named ``figure`` (a figure file's ``figure``),
    which must read runs of ``kind``; ``where`` names the figure file in errors."""
    key = figure.split("_")[0]
    if key not in _REGISTRY:
        try:
            importlib.import_module(f"{__name__}.{key}")
        except ModuleNotFoundError as e:
            if e.name != f"{__name__}.{key}":
                raise
            raise ValueError(f"{where}: figure {figure!r} has no module grainca/reproduce/paper/{key}.py "
                             f"(its plot, report rows and explanation)") from None
        if key not in _REGISTRY:
            raise ValueError(f"{where}: grainca/reproduce/paper/{key}.py does not register figure {key!r}")
    code = _REGISTRY[key]
    if code.kind != kind:
        raise ValueError(f"{where}: kind = {kind!r}, but figure {key}'s plot and rows read {code.kind!r} runs")
    return code


def plot(fig, res, path, quick=False):
    """Draws the figure (and its continuum member's, if it has one); returns the PNGs written."""
    out = [fig.code.plot(fig, res, path, quick)]
    if any(k.endswith(CONTINUUM_SUFFIX) for k in res):
        from . import _continuum

        out.append(_continuum.plot(fig, res, path.replace(".png", "_continuum.png"), quick))
    return [p for p in out if p]


def failures(res):
    """Error messages of the runs of one figure that failed."""
    return [f"{name}, seed {r.seed}: {r.error}" for name, rr in res.items() for r in rr if isinstance(r, Failed)]


def rows(fig, res, quick=False):
    failed = failures(res)
    if failed or not res:
        return [Row(fig.figure, "the runs of this figure", "—", "run failed: " + ("; ".join(failed) or "no results"),
                    "differs", "no figure and no numbers; fix the run and use --replot or rerun --only this figure")]
    out = fig.code.rows(fig, res, quick)
    if any(k.endswith(CONTINUUM_SUFFIX) for k in res):
        from . import _continuum

        out += _continuum.rows(fig, res, quick)
    return out


def write_report(figs, results, path, rec, quick=False, wall=float("nan"), jobs=2, replot=False):
    """report.md, headed by the provenance ``rec`` of the run (grainca.provenance)."""
    all_rows = []
    for fig in figs:
        all_rows += rows(fig, results.get(fig.figure, {}), quick)
    n_runs = sum(len(r) for f in figs for r in f.members)
    cells = sum(res.cells * res.steps for f in results.values() for rr in f.values() for res in rr)
    run_wall = sum(res.wall_total for f in results.values() for rr in f.values() for res in rr)
    lines = [
        "# grainca against Marks & Einav: the reproduction report",
        "",
        provenance.markdown_line(rec),
        "",
        f"{len(figs)} figures, {n_runs} runs (every member with every seed) on {jobs} processes, "
        f"{cells / 1e9:.3g} × 10⁹ cell-updates, {run_wall:.0f} s of worker time, {wall:.0f} s wall for the runs"
        + (" (figures and report redone from the saved data)" if replot else "") + ".",
        "",
    ]
    if quick:
        lines += ["**--quick mode**: lattices and runs are scaled down (each figure file's `[quick]` table), so "
                  "numbers are noisier than the paper's and some rows (500 cycles, t = 500) are measured at the "
                  "reduced end; the full mode is what docs/paper/ holds.", ""]
    lines += [
        "Measured values are mean ± standard deviation over seeds (n = number of seeds). The verdict compares "
        "with the paper's value using the tolerance stated in the note; '—' marks a row that documents a "
        "quantity the paper shows but does not quantify. The scenes, sizes and time steps the paper does not "
        "give are recorded in `scenes/paper/` with the reason for each.",
        "",
        "| figure | quantity | paper | grainca | verdict | note |",
        "|---|---|---|---|---|---|",
    ]
    for r in all_rows:
        cells_ = [r.figure, r.quantity, r.paper, r.measured, r.verdict, r.note]
        lines.append("| " + " | ".join(str(c).replace("|", "\\|") for c in cells_) + " |")
    counts = {v: sum(r.verdict == v for r in all_rows) for v in ("agrees", "differs", "—")}
    lines += ["", f"{counts['agrees']} rows agree, {counts['differs']} differ, {counts['—']} are documentation only.", ""]
    differ = {r.figure for r in all_rows if r.verdict == "differs"}
    if differ:
        lines += ["## Where grainca differs, and why we think it does", ""]
        for fig in sorted((f for f in figs if f.figure in differ), key=lambda f: f.figure):
            lines.append(f"- **{fig.figure}**: {fig.code.explanation}")
        lines.append("")
    lines += ["## Figures", ""]
    for fig in figs:
        lines.append(f"- [{fig.figure}]({fig.figure}.png): {fig.title} (`{os.path.relpath(fig.path)}`; "
                     f"its numbers: [{fig.figure}.json]({fig.figure}.json))")
    lines.append("")
    from ... import _durable

    return _durable.write_text(path, "\n".join(lines))
