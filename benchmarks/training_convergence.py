"""How much of each training budget is spent after the loss has stopped falling, from a pipeline's MLflow runs.

    python benchmarks/training_convergence.py --tracking-uri sqlite:///mlflow.db   # a workspace after `mmfp repro`
    python benchmarks/training_convergence.py --tracking-uri sqlite:///mlflow.db --metric train/loss

For every finished training run (tags ``task``, ``method``, ``seed``; manifolds, models, latent models and text
encoders, whose only loss is ``train/loss``) it reads the history of ``--metric`` (default ``val/loss``, logged once
per epoch) and reports per (task, method), as the median over seeds: the step budget, the run's wall seconds, the first step whose loss is within 5 % and 1 % of the
total drop from the first logged value to the last one, and how far above the final loss the loss was at half the
budget (in % of the total drop). A step budget whose loss reached 99 % of its drop at a third of the steps is a
candidate for a smaller one; the loss is not the evaluation's accuracy or MMD, so a smaller budget still needs a
full evaluation before it is adopted (docs/benchmarks.md, "The main command").

Writes ``reports/benchmarks/training_convergence.md`` (``--out NAME`` for another name).
"""

from __future__ import annotations

import argparse
import statistics
import sys
from collections import defaultdict
from dataclasses import dataclass
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from _common import command_line, header, md_table, write_report  # noqa: E402


TRAINING_STAGES = ("manifold", "model", "text_encoder")  # the ``stage`` tags of trainings (mmfp/pipeline/runner.py)


@dataclass(frozen=True)
class Convergence:
    """One run's loss history, summarised. Steps are optimiser steps; ``*_frac`` are shares of the budget."""

    task: str
    method: str
    seed: str
    steps: int
    wall_s: float
    step_95: int        # first step within 5 % of the drop from the first to the last logged loss
    step_99: int        # within 1 %
    excess_at_half: float  # (loss at half the budget - last loss) / drop, in %

    @property
    def frac_95(self) -> float:
        return self.step_95 / max(self.steps, 1)

    @property
    def frac_99(self) -> float:
        return self.step_99 / max(self.steps, 1)


def summarise(steps: list[int], values: list[float]) -> tuple[int, int, float]:
    """(step within 5 % of the drop, within 1 %, excess at half the last step in % of the drop) of a loss history
    ``values`` logged at ``steps`` (ascending). A history that does not fall (drop <= 0) gives its first step and 0."""
    first, last = values[0], values[-1]
    drop = first - last
    if drop <= 0:
        return steps[0], steps[0], 0.0

    def first_within(share: float) -> int:
        # the first step from which the loss stays within the band (a dip followed by a rise does not count)
        bound = last + share * drop
        k = len(values) - 1
        while k > 0 and values[k - 1] <= bound:
            k -= 1
        return steps[k]

    half = steps[-1] / 2
    at_half = min(range(len(steps)), key=lambda i: abs(steps[i] - half))
    return first_within(0.05), first_within(0.01), 100.0 * (values[at_half] - last) / drop


def collect(tracking_uri: str, metric: str) -> list[Convergence]:
    """Every finished run with a ``metric`` history of at least three points whose ``stage`` tag is a training's."""
    from mlflow.tracking import MlflowClient

    client = MlflowClient(tracking_uri=tracking_uri)
    out = []
    for exp in client.search_experiments():
        for run in client.search_runs([exp.experiment_id], filter_string="attributes.status = 'FINISHED'",
                                      max_results=50000):
            tags = run.data.tags
            if tags.get("stage") not in TRAINING_STAGES:
                continue
            history = sorted(client.get_metric_history(run.info.run_id, metric), key=lambda m: m.step)
            if len(history) < 3:
                continue
            steps = [int(m.step) for m in history]
            values = [float(m.value) for m in history]
            s95, s99, excess = summarise(steps, values)
            wall = ((run.info.end_time or run.info.start_time) - run.info.start_time) / 1000.0
            budget = int(float(run.data.params.get("steps", steps[-1] + 1)))
            out.append(Convergence(tags.get("task", "?"), tags.get("method", tags.get("stage", "?")),
                                   tags.get("seed", "?"), budget, wall, s95, s99, excess))
    return out


def table(runs: list[Convergence]) -> str:
    groups: dict[tuple[str, str], list[Convergence]] = defaultdict(list)
    for r in runs:
        groups[(r.task, r.method)].append(r)
    rows = []
    for (task, method), rs in sorted(groups.items(), key=lambda kv: -sum(r.wall_s for r in kv[1])):
        med = statistics.median
        rows.append([task, method, len(rs), int(med(r.steps for r in rs)), round(med(r.wall_s for r in rs)),
                     f"{int(med(r.step_95 for r in rs))} ({100 * med(r.frac_95 for r in rs):.0f} %)",
                     f"{int(med(r.step_99 for r in rs))} ({100 * med(r.frac_99 for r in rs):.0f} %)",
                     f"{med(r.excess_at_half for r in rs):.1f} %"])
    return md_table(["task", "method", "seeds", "steps", "wall s", "within 5 % of the drop",
                     "within 1 %", "above final at half"], rows)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--tracking-uri", default="sqlite:///mlflow.db", help="the pipeline's MLflow store")
    ap.add_argument("--metric", default="val/loss", help="loss history to read (val/loss or train/loss)")
    ap.add_argument("--out", default="training_convergence", help="report name under reports/benchmarks/")
    args = ap.parse_args(argv)
    runs = collect(args.tracking_uri, args.metric)
    if not runs:
        print(f"no finished training run with a {args.metric} history in {args.tracking_uri}", file=sys.stderr)
        return 1
    body = table(runs)
    print(body)
    text = "\n".join([header("Training budgets against loss convergence", command_line("training_convergence.py",
                                                                                     argv)),
                      f"Metric `{args.metric}`; median over seeds; steps are optimiser steps, % of the budget.", "",
                      body])
    path = write_report(args.out, text)
    print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
