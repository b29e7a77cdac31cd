"""Benchmark report: wall time of the training runs recorded in MLflow, per task, method and stage.

Reads the finished runs of each task's experiment (tags task, method, stage, seed) and prints, per
(task, method, stage) -- ``manifold`` (the motion manifold) and ``model`` (everything else) -- the number of
runs and their median / max minutes. (Evaluation runs are opened only to log finished results, so their
MLflow duration is not the evaluation's.) Runs that shared the machine with
other jobs are slower than on an idle machine; the `load` column says how many runs of this table overlapped
each run on average (1.0 = it ran alone).

    python benchmarks/training_time.py [--task pouring ...] [--params params.yaml] [--since 2026-12-14]
"""

from __future__ import annotations

import argparse
import statistics
from datetime import datetime, timezone


def main() -> None:
    from mmfp.pipeline import tracking
    from mmfp.config import load_params

    ap = argparse.ArgumentParser()
    ap.add_argument("--task", action="append", default=None, help="repeatable; default: every task")
    ap.add_argument("--params", default="params.yaml")
    ap.add_argument("--since", default=None, help="only runs started on or after this date (YYYY-MM-DD)")
    args = ap.parse_args()
    params = load_params(args.params)
    since_ms = 0
    if args.since:
        since_ms = int(datetime.strptime(args.since, "%Y-%m-%d").replace(tzinfo=timezone.utc).timestamp() * 1000)
    spans = []  # (task, method, stage, start_ms, end_ms)
    for task in args.task or ["toy2d", "pouring", "waving"]:
        for stage in ("manifold", "model"):
            for run in tracking.find_runs(params, task, {"stage": stage}):
                info = run.info
                if info.end_time and info.start_time >= since_ms:
                    spans.append((task, run.data.tags.get("method", "?"), stage, info.start_time, info.end_time))
    if not spans:
        print("no finished runs in MLflow for these tasks (run `dvc repro` or `mmfp train` first)")
        return
    groups: dict[tuple[str, str, str], list[tuple[float, float]]] = {}
    for task, method, stage, start, end in spans:
        overlap = sum(max(0, min(end, e) - max(start, s)) for *_, s, e in spans) / max(end - start, 1)
        groups.setdefault((task, method, stage), []).append(((end - start) / 60000, overlap))
    print(f"{'task':8s} {'method':20s} {'stage':9s} {'runs':>4s} {'median min':>10s} {'max min':>8s} {'load':>5s}")
    for (task, method, stage), rows in sorted(groups.items()):
        minutes = [m for m, _ in rows]
        load = statistics.mean(o for _, o in rows)
        print(f"{task:8s} {method:20s} {stage:9s} {len(rows):4d} {statistics.median(minutes):10.1f} "
              f"{max(minutes):8.1f} {load:5.1f}")


if __name__ == "__main__":
    main()
