"""Result tables (md, tex, csv) from per-seed metrics JSON files, or from MLflow runs alone.

CSV: long format ``method,metric,column,mean,std,n_seeds,paper,carried``; accuracies and IK feasibility
are fractions in the CSV and percentages in md/tex. Every cell is mean ± std over seeds, the paper's value
beside it; the best mean per column among our rows is bold. ``carried`` marks rows kept from a previous
table because their per-seed metrics were not rebuilt (``carry_over``); md/tex mark them with a dagger.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any, Iterable

import numpy as np
import pandas as pd

from mmfp.errors import MMFPError
from mmfp.reporting.paper import DISPLAY_NAMES, paper_value, table_rows
from mmfp.tasks.base import Task

CSV_HEADER = ["method", "metric", "column", "mean", "std", "n_seeds", "paper", "carried"]
CARRIED_MARK = " †"
# sampling time is not a column: it depends on the machine and on what else runs, so a table that held it could not
# be rebuilt bit for bit; `python benchmarks/latency.py` measures it (docs/benchmarks.md), MLflow keeps each run's
SCALAR_METRICS = ("jerk",)
BASE_HEADERS = {"mmd": "MMD", "robust_mmd": "robust MMD", "accuracy": "acc.", "robust_accuracy": "robust acc.",
                "jerk": "jerk"}
LEVEL_METRICS = ("mmd", "robust_mmd", "accuracy", "robust_accuracy")  # metric -> {column: value} in a metrics blob


def columns_of(task: Task) -> list[tuple[str, str]]:
    """(metric, column) pairs of a task's result table, asked of the Task: its text levels, whether it
    reports robust MMD, its accuracy columns (on the training texts, then on the held-out paraphrases) and its
    extra metrics."""
    levels = [f"level {lv}" for lv in task.levels()]
    cols = [("mmd", lv) for lv in levels]
    if task.report_robust_mmd:
        cols += [("robust_mmd", lv) for lv in levels]
    cols += [("accuracy", a) for a in task.accuracy_columns()]
    cols += [("robust_accuracy", a) for a in task.accuracy_columns()]
    cols += [("jerk", "all")]
    cols += [(key, "all") for key, _ in task.extra_columns]
    return cols


def higher_is_better(task: Task) -> set[str]:
    """Metrics whose best value is the largest: accuracies and the task's extra (fraction) metrics."""
    return {"accuracy", "robust_accuracy"} | {key for key, _ in task.extra_columns}


def long_rows(blob: dict[str, Any], scalar_metrics: Iterable[str] = SCALAR_METRICS) -> list[dict[str, Any]]:
    """One evaluation JSON -> rows (metric, column, value)."""
    rows = []
    for metric in LEVEL_METRICS:
        for col, v in blob.get(metric, {}).items():
            rows.append({"metric": metric, "column": col, "value": float(v)})
    for metric in scalar_metrics:
        if isinstance(blob.get(metric), (int, float)):
            rows.append({"metric": metric, "column": "all", "value": float(blob[metric])})
    return rows


def collect_from_files(files: Iterable[Path], scalar_metrics: Iterable[str] = SCALAR_METRICS) -> pd.DataFrame:
    """Per-seed rows from metrics JSON files (keys task, method, seed + protocol keys)."""
    rows = []
    for f in files:
        blob = json.loads(Path(f).read_text())
        for r in long_rows(blob, tuple(scalar_metrics)):
            rows.append({"task": blob["task"], "method": blob["method"], "seed": int(blob["seed"]), **r})
    return pd.DataFrame(rows, columns=["task", "method", "seed", "metric", "column", "value"])


def collect_from_mlflow(params: dict[str, Any], task: str, scalar_metrics: Iterable[str] = SCALAR_METRICS) -> pd.DataFrame:
    """The same rows from the newest finished ``evaluate`` run per (method, seed) in MLflow."""
    scalar_metrics = tuple(scalar_metrics)
    from mmfp.pipeline import tracking

    runs = tracking.find_runs(params, task, {"stage": "evaluate"})
    seen, rows = set(), []
    for run in runs:  # newest first
        key = (run.data.tags["method"], run.data.tags["seed"])
        if key in seen:
            continue
        seen.add(key)
        for name, value in run.data.metrics.items():
            metric, _, col = name.partition("/")
            if metric in LEVEL_METRICS:
                rows.append({"task": task, "method": key[0], "seed": int(key[1]), "metric": metric,
                             "column": col.replace("_", " ") if metric in ("mmd", "robust_mmd") else col,
                             "value": value})
            elif metric in scalar_metrics:
                rows.append({"task": task, "method": key[0], "seed": int(key[1]), "metric": metric, "column": "all",
                             "value": value})
    return pd.DataFrame(rows, columns=["task", "method", "seed", "metric", "column", "value"])


def scalar_metrics_of(task: Task) -> tuple[str, ...]:
    return SCALAR_METRICS + tuple(key for key, _ in task.extra_columns)


def summarise(df: pd.DataFrame, task: Task, rows: Iterable[str] = ()) -> pd.DataFrame:
    """Long table with mean, std (population over seeds), n_seeds and the paper's value.

    Row order: ``rows`` (e.g. the pipeline's methods of this task), else the paper's, then any other."""
    df = df[df["task"] == task.name]
    out = []
    order = list(rows) or table_rows(task.name)
    methods = [m for m in order if m in set(df["method"])] + sorted(set(df["method"]) - set(order))
    for method in methods:
        for metric, col in columns_of(task):
            vals = df[(df["method"] == method) & (df["metric"] == metric) & (df["column"] == col)]["value"].to_numpy()
            if len(vals) == 0:
                continue
            out.append({"method": method, "metric": metric, "column": col, "mean": float(np.mean(vals)),
                        "std": float(np.std(vals)), "n_seeds": int(len(vals)),
                        "paper": paper_value(task.name, method, metric, col), "carried": False})
    return pd.DataFrame(out, columns=CSV_HEADER)


def carry_over(summary: pd.DataFrame, previous: pd.DataFrame, methods: Iterable[str]) -> pd.DataFrame:
    """``summary`` plus the rows of ``previous`` (an earlier table's CSV) for those of ``methods`` that
    ``summary`` lacks, marked ``carried``: a partial rebuild keeps the other rows of the table, visibly.
    Rows come in the paper's order; methods outside ``methods`` are never carried."""
    if "carried" not in previous.columns:
        previous = previous.assign(carried=False)
    missing = [m for m in methods if m not in set(summary["method"]) and m in set(previous["method"])]
    if not missing:
        return summary
    kept = previous[previous["method"].isin(missing)][CSV_HEADER].assign(carried=True)
    both = pd.concat([summary, kept], ignore_index=True)
    order = {m: i for i, m in enumerate(list(methods) + sorted(set(both["method"]) - set(methods)))}
    both = both.assign(_order=both["method"].map(order)).sort_values("_order", kind="stable")
    return both.drop(columns="_order").reset_index(drop=True)


def _fmt(metric: str, v: float | None, std: float | None = None, fractions: set[str] = frozenset({"accuracy"})) -> str:
    if v is None or (isinstance(v, float) and np.isnan(v)):
        return "–"
    if metric in fractions:
        s = f"{100 * v:.1f}"
        return s if std is None else f"{s} ± {100 * std:.1f}"
    if metric == "jerk":
        s = f"{v:.2e}"
        return s if std is None else f"{s} ± {std:.1e}"
    digits = 3 if abs(v) >= 0.01 else 4  # small MMDs (e.g. 0.0002) keep a significant digit
    s = f"{v:.{digits}f}"
    return s if std is None else f"{s} ± {std:.{digits}f}"


def _header(metric: str, col: str, task: Task) -> str:
    names = {**BASE_HEADERS, **dict(task.extra_columns)}
    return names[metric] if col == "all" else f"{names[metric]} {col.replace('level ', 'L')}"


def _cells(summary: pd.DataFrame, task: Task, bold) -> tuple[list[str], list[list[str]]]:
    cols = [(m, c) for m, c in columns_of(task) if ((summary["metric"] == m) & (summary["column"] == c)).any()]
    higher = higher_is_better(task)
    best = {}
    for m, c in cols:
        sub = summary[(summary["metric"] == m) & (summary["column"] == c)]
        best[(m, c)] = sub["mean"].max() if m in higher else sub["mean"].min()
    rows = []
    carried = set(summary[summary["carried"].astype(bool)]["method"]) if "carried" in summary else set()
    for method in summary["method"].unique():
        row = [DISPLAY_NAMES.get(method, method) + (CARRIED_MARK if method in carried else "")]
        for m, c in cols:
            sub = summary[(summary["method"] == method) & (summary["metric"] == m) & (summary["column"] == c)]
            if sub.empty:
                row.append("–")
                continue
            r = sub.iloc[0]
            cell = _fmt(m, r["mean"], r["std"], higher)
            if np.isclose(r["mean"], best[(m, c)]):
                cell = bold(cell)
            paper = r["paper"]
            if paper is not None and not (isinstance(paper, float) and np.isnan(paper)):
                cell += f" ({_fmt(m, paper, fractions=higher)})"
            row.append(cell)
        rows.append(row)
    return ["method"] + [_header(m, c, task) for m, c in cols], rows


def to_markdown(summary: pd.DataFrame, task: Task) -> str:
    head, rows = _cells(summary, task, lambda s: f"**{s}**")
    n = sorted(set(summary["n_seeds"]))
    lines = [f"Mean ± std over {', '.join(map(str, n))} seed(s); the paper's value in parentheses; "
             "accuracies in %; best of our rows in bold.", "",
             "| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    lines += ["| " + " | ".join(r) + " |" for r in rows]
    if "carried" in summary and summary["carried"].astype(bool).any():
        lines += ["", f"{CARRIED_MARK.strip()} not rebuilt in this build: mean ± std kept from the previous table "
                  "(their per-seed metrics were not available)."]
    return "\n".join(lines) + "\n"


def to_latex(summary: pd.DataFrame, task: Task) -> str:
    head, rows = _cells(summary, task, lambda s: f"\\textbf{{{s}}}")
    esc = lambda s: s.replace("±", "$\\pm$").replace("%", "\\%").replace("–", "--")  # noqa: E731
    lines = ["\\begin{tabular}{l" + "c" * (len(head) - 1) + "}", "\\toprule", " & ".join(esc(h) for h in head) + " \\\\",
             "\\midrule"]
    lines += [" & ".join(esc(c) for c in r) + " \\\\" for r in rows]
    lines += ["\\bottomrule", "\\end{tabular}"]
    return "\n".join(lines) + "\n"


def write_tables(summary: pd.DataFrame, task: Task, out_dir: Path) -> list[Path]:
    if summary.empty:
        raise MMFPError(f"no evaluation results for task {task.name}; run `mmfp evaluate` (or `dvc repro`) first")
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    paths = []
    for ext, text in (("csv", summary.to_csv(index=False)), ("md", to_markdown(summary, task)), ("tex", to_latex(summary, task))):
        p = out_dir / f"{task.name}.{ext}"
        tmp = p.with_suffix(f".{ext}.tmp")
        tmp.write_text(text)
        tmp.replace(p)
        paths.append(p)
    return paths


def update_readme(readme: Path, task: str, table_md: str) -> None:
    """Replace the text between ``<!-- table:TASK -->`` and ``<!-- /table:TASK -->`` in ``readme``."""
    text = Path(readme).read_text()
    start, end = f"<!-- table:{task} -->", f"<!-- /table:{task} -->"
    if start not in text or end not in text:
        raise MMFPError(f"{readme} has no {start} ... {end} block; add one where the {task} table goes")
    head, rest = text.split(start, 1)
    _, tail = rest.split(end, 1)
    tmp = Path(readme).with_suffix(".tmp")
    tmp.write_text(f"{head}{start}\n{table_md}{end}{tail}")
    tmp.replace(readme)
