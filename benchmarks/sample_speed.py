"""Benchmark: in-process time to draw 100 trajectories for one new text, on one thread.

Prints text encoding, latent ODE and decoding times separately (median over repeats), for MMFP.sample's
steps (the reference path, used by evaluation) and for mmfp.fast_sampling (used by `mmfp sample`), for a trained
MMFP checkpoint or the newest finished MLflow run of (task, method).

    python benchmarks/sample_speed.py --task pouring [--method mmfp] [--checkpoint FILE] [-n 100]
"""

from __future__ import annotations

import argparse
import os
import statistics
import time
from functools import partial

os.environ.setdefault("HF_HUB_OFFLINE", "1")

import torch  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--task", required=True)
    ap.add_argument("--method", default="mmfp")
    ap.add_argument("--checkpoint", default=None)
    ap.add_argument("--run", default=None)
    ap.add_argument("-n", type=int, default=100)
    ap.add_argument("--repeats", type=int, default=30)
    ap.add_argument("--threads", type=int, default=1)
    args = ap.parse_args()
    torch.set_num_threads(args.threads)

    from pathlib import Path

    from mmfp.config import load_params
    from mmfp.pipeline.runner import load_model

    params = load_params()
    model, run_id = load_model(params, args.task, args.method, args.run, Path(args.checkpoint) if args.checkpoint else None)
    encoder = model._text_encoder
    encoder.cache_dir = None  # a new text: nothing cached on disk
    model.sample(["warm up the encoder and the networks"], args.n)  # load weights, allocate

    from mmfp.methods.fast_sampling import FastSampler

    fast_paths = {f"fast {dtype}": FastSampler(model, dtype) for dtype in ("float32", "bfloat16")}
    for sampler in fast_paths.values():
        sampler.sample(["warm up the fast path"], args.n)

    def reference(text: str, g: torch.Generator) -> tuple[float, float, float]:
        """MMFP.sample's own steps (what evaluation uses)."""
        t0 = time.perf_counter()
        with torch.no_grad():
            c = encoder.encode([text])
            t1 = time.perf_counter()
            tau = model.flow.h(c)
            z0 = torch.randn(args.n, model.z_mean.shape[0], generator=g)
            z = model.flow.sample(tau.expand(args.n, -1), z0) * model.z_std + model.z_mean
            t2 = time.perf_counter()
            model.manifold.decode(z)
            t3 = time.perf_counter()
        return t1 - t0, t2 - t1, t3 - t2

    def fast_path(fast: FastSampler, text: str, g: torch.Generator) -> tuple[float, float, float]:
        """mmfp.methods.fast_sampling.FastSampler (what `mmfp sample` uses, text transformer in params' sampling.text_dtype)."""
        t0 = time.perf_counter()
        c = fast.text_vector(text)
        t1 = time.perf_counter()
        with torch.inference_mode():
            tau = model.flow.h(c[None])[0]
        z = fast.latent(tau, torch.randn(args.n, fast.m, generator=g))
        t2 = time.perf_counter()
        fast.decode(z)
        t3 = time.perf_counter()
        return t1 - t0, t2 - t1, t3 - t2

    med = statistics.median
    print(f"task={args.task} method={args.method} run={run_id or args.checkpoint} n={args.n} threads={args.threads}")
    print(f"solver={model.config.solver} steps={model.config.ode_steps}; median of {args.repeats} new texts; target <= 25 ms")
    print(f"{'path':14s} {'text encode':>12s} {'latent ODE':>11s} {'decode':>8s} {'total':>8s}  [ms]")
    paths = {"reference": reference} | {name: partial(fast_path, f) for name, f in fast_paths.items()}
    for name, fn in paths.items():
        rows = []
        for k in range(args.repeats):
            text = f"please do the task number {k} the way you like ({name})"  # distinct new texts
            rows.append(fn(text, torch.Generator().manual_seed(k)))
        enc, ode, dec = (1000 * med(col) for col in zip(*rows))
        total = 1000 * med([sum(r) for r in rows])
        print(f"{name:14s} {enc:12.2f} {ode:11.2f} {dec:8.2f} {total:8.2f}")


if __name__ == "__main__":
    main()
