"""Benchmark: the stages' allocator settings against glibc's defaults, on the work that dominates the pipeline.

    python benchmarks/allocator.py [--repeats 3] [--only rfm-sample mmfp-train]

``mmfp repro`` starts every stage with ``STAGE_ALLOCATOR_ENV`` (``mmfp/pipeline/parallel.py``: buffers up to 64 MB
from the heap, a 64 MB top pad, memory handed back only above 512 MB free). Each workload below runs in a fresh
process under each setting, the two interleaved ``--repeats`` times: a sampling or training loop of an untrained
model of the configured architecture (the same arithmetic as a trained one), timed after a warm-up, with the kernel
time and minor page faults of the timed part. The frozen MiniLM stands in for the fine-tuned encoder (same width,
same cost). Writes ``reports/benchmarks/allocator.md``.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import statistics
import subprocess
import sys
import time
from pathlib import Path
from typing import Any, Callable, Sequence

sys.path.insert(0, str(Path(__file__).resolve().parent))

import _common  # noqa: E402

# name -> (task, method, what, amount): "sample" = texts x 100 samples in one call; "train" = optimiser steps
WORKLOADS: dict[str, tuple[str, str, str, int]] = {
    "rfm-sample": ("pouring", "rfm", "sample", 4),
    "ddpm-sample": ("waving", "ddpm", "sample", 2),
    "fm-train": ("waving", "fm", "train", 100),
    "mmfp-train": ("waving", "mmfp", "train", 400),
    "manifold-train": ("pouring", "manifold", "train", 100),
}
SETTINGS = ("glibc defaults", "stage settings")


def _workload(name: str) -> Callable[[], Any]:
    """The timed function of ``name`` (one warm-up call is made by the caller)."""
    import torch

    import limits
    from mmfp import tasks
    from mmfp.core.noise import TextStreams
    from mmfp.pipeline import runner
    from mmfp.text.encoder import TextEncoder

    torch.set_num_threads(1)
    task, method, what, amount = WORKLOADS[name]
    params = _common.load_params()
    params["text"]["finetune"]["enabled"] = False
    data = tasks.load(task, params)
    encoder = TextEncoder.from_params(params)
    batch = runner.text_batch(data, encoder)
    if method == "manifold":
        step = limits.train_step_fn(limits.fresh_manifold(params, data), {"x": data.trajectories})
        return lambda: [step() for _ in range(amount)]
    model = _common.fresh_model(params, task, method, data, encoder)
    if what == "sample":
        texts = [s.text for s in data.texts][:amount]
        model.eval()
        return lambda: model.sample(texts, 100, TextStreams.seeded(list(range(len(texts))), 100))
    model.setup_data(batch)
    step = limits.train_step_fn(model, batch)
    return lambda: [step() for _ in range(amount)]


def child(name: str) -> dict[str, float]:
    """Run ``name`` once after a warm-up; wall seconds, user and kernel CPU seconds and minor faults of the run."""
    fn = _workload(name)
    fn()
    r0, t0 = resource.getrusage(resource.RUSAGE_SELF), time.perf_counter()
    fn()
    wall, r1 = time.perf_counter() - t0, resource.getrusage(resource.RUSAGE_SELF)
    return {"wall_s": wall, "user_s": r1.ru_utime - r0.ru_utime, "sys_s": r1.ru_stime - r0.ru_stime,
            "minflt": float(r1.ru_minflt - r0.ru_minflt)}


def environment(setting: str) -> dict[str, str]:
    from mmfp.pipeline.parallel import STAGE_ALLOCATOR_ENV

    plain = {k: v for k, v in os.environ.items() if not k.startswith("MALLOC_")}
    return plain if setting == SETTINGS[0] else {**plain, **STAGE_ALLOCATOR_ENV}


def measure(names: Sequence[str], repeats: int) -> dict[str, dict[str, list[dict[str, float]]]]:
    out: dict[str, dict[str, list[dict[str, float]]]] = {n: {s: [] for s in SETTINGS} for n in names}
    for r in range(repeats):
        for name in names:
            for setting in SETTINGS if r % 2 == 0 else SETTINGS[::-1]:
                proc = subprocess.run([sys.executable, __file__, "--child", name], env=environment(setting),
                                      capture_output=True, text=True)
                if proc.returncode != 0:
                    tail = (proc.stderr.strip().splitlines() or ["(no output)"])[-1]
                    raise SystemExit(f"workload {name} under {setting} failed: {tail}")
                res = json.loads(proc.stdout.strip().splitlines()[-1])
                out[name][setting].append(res)
                print(f"{name:15} {setting:15} wall {res['wall_s']:6.2f} s  sys {res['sys_s']:5.2f} s  "
                      f"minor faults {res['minflt']:9.0f}", flush=True)
    return out


def report(results: dict[str, dict[str, list[dict[str, float]]]], command: str) -> str:
    rows = []
    for name, by in results.items():
        task, method, what, amount = WORKLOADS[name]
        med = {s: {k: statistics.median(r[k] for r in by[s]) for k in ("wall_s", "sys_s", "minflt")} for s in SETTINGS}
        a, b = med[SETTINGS[0]], med[SETTINGS[1]]
        size = f"{amount} texts x 100" if what == "sample" else f"{amount} steps"
        rows.append([f"{task} {method} {what} ({size})", f"{a['wall_s']:.2f}", f"{b['wall_s']:.2f}",
                     f"{b['wall_s'] / a['wall_s']:.2f}", f"{a['sys_s']:.2f} / {b['sys_s']:.2f}",
                     f"{a['minflt']:.0f} / {b['minflt']:.0f}"])
    load = os.getloadavg()[0]
    return "\n".join([
        _common.header("Allocator settings of the stages against glibc's defaults", command),
        f"Median of {len(next(iter(results.values()))[SETTINGS[0]])} fresh processes per cell, the two settings "
        f"interleaved; one thread. 1-minute load average at the end: {load:.2f} on {os.cpu_count()} logical CPUs "
        "(the benchmark adds about 1).",
        "",
        _common.md_table(["workload", "glibc defaults s", "stage settings s", "ratio", "kernel s (defaults / stage)",
                          "minor faults (defaults / stage)"], rows),
        "",
    ])


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--only", nargs="+", choices=sorted(WORKLOADS), default=None)
    ap.add_argument("--child", choices=sorted(WORKLOADS), help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.child:
        print(json.dumps(child(args.child)))
        return 0
    if args.repeats < 1:
        ap.error("--repeats must be at least 1")
    results = measure(args.only or list(WORKLOADS), args.repeats)
    out = _common.write_report("allocator", report(results, _common.command_line("allocator.py", argv)))
    print(f"wrote {out.relative_to(_common.REPO)}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
