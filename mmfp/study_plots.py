"""Study pictures: optimisation history, parameter importances, parallel coordinates (PNG)."""

from __future__ import annotations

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
    return written
