"""fig04: cycles of crushing: its plot, its report rows and the explanation of a difference.
"""

from __future__ import annotations

import numpy as np

from ._common import Row, _pyplot, _save, _tag, close_to, fmt
from . import register


def plot(fig, res, path, quick):
    plt = _pyplot()
    r = res[fig.members[0][0].name][0]
    f, (a0, a1) = plt.subplots(2, 1, figsize=(6, 8), constrained_layout=True)
    for c, F, N in zip(r.cycles, r.gradings, r.numbers):
        a0.loglog(r.sizes, np.where(F > 0, F, np.nan), label=f"{c} cycles")
        a1.loglog(r.sizes, np.where(N > 0, N, np.nan), label=f"{c} cycles")
    a0.set_xlabel("s"), a0.set_ylabel("F(s)"), a0.set_xlim(1e-9, 1.5), a0.set_ylim(1e-7, 1.5)
    a1.set_xlabel("s"), a1.set_ylabel(r"$\Delta$: number of particles > s (normalised)"), a1.set_xlim(1e-9, 1.5)
    a0.legend(fontsize=7, loc="lower right")
    a0.set_title(fig.title + _tag(quick), fontsize=9)
    return _save(f, path, 90)


def _ca_rows(fig, res, quick):
    runs = res[fig.members[0][0].name]
    cyc = runs[0].cycles
    last = int(cyc[-1])
    rows = []

    def at(c, key="alpha"):
        return [getattr(r, key)[list(r.cycles).index(c)] for r in runs]

    if 1 in cyc:
        v = at(1)
        rows.append(Row(fig.figure, "α after 1 cycle (closed comminution to the absorbing state)", "2 (α = 1.99 ± 0.01)",
                        fmt(v), close_to(v, 1.99, 0.01), "tolerance ± 0.01 plus 2 sd"))
    for c in cyc:
        if 1 < c < last:
            rows.append(Row(fig.figure, f"α after {c} cycles", "between 2 and 3, rising", fmt(at(c)), "—",
                            "the paper shows these gradings but quotes no value"))
    v = at(last)
    rows.append(Row(fig.figure, f"α after {last} cycles (the last), from F", "→ 3 ('α_f = 3' after 500 cycles)",
                    fmt(v), close_to(v, 3.0, 0.1),
                    "agrees within 0.1 of 3 (plus 2 sd)" + ("; --quick runs far fewer than 500 cycles" if quick else "")))
    vn = at(last, "alpha_number")
    rows.append(Row(fig.figure, f"α after {last} cycles, slope of the number curve Δ(s)", "3",
                    fmt(vn), close_to(vn, 3.0, 0.1), "slope of log Δ against log s over 1e-4 .. 1e-1"))
    spc = [np.mean(r.steps_per_cycle) for r in runs]
    rows.append(Row(fig.figure, "steps per cycle to the absorbing state (dt = 0.05)", "— (not given)",
                    fmt(spc, 1), "—", "context for the cost"))
    return rows

def rows(fig, res, quick):
    """The CA's rows, and the continuum's refusal: a figure with no continuum member."""
    from ...continuum import expressible

    why = expressible(fig.members[0][0].scene)
    return _ca_rows(fig, res, quick) + [
        Row(fig.figure, "continuum model: cycles of crushing", "cannot be produced (the continuum forgets "
            "neighbours)", f"refused: {why}", "agrees",
            "its closed comminution never stops (every instant redraws neighbours): the limit of "
            "cycles shuffled infinitely often (docs/continuum.md, section 12)")]


EXPLANATION = ("The climb towards α = 3 is slow: each cycle only adds breakage among the coarsest grains, so after "
             "few cycles (and in --quick, far fewer than 500) α is still well below 3.")

FIGURE = register('fig04', kind='cycles', plot=plot, rows=rows, explanation=EXPLANATION)
