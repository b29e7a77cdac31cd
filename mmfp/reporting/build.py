"""What `mmfp report` and `mmfp figures` do: result tables and comparison figures of one task."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from mmfp import tasks
from mmfp.errors import MMFPError


def pipeline_rows(params: Any, task: str) -> list[str]:
    """The methods the pipeline trains on ``task`` (the rows of its table), in list order."""
    from mmfp.pipeline.resolve import task_methods

    return task_methods(params, task)


def build_report(params: Any, task_name: str, metrics_dir: Path, out: Path, from_mlflow: bool = False,
                 keep_previous: bool = False, readme: Path | None = None) -> list[Path]:
    """Write ``<out>/<task>.{csv,md,tex}`` from the per-seed metrics files of the pipeline's seeds (or from
    MLflow's newest evaluate runs); optionally replace the task's table block in ``readme``."""
    from mmfp.reporting.tables import (carry_over, collect_from_files, collect_from_mlflow, scalar_metrics_of,
                                       summarise, update_readme, write_tables)

    task = tasks.get_task(tasks.check_task_name(task_name, params), params)
    scalars = scalar_metrics_of(task)
    if from_mlflow:
        df = collect_from_mlflow(params, task.name, scalars)
    else:
        # only the pipeline's seeds: files of other seeds (an earlier configuration) must not mix in
        seeds = {f"seed{int(s)}.json" for s in params["seeds"]}
        files = sorted(f for f in (Path(metrics_dir) / task.name).glob("*/seed*.json") if f.name in seeds)
        if not files:
            raise MMFPError(f"no metrics files under {Path(metrics_dir) / task.name}; run `dvc repro` or `mmfp evaluate --out`")
        df = collect_from_files(files, scalars)
    rows = pipeline_rows(params, task.name)
    if rows:  # metrics files of methods the pipeline no longer trains must not mix in
        df = df[df["method"].isin(rows)]
    summary = summarise(df, task, rows)
    previous_csv = Path(out) / f"{task.name}.csv"
    if keep_previous and previous_csv.is_file():
        import pandas as pd

        summary = carry_over(summary, pd.read_csv(previous_csv), rows)
    paths = write_tables(summary, task, Path(out))
    if readme is not None:
        update_readme(Path(readme), task.name, paths[1].read_text())
    return paths


def build_figures(params: Any, task_name: str, models_dir: Path, out: Path, seed: int = 0) -> list[Path]:
    """Comparison figure of every trained method of a task, and MMFP's latent pictures when it is there."""
    import torch

    from mmfp.methods.checkpoint import load_checkpoint
    from mmfp.reporting.figures import (plot_comparison, plot_flow_evolution, plot_latent_codes, plot_latent_samples,
                                        representative_texts)
    from mmfp.text import TextEncoder

    data = tasks.load(tasks.check_task_name(task_name, params), params)
    files = sorted(Path(models_dir).glob(f"*/seed{seed}.pt"))
    if not files:
        raise MMFPError(f"no checkpoints {models_dir}/<method>/seed{seed}.pt; train first (dvc repro)")
    enc = TextEncoder.from_params(params, data.name, data)
    models = {f.parent.name: load_checkpoint(f).attach_text_encoder(enc) for f in files}
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    written = [plot_comparison(data, models, out / "comparison.png", order=pipeline_rows(params, data.name))]
    if "mmfp" in models:
        m = models["mmfp"]
        texts = [s.text for s in data.texts]
        with torch.no_grad():
            written.append(plot_latent_codes(m.encode(data.trajectories), data, out / "mmfp_latent_and_text.png",
                                             m.text_embedding(texts), texts))
        written.append(plot_latent_samples(m, data, representative_texts(data), out / "mmfp_latent_samples.png"))
        written.append(plot_flow_evolution(m, data, representative_texts(data)[0], out / "mmfp_flow_evolution.png"))
    return written
