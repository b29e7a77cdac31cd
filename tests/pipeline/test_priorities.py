"""Longest-chain-first ordering of `mmfp repro`'s stages (mmfp/pipeline/priorities.py)."""

from __future__ import annotations

import heapq
import json
import time

import pytest

from mmfp.pipeline.priorities import expected_times, family, priorities, read_stage_times, upward_ranks


def test_family_drops_only_the_seed():
    assert family("evaluate@pouring/rfm-2") == "evaluate@pouring/rfm"
    assert family("manifold@waving-10") == "manifold@waving"
    assert family("text_encoder@toy2d") == "text_encoder@toy2d"
    assert family("resolve") == "resolve"


def test_upward_rank_is_own_time_plus_longest_chain_behind():
    # a -> b -> c (1 + 1 + 10) and a -> d (5); e alone (3)
    graph = {"a": [], "b": ["a"], "c": ["b"], "d": ["a"], "e": []}
    times = {"a": 1, "b": 1, "c": 10, "d": 5, "e": 3}
    ranks = upward_ranks(graph, list(graph), times)
    assert ranks == {"c": 10, "b": 11, "d": 5, "a": 12, "e": 3}
    # stages that are not run do not count: without c, b's chain is its own time
    assert upward_ranks(graph, ["a", "b", "d"], times) == {"a": 6, "b": 1, "d": 5}


def test_expected_times_fall_back_to_family_then_median_then_one():
    recorded = {"train@toy2d/fm-0": 100.0, "train@toy2d/fm-1": 140.0, "evaluate@toy2d/fm-0": 10.0}
    got = expected_times(["train@toy2d/fm-0", "train@toy2d/fm-2", "evaluate@toy2d/fm-2", "figures@toy2d"], recorded)
    assert got == {"train@toy2d/fm-0": 100.0, "train@toy2d/fm-2": 120.0, "evaluate@toy2d/fm-2": 10.0,
                   "figures@toy2d": 100.0}  # the median of 100, 140, 10
    assert expected_times(["x"], {}) == {"x": 1.0}


def test_stage_records_are_read_in_order_and_bad_ones_skipped(tmp_path):
    first = tmp_path / "a.json"
    first.write_text(json.dumps({"stages": [{"stage": "s", "wall_s": 5.0}, {"stage": "t", "wall_s": 2.0}]}))
    second = tmp_path / "b.json"
    second.write_text(json.dumps({"stages": [{"stage": "s", "wall_s": 7.0}]}))
    broken = tmp_path / "c.json"
    broken.write_text("{not json")
    assert read_stage_times([first, tmp_path / "missing.json", broken, second]) == {"s": 7.0, "t": 2.0}


def _makespan(graph, times, order_key, workers=2):
    """List scheduling: whenever a worker is free, it starts the ready stage with the smallest order_key."""
    done_at: dict[str, float] = {}
    running: list[tuple[float, str]] = []
    clock, free = 0.0, workers
    left = set(graph)
    while left or running:
        ready = sorted((s for s in left if all(u in done_at and done_at[u] <= clock for u in graph[s])), key=order_key)
        while free and ready:
            s = ready.pop(0)
            left.discard(s)
            heapq.heappush(running, (clock + times[s], s))
            free -= 1
        clock, s = heapq.heappop(running)
        done_at[s] = clock
        free += 1
    return clock


def test_longest_chain_first_shortens_a_pipeline_whose_long_chain_comes_last_in_file_order(tmp_path):
    # six short independent stages listed first, then a chain of two long ones (the seed-0 run's shape)
    graph = {f"short{i}": [] for i in range(6)}
    graph.update({"long_train": [], "long_eval": ["long_train"]})
    times = {**{f"short{i}": 10.0 for i in range(6)}, "long_train": 30.0, "long_eval": 40.0}
    record = tmp_path / "stages.json"
    record.write_text(json.dumps({"stages": [{"stage": s, "wall_s": t} for s, t in times.items()]}))
    file_order = list(graph)
    rank = priorities(graph, file_order, [record])
    assert rank["long_train"] > rank["long_eval"] > rank["short0"]
    by_file = _makespan(graph, times, file_order.index)
    by_rank = _makespan(graph, times, lambda s: -rank[s])
    assert by_file == 100.0 and by_rank == 70.0  # 70: the chain itself, the short stages beside it


def _note(label: str, log: str) -> str:
    with open(log, "a") as fh:
        fh.write(label + "\n")
    time.sleep(0.05)
    return label


def test_dask_runs_the_higher_priority_of_ready_tasks_first(tmp_path):
    """The ranks reach the scheduler as Dask priorities: with one worker, ready tasks run highest first."""
    distributed = pytest.importorskip("dask.distributed")
    log = str(tmp_path / "order.txt")
    with distributed.LocalCluster(n_workers=1, threads_per_worker=1, processes=False, dashboard_address=None,
                                  silence_logs=40) as cluster, distributed.Client(cluster) as client:
        gate = client.submit(time.sleep, 0.5, pure=False)  # holds the worker while the others are queued
        futures = [client.submit(lambda _g, label: _note(label, log), gate, label, pure=False, priority=p)
                   for label, p in (("low", 1), ("high", 30), ("mid", 10))]
        client.gather(futures)
    assert open(log).read().split() == ["high", "mid", "low"]
