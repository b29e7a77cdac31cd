"""Study pictures: optimisation history, parameter importances, parallel coordinates (PNG), and the
trials (``trials.csv``) and importances (``importances.json``) as text, small enough to keep in git: the
study database is a local file, and a lost machine loses it."""

from __future__ import annotations

import json
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402


IMPORTANCE_SEEDS = tuple(range(8))


def importance_evaluator():
    """fANOVA averaged over ``IMPORTANCE_SEEDS`` random forests, for the plot and the JSON alike. (Optuna 5's
    default evaluator is PED-ANOVA, which ranks differently on ~10 complete trials: waving latent dim 0.28 there,
    0.05-0.07 under fANOVA with any seed; the plot and the numbers used to come from different evaluators.)"""
    import numpy as np
    from optuna.importance import BaseImportanceEvaluator, FanovaImportanceEvaluator

    class MeanFanova(BaseImportanceEvaluator):
        """Remembers its last answer, so the plot and the JSON of one study fit the forests once."""

        def __init__(self) -> None:
            self._memo: dict = {}

        def evaluate(self, study, params=None, *, target=None):
            key = (study.study_name, len(study.trials), tuple(params or ()))
            if target is None and key in self._memo:
                return dict(self._memo[key])
            runs = [FanovaImportanceEvaluator(seed=s).evaluate(study, params, target=target) for s in IMPORTANCE_SEEDS]
            mean = {k: float(np.mean([r[k] for r in runs])) for k in runs[0]}
            result = dict(sorted(mean.items(), key=lambda kv: -kv[1]))
            if target is None:
                self._memo = {key: result}
            return dict(result)

    return MeanFanova()


def plot_study(study, out_dir: Path) -> list[Path]:
    import optuna.visualization.matplotlib as ovm

    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    written = []
    n_complete = sum(t.state.name == "COMPLETE" for t in study.trials)
    evaluator = importance_evaluator()
    plots = [("history", ovm.plot_optimization_history), ("parallel_coordinates", ovm.plot_parallel_coordinate)]
    if n_complete >= 2:
        plots.append(("importances", lambda st: ovm.plot_param_importances(st, evaluator=evaluator)))
    for name, fn in plots:
        ax = fn(study)
        fig = ax.figure if hasattr(ax, "figure") else ax[0].figure
        fig.set_size_inches(9, 5)
        p = out_dir / f"{name}.png"
        fig.savefig(p, dpi=110, bbox_inches="tight")
        plt.close(fig)
        written.append(p)
    written += write_study_tables(study, out_dir, evaluator)
    return written


def write_study_tables(study, out_dir: Path, evaluator=None) -> list[Path]:
    """``trials.csv`` (one row per trial: number, state, objective value(s), params, worker) and, with two or
    more complete single-objective trials, ``importances.json`` (fANOVA averaged over seeds, as in the plot)."""
    import optuna

    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    trials = out_dir / "trials.csv"
    study.trials_dataframe(attrs=("number", "state", "value" if len(study.directions) == 1 else "values",
                                  "params", "duration", "user_attrs")).to_csv(trials, index=False)
    written = [trials]
    n_complete = sum(t.state.name == "COMPLETE" for t in study.trials)
    if n_complete >= 2 and len(study.directions) == 1:
        importances = optuna.importance.get_param_importances(study, evaluator=evaluator or importance_evaluator())
        p = out_dir / "importances.json"
        p.write_text(json.dumps({"study": study.study_name, "complete_trials": n_complete,
                                 "evaluator": f"fanova, mean over seeds {list(IMPORTANCE_SEEDS)}",
                                 "importances": {k: round(float(v), 4) for k, v in importances.items()}}, indent=1))
        written.append(p)
    return written
