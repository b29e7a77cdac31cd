"""Benchmark: in-process time to draw 100 trajectories for one new text, on one thread.

Prints text encoding, latent ODE and decoding times separately (median over repeats), for a trained
MMFP checkpoint or the newest finished MLflow run of (task, method).

    python benchmarks/sample_speed.py --task pouring [--method mmfp] [--checkpoint FILE] [-n 100]
"""

from __future__ import annotations

import argparse
import os
import statistics
import time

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
    from mmfp.runner import load_model

    params = load_params()
    model, run_id = load_model(params, args.task, args.method, args.run, Path(args.checkpoint) if args.checkpoint else None)
    encoder = model._text_encoder
    encoder.cache_dir = None  # a new text: nothing cached on disk
    model.sample(["warm up the encoder and the networks"], args.n)  # load weights, allocate

    enc_ms, ode_ms, dec_ms, total_ms = [], [], [], []
    for k in range(args.repeats):
        text = f"please do the task number {k} the way you like"  # distinct new texts
        g = torch.Generator().manual_seed(k)
        t0 = time.perf_counter()
        with torch.no_grad():
            c = encoder.encode([text])
            t1 = time.perf_counter()
            tau = model.flow.h(c)
            z0 = torch.randn(args.n, model.z_mean.shape[0], generator=g)
            z = model.flow.sample(tau.expand(args.n, -1), z0) * model.z_std + model.z_mean
            t2 = time.perf_counter()
            x = model.manifold.decode(z)
            t3 = time.perf_counter()
        enc_ms.append(1000 * (t1 - t0))
        ode_ms.append(1000 * (t2 - t1))
        dec_ms.append(1000 * (t3 - t2))
        total_ms.append(1000 * (t3 - t0))
    med = statistics.median
    print(f"task={args.task} method={args.method} run={run_id or args.checkpoint} n={args.n} threads={args.threads}")
    print(f"output shape {tuple(x.shape)}; solver={model.config.solver} steps={model.config.ode_steps}")
    print(f"text encode  {med(enc_ms):7.2f} ms")
    print(f"latent ODE   {med(ode_ms):7.2f} ms")
    print(f"decode       {med(dec_ms):7.2f} ms")
    print(f"total        {med(total_ms):7.2f} ms  (median of {args.repeats}; target <= 25 ms)")


if __name__ == "__main__":
    main()
