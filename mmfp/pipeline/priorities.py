"""Which ready stage a free worker takes first: the one with the longest chain of work still behind it.

With a fixed number of workers, the wall time of a pipeline is bounded below by its longest chain of dependent
stages (the critical path). A scheduler that picks ready stages in file order can leave that chain for last and then
run it alone while the other workers idle (the seed-0 run of ``reports/benchmarks/pipeline_seeds-0.md`` ended with
20 minutes of one stage on one of two workers). Ranking each stage by its *upward rank* -- its own expected time
plus the longest expected chain of stages downstream of it -- and starting the highest rank first is the classic
list-scheduling rule (HEFT's rank_u). The ranks only order the work: every stage runs exactly as before, so the
outputs and ``dvc.lock`` do not change.

Expected times come from stage records (``artifacts/pipeline/stages.json`` of an earlier ``mmfp repro``, or the
committed record named by ``pipeline.stage_times``): a stage's own time if recorded, else the mean of its family
(the name without the seed, ``evaluate@pouring/rfm-2`` -> ``evaluate@pouring/rfm``), else the median over all
recorded stages, else 1 (no record at all: the rank is the longest chain counted in stages).
"""

from __future__ import annotations

import json
import re
import statistics
from pathlib import Path
from typing import Iterable, Mapping, Sequence

_SEED_SUFFIX = re.compile(r"-\d+$")


def family(stage: str) -> str:
    """The stage's name without its seed: ``train@waving/fm-1`` -> ``train@waving/fm``; others unchanged."""
    return _SEED_SUFFIX.sub("", stage)


def read_stage_times(paths: Iterable[Path]) -> dict[str, float]:
    """``{stage: wall seconds}`` from stage records (``{"stages": [{"stage", "wall_s", ...}]}``); records read
    later override earlier ones. Missing or unreadable files are skipped (the times are only hints)."""
    times: dict[str, float] = {}
    for path in paths:
        try:
            blob = json.loads(Path(path).read_text())
            rows = blob["stages"] if isinstance(blob, dict) else blob
            for row in rows:
                wall = float(row["wall_s"])
                if wall >= 0:
                    times[str(row["stage"])] = wall
        except (OSError, ValueError, KeyError, TypeError):
            continue
    return times


def expected_times(stages: Sequence[str], recorded: Mapping[str, float]) -> dict[str, float]:
    """Every stage's expected wall seconds: its record, else its family's mean, else the median of all records
    (1.0 without any)."""
    by_family: dict[str, list[float]] = {}
    for name, wall in recorded.items():
        by_family.setdefault(family(name), []).append(wall)
    fallback = statistics.median(recorded.values()) if recorded else 1.0
    out = {}
    for s in stages:
        if s in recorded:
            out[s] = recorded[s]
        elif family(s) in by_family:
            out[s] = statistics.fmean(by_family[family(s)])
        else:
            out[s] = fallback
    return out


def upward_ranks(graph: Mapping[str, Sequence[str]], stages: Sequence[str],
                 times: Mapping[str, float]) -> dict[str, float]:
    """rank(s) = time(s) + max over the stages to run that depend on s of their rank (0 without any).

    ``graph``: ``{stage: [the stages it depends on]}``; only ``stages`` (those to run) count."""
    todo = set(stages)
    dependents: dict[str, list[str]] = {s: [] for s in todo}
    for s in todo:
        for up in graph.get(s, ()):
            if up in todo:
                dependents[up].append(s)
    ranks: dict[str, float] = {}

    def rank(s: str) -> float:  # iterative post-order: pipelines are a few hundred stages deep at most
        stack = [s]
        while stack:
            top = stack[-1]
            pending = [d for d in dependents[top] if d not in ranks]
            if pending:
                stack.extend(pending)
                continue
            stack.pop()
            if top not in ranks:
                ranks[top] = float(times.get(top, 1.0)) + max((ranks[d] for d in dependents[top]), default=0.0)
        return ranks[s]

    for s in stages:
        rank(s)
    return {s: ranks[s] for s in stages}


def priorities(graph: Mapping[str, Sequence[str]], stages: Sequence[str], records: Iterable[Path]) -> dict[str, int]:
    """Dask priorities (higher runs first) for ``stages``: their upward ranks in whole seconds."""
    ranks = upward_ranks(graph, stages, expected_times(stages, read_stage_times(records)))
    return {s: int(round(r)) for s, r in ranks.items()}
