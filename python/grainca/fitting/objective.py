"""The mismatch of one model with the observations, and the record of every run of it.

The residual vector is two blocks, each a mean over its points (docs/fitting.md):

    r = [ sqrt(w_m / n_m) (sbar_model - sbar_obs) / <sbar_obs>,  sqrt(w_g / n_g) (F_model - F_obs) ]

An :class:`Objective` owns what the optimisers and the uncertainty terms share: the
blocks, the cache of runs (every CA run, since the regression Gauss-Newton reads them
all; the continuum's latest few), the history of every model run, and the notes the fit
gathers on the way.
"""

from __future__ import annotations

import copy
import math
from typing import Dict, List, Optional, Sequence

import numpy as np

from .observation import Observation
from .parameters import scene_at, values_at

_PENALTY = 1e3          # residual of a trial the engine refused (per block, times sqrt(block weight))


class Objective:
    """The residuals of ``model`` against ``obs`` at points u of the unit cube of ``plist``.

    ``evaluate(u, kind, seeds)`` runs the model once per point and seed set (a second
    request is answered from the cache) and appends every run to ``history``.
    """

    def __init__(self, model, base: dict, plist, obs: Observation, weights: Dict[str, np.ndarray],
                 use_mean: bool, use_grading: bool, seeds: Sequence[int]):
        self.model, self.base, self.plist, self.seeds = model, base, plist, list(seeds)
        self.is_ca = model.name == "ca"
        self.scale = float(np.mean(obs.mean_size)) if use_mean else 1.0
        blocks = []
        if use_mean:
            blocks.append(("mean_size", obs.mean_size.ravel(),
                           np.sqrt(weights["mean_size"].ravel() / obs.mean_size.size) / self.scale))
        if use_grading:
            blocks.append(("grading", obs.cdf.ravel(), np.sqrt(weights["grading"].ravel() / obs.cdf.size)))
        self.blocks = blocks
        # The CA's residuals of a block with more observations than the CA values they are read from are
        # kept in as many numbers as those values (Reduction: the same fit), so that the runs a CA fit
        # keeps cost memory in proportion to the model, not to the data.
        self.reduced = model.reductions(base, blocks) if self.is_ca else {}
        self.sizes = [self.reduced[b[0]].size if b[0] in self.reduced else b[1].size for b in blocks]
        self.c0 = sum(r.c0 for r in self.reduced.values())   # |r|^2 = |reduced r|^2 + c0 for every evaluation
        self.n_res = sum(self.sizes)
        self.n_obs = sum(b[1].size for b in blocks)          # observations: the degrees of freedom
        self.block_of = np.concatenate([np.full(n, i) for i, n in enumerate(self.sizes)])
        self.history: List[dict] = []
        self.notes: List[str] = []
        # Every CA evaluation is kept (the regression Gauss-Newton reads them all); of the continuum's only
        # the latest few (its trust region asks again only for the point it is at), so that memory is
        # a constant times the data.
        self.cache: Dict[tuple, tuple] = {}
        self.keep = None if self.is_ca else 4 * (len(plist) + 1)
        self.reused = 0          #: evaluations answered from the cache, not by a run (FitResult.model_runs)
        # The model's values of the evaluations asked for with prediction=True (the estimate with each seed
        # set: a few, of the observations' size), so that a second request needs no run.
        self.predictions: Dict[tuple, dict] = {}

    def scene_at(self, u) -> dict:
        return scene_at(self.base, self.plist, u)

    def _residual(self, name, prediction, data, wt):
        if name in self.reduced:
            return self.reduced[name].residual(prediction)
        return (prediction.ravel() - data) * wt

    def residuals(self, m, g) -> np.ndarray:
        """The residual vector of the model values (mean_size, cdf) at the observed points."""
        parts = {"mean_size": m, "grading": g}
        return np.concatenate([self._residual(name, parts[name], data, wt) for name, data, wt in self.blocks])

    def evaluate(self, u, kind: str, run_seeds: Optional[Sequence[int]] = None, prediction: bool = False):
        """(residuals, the model at the observed points if ``prediction`` else None, why refused)."""
        run_seeds = list(run_seeds or self.seeds)
        ukey = (tuple(np.round(np.asarray(u, dtype=float), 12)), tuple(run_seeds))
        sc = self.scene_at(u)
        if ukey in self.cache:
            r, refused = self.cache[ukey]
            if prediction and refused is None and ukey not in self.predictions:
                # the runs are deterministic: the same values again (a run, but not a new one for history)
                m, g = self.model.predict(sc, run_seeds)
                self.predictions[ukey] = {"mean_size": m, "cdf": g}
                return r, self.predictions[ukey], refused
            self.reused += 1
            return r, (self.predictions[ukey] if prediction and refused is None else None), refused
        vals = values_at(self.plist, u)
        refused = pred = None
        try:
            m, g = self.model.predict(sc, run_seeds)
            r = self.residuals(m, g)
            if prediction:
                pred = self.predictions[ukey] = {"mean_size": m, "cdf": g}
        except ValueError as e:
            # the engine refused the trial (e.g. segregation c > 2 mid-run): a large residual makes the
            # trust region step back; the note says so
            refused = str(e)
            r = np.concatenate([np.full(n, _PENALTY / math.sqrt(n)) for n in self.sizes])
        cost = float(r @ r) + (self.c0 if refused is None else 0.0)
        self.history.append({"values": vals, "cost": cost, "refused": refused, "kind": kind, "seeds": run_seeds})
        if self.keep is not None and len(self.cache) >= self.keep:
            del self.cache[next(iter(self.cache))]
        self.cache[ukey] = (r, refused)
        return r, pred, refused

    def jacobian(self, u, h: float, run_seeds: Optional[Sequence[int]] = None) -> np.ndarray:
        """Forward differences of step h in the unit coordinate (backward at an upper bound)."""
        r0 = self.evaluate(u, "objective" if run_seeds is None else "bootstrap", run_seeds)[0]
        J = np.zeros((self.n_res, len(self.plist)))
        for i in range(len(self.plist)):
            for step in ((h, -h) if u[i] + h <= 1.0 else (-h, h)):
                v = np.array(u, dtype=float)
                v[i] = v[i] + step
                if not 0.0 <= v[i] <= 1.0:
                    continue
                r1, _, refused = self.evaluate(v, "jacobian" if run_seeds is None else "bootstrap", run_seeds)
                if refused is None:
                    J[:, i] = (r1 - r0) / step
                    break
        return J

    def runs(self, run_seeds: Optional[Sequence[int]] = None) -> Dict[tuple, Optional[np.ndarray]]:
        """The residuals of every cached run with ``run_seeds`` (default the fit's own), by point (None:
        refused)."""
        key = tuple(run_seeds or self.seeds)
        return {k[0]: c[0] if c[1] is None else None for k, c in self.cache.items() if k[1] == key}

    def adopt(self, u, run_seeds: Sequence[int], m, g) -> None:
        """Enter a run made elsewhere (the model's values ``m``, ``g`` at ``u`` with ``run_seeds``) in the
        cache, as if evaluated: the runs are deterministic, so a later request for it needs no run."""
        ukey = (tuple(np.round(np.asarray(u, dtype=float), 12)), tuple(run_seeds))
        if ukey not in self.cache:
            self.cache[ukey] = (self.residuals(m, g), None)

    def fork(self) -> "Objective":
        """An Objective for one task run beside others (fitting/parallel.py): the same problem and model,
        the runs made so far, and its own history, notes and new runs, which :meth:`join` adds to these
        in the order the tasks were given, as if they had run one after the other. (Only tasks that read
        no run another makes can be forked: the bootstrap's re-fits, each with its own seeds.)"""
        f = copy.copy(self)
        f.cache, f.predictions = dict(self.cache), dict(self.predictions)
        f.history, f.notes, f.reused = [], [], 0
        return f

    def join(self, fork: "Objective") -> None:
        """Adds what ``fork`` did (its runs, history, notes and reused count) to this objective."""
        for k, v in fork.cache.items():
            if k not in self.cache:
                self.cache[k] = v
        for k, v in fork.predictions.items():
            self.predictions.setdefault(k, v)
        self.history += fork.history
        self.notes += fork.notes
        self.reused += fork.reused

    def refusals(self) -> List[dict]:
        """The runs the engine refused, in order."""
        return [hh for hh in self.history if hh["refused"] is not None]
