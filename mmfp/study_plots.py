"""Study pictures: optimisation history, parameter importances, parallel coordinates (PNG), and the
trials (``trials.csv``) and importances (``importances.json``) as text, small enough to keep in git: the
study database is a local file, and a lost machine loses it."""

from __future__ import annotations

import json
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402


def plot_study(study, out_dir: Path) -> list[Path]:
    import optuna.visualization.matplotlib as ovm

    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    written = []
    n_complete = sum(t.state.name == "COMPLETE" for t in study.trials)
    plots = [("history", ovm.plot_optimization_history), ("parallel_coordinates", ovm.plot_parallel_coordinate)]
    if n_complete >= 2:
        plots.append(("importances", ovm.plot_param_importances))
    for name, fn in plots:
        ax = fn(study)
        fig = ax.figure if hasattr(ax, "figure") else ax[0].figure
        fig.set_size_inches(9, 5)
        p = out_dir / f"{name}.png"
        fig.savefig(p, dpi=110, bbox_inches="tight")
        plt.close(fig)
        written.append(p)
    written += write_study_tables(study, out_dir)
    return written


def write_study_tables(study, out_dir: Path) -> list[Path]:
    """``trials.csv`` (one row per trial: number, state, objective value(s), params, worker) and, with two or
    more complete single-objective trials, ``importances.json`` (fANOVA, fixed seed)."""
    import optuna

    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    trials = out_dir / "trials.csv"
    study.trials_dataframe(attrs=("number", "state", "value" if len(study.directions) == 1 else "values",
                                  "params", "duration", "user_attrs")).to_csv(trials, index=False)
    written = [trials]
    n_complete = sum(t.state.name == "COMPLETE" for t in study.trials)
    if n_complete >= 2 and len(study.directions) == 1:
        evaluator = optuna.importance.FanovaImportanceEvaluator(seed=0)
        importances = optuna.importance.get_param_importances(study, evaluator=evaluator)
        p = out_dir / "importances.json"
        p.write_text(json.dumps({"study": study.study_name, "complete_trials": n_complete, "evaluator": "fanova(seed=0)",
                                 "importances": {k: round(float(v), 4) for k, v in importances.items()}}, indent=1))
        written.append(p)
    return written
