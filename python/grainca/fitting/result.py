"""What :func:`grainca.fit` returns: the :class:`FitResult`, its summary, fitted scene and figure."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Dict, List, Optional, Tuple

import numpy as np

from .observation import Observation


@dataclass
class FitResult:
    """What :func:`fit` found. ``uncertainty`` holds one standard error per key."""
    values: Dict[str, float]
    uncertainty: Dict[str, float]
    #: 95 %: +- q se in the fitting coordinate (q: Student's t over the fits, or 1.96)
    interval: Dict[str, Tuple[float, float]]
    uncertainty_parts: Dict[str, Dict[str, float]]  #: "curvature", and (CA) "seeds" and "data" standard errors
    uncertainty_method: str
    model: str
    model_reason: str
    scene: dict                                 #: the fitted scene, canonical (validated), runnable as is
    scene_text: str
    cost: float
    history: List[dict]
    observation: Observation
    prediction: Dict[str, Optional[np.ndarray]]  #: the fitted model at the observed points (mean over seed sets)
    prediction_seed_sets: int                   #: how many seed sets that mean is over
    seeds: List[int]
    bootstrap_fits: List[dict]                  #: CA: the re-fits with fresh seeds behind the "seeds" term
    n_evaluations: int
    wall_time: float
    message: str
    notes: List[str] = field(default_factory=list)
    #: the continuum's check against the CA at its fitted values (see choice.continuum_check), or None
    model_check: Optional[dict] = None
    log_scale: Dict[str, bool] = field(default_factory=dict)
    bounds: Dict[str, Tuple[float, float]] = field(default_factory=dict)
    #: the model runs of the whole call to fit: "ca" engine runs (one per seed, the continuum's check among
    #: them), "continuum" solves, "reused" evaluations answered from the cache instead of a run, and
    #: "adopted" the check's CA runs entered in the CA fit's cache (docs/fitting.md, fewer runs)
    model_runs: Dict[str, int] = field(default_factory=dict)

    def __str__(self) -> str:
        name = "CA" if self.model == "ca" else self.model
        lines = [f"fit with the {name} ({self.model_reason}); cost {self.cost:.4g} after "
                 f"{self.n_evaluations} model evaluations"]
        for k, v in self.values.items():
            lo, hi = self.interval[k]
            parts = ", ".join(f"{n} {p[k]:.2g}" for n, p in self.uncertainty_parts.items())
            lines.append(f"  {k} = {v:.4g} +- {self.uncertainty[k]:.2g}  (95 %: {lo:.4g} .. {hi:.4g}; {parts})")
        lines.append(f"uncertainty: {self.uncertainty_method}")
        mc = self.model_check
        if mc is not None:
            lines.append(f"continuum against the CA at the continuum's fitted values ({len(mc['seeds'])} CA runs): "
                         f"relative L1 of the row means {mc['relative_l1']:.2%} (of which about "
                         f"{mc['relative_l1_noise']:.2%} is the check's own CA noise); the CA would give about "
                         + ", ".join(f"{k} = {v:.4g}" for k, v in mc["ca_equivalent"].items()))
        lines += [f"note: {n}" for n in self.notes]
        return "\n".join(lines)

    def write_scene(self, path) -> str:
        """Write the fitted scene as TOML (canonical form) and return the path."""
        from .._durable import write_text

        return write_text(path, self.scene_text)   # aside, then renamed; OSError names the file

    def figure(self, path=None):
        """Data against the fitted model: row-mean profiles, gradings (if fitted) and the cost history.

        Returns the matplotlib Figure, or with ``path`` writes a PNG there and returns the path.
        """
        from ..figures import _pyplot

        plt = _pyplot()
        obs, pred = self.observation, self.prediction
        panels = (["mean"] if pred.get("mean_size") is not None else []) + \
                 (["grading"] if pred.get("cdf") is not None else []) + ["history"]
        fig, axes = plt.subplots(1, len(panels), figsize=(4.6 * len(panels), 4), constrained_layout=True)
        axes = np.atleast_1d(axes)
        for ax, panel in zip(axes, panels):
            if panel == "mean":
                pick = np.unique(np.linspace(0, obs.time.size - 1, min(5, obs.time.size)).round().astype(int))
                for c, i in enumerate(pick):
                    col = f"C{c}"
                    ax.plot(obs.mean_size[i], obs.z, "o", ms=3, color=col, alpha=0.6)
                    ax.plot(pred["mean_size"][i], obs.z, "-", color=col, label=f"t = {obs.time[i]:.3g}")
                ax.set_xlabel(r"row mean size $\bar s$")
                ax.set_ylabel("z / H")
                ax.set_title("row means: data (dots), fit (lines)" + (
                    f"\nfit: mean over {self.prediction_seed_sets} seed sets" if self.prediction_seed_sets > 1 else ""),
                    fontsize=10)
                ax.legend(fontsize=8)
            elif panel == "grading":
                ti = obs.grading_time.size - 1
                pick = np.unique(np.linspace(0, obs.grading_z.size - 1, min(3, obs.grading_z.size)).round().astype(int))
                for c, j in enumerate(pick):
                    col = f"C{c}"
                    ax.semilogx(obs.size, obs.cdf[ti, j], "o", ms=3, color=col, alpha=0.6)
                    ax.semilogx(obs.size, pred["cdf"][ti, j], "-", color=col, label=f"z = {obs.grading_z[j]:.3g}")
                ax.set_xlabel("s")
                ax.set_ylabel("F(s)")
                ax.set_ylim(-0.02, 1.02)
                ax.set_title(f"gradings at t = {obs.grading_time[ti]:.3g}")
                ax.legend(fontsize=8)
            else:
                costs = np.array([h["cost"] for h in self.history if h["kind"] != "bootstrap"])
                refused = np.array([h["refused"] is not None for h in self.history if h["kind"] != "bootstrap"])
                n = np.arange(costs.size)
                ax.semilogy(n[~refused], costs[~refused], ".", color="C0", label="evaluations")
                if refused.any():
                    top = max(costs[~refused].max(), 1e-300) if (~refused).any() else 1.0
                    ax.semilogy(n[refused], np.full(refused.sum(), top), "x", color="C3", label="refused by the engine")
                # The cost reported is the fit's own evaluation at the fitted values; a CA's
                # evaluations are noisy (each one seed set), so single ones scatter about it,
                # some below: the line is the fit's cost, not the least ever seen.
                ax.axhline(self.cost, color="k", lw=0.8, ls="--", label=f"cost at the fitted values {self.cost:.3g}")
                ax.set_xlabel("model evaluation")
                ax.set_ylabel("cost")
                ax.set_title("objective history" + ("\n(CA evaluations are noisy: they scatter about the fit's cost)"
                                                    if self.model == "ca" else ""), fontsize=10)
                ax.legend(fontsize=8)
        fig.suptitle(f"{self.model}: " + ", ".join(f"{k} = {v:.3g} ± {self.uncertainty[k]:.2g}"
                                                  for k, v in self.values.items()), fontsize=10)
        if path is None:
            return fig
        from .._durable import save_figure

        return save_figure(fig, path, dpi=110)   # aside, then renamed; OSError names the file
