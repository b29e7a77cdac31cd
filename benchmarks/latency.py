"""Benchmark: the latency budget of one new sentence -> 100 trajectories, per task, on one thread.

For each task's MMFP (a trained checkpoint: ``--checkpoint TASK=FILE``, else the newest finished MLflow run, else an
untrained model of the configured architecture, which costs the same), times three parts -- text encoding
(Sentence-BERT, a sentence never seen before, nothing cached), the latent ODE (text network included) and decoding
-- for:

* ``MMFP.sample``: the reference path that evaluation and the tables use;
* the fast path in float32 (:mod:`mmfp.methods.fast_sampling`, same numbers as the reference);
* the fast path as ``mmfp sample`` runs it (params.yaml's ``sampling`` settings: bfloat16 parts);
* the authors' sampling pattern (``authors_pattern.py``) on the same checkpoint, with the ratio to ours.

Medians over distinct new sentences. Writes ``reports/benchmarks/latency.md``.

    python benchmarks/latency.py [--tasks toy2d pouring] [--checkpoint pouring=FILE] [--repeats 20]
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path
from typing import Callable

import torch

sys.path.insert(0, str(Path(__file__).resolve().parent))
import _common  # noqa: E402
from authors_pattern import authors_sample  # noqa: E402

N = 100
Parts = tuple[float, float, float]  # seconds: text encode, latent ODE, decode


def reference_parts(model, text: str, g: torch.Generator) -> Parts:
    """MMFP.sample's own steps (what evaluation uses), timed apart."""
    encoder = model._text_encoder
    with torch.inference_mode():
        t0 = time.perf_counter()
        c = encoder.encode([text])
        t1 = time.perf_counter()
        tau = model.condition(model.flow.h(c))
        z0 = torch.randn(N, model.z_mean.shape[0], generator=g)
        z = model.flow.sample(tau.expand(N, -1), z0) * model.z_std + model.z_mean
        t2 = time.perf_counter()
        model.manifold.decode(z)
        t3 = time.perf_counter()
    return t1 - t0, t2 - t1, t3 - t2


def fast_parts(sampler, model, text: str, g: torch.Generator) -> Parts:
    """FastSampler's three steps, timed apart (what `mmfp sample` runs)."""
    t0 = time.perf_counter()
    c = sampler.text_vector(text)
    t1 = time.perf_counter()
    with torch.inference_mode():
        tau = model.condition(model.flow.h(c[None]))[0]
    z = sampler.latent(tau, torch.randn(N, sampler.m, generator=g))
    t2 = time.perf_counter()
    sampler.decode(z)
    t3 = time.perf_counter()
    return t1 - t0, t2 - t1, t3 - t2


def new_sentence(path: int, k: int) -> str:
    """The k-th new sentence of path number ``path``: distinct across paths (no path finds another's vector in a
    cache), of about one length (13-14 tokens), like a short request."""
    return f"please move the way i like best, take number {1000 * (path + 1) + k}"


def median_parts(fn: Callable[[str, torch.Generator], Parts], path: int, repeats: int) -> tuple[float, float, float, float]:
    """Median ms of (text, ODE, decode, total) over ``repeats`` distinct new sentences."""
    rows = [fn(new_sentence(path, k), torch.Generator().manual_seed(k)) for k in range(repeats)]
    text, ode, dec = (1000 * statistics.median(col) for col in zip(*rows))
    return text, ode, dec, 1000 * statistics.median(sum(r) for r in rows)


def authors_ms(model, repeats: int) -> float:
    times = []
    for k in range(repeats):
        t0 = time.perf_counter()
        authors_sample(model, new_sentence(9, k), N, torch.Generator().manual_seed(k))
        times.append(time.perf_counter() - t0)
    return 1000 * statistics.median(times)


def authors_match(model, text: str) -> float:
    """Max |difference| between the authors' pattern (guidance 1) and our Euler 10-step sampling, same noise."""
    cfg = model.flow.cfg
    solver, steps = cfg.solver, cfg.ode_steps
    try:
        cfg.solver, cfg.ode_steps = "euler", 10
        ours = model.sample([text], 8, torch.Generator().manual_seed(0))[0]
    finally:
        cfg.solver, cfg.ode_steps = solver, steps
    theirs = authors_sample(model, text, 8, torch.Generator().manual_seed(0))
    return float((ours - theirs).abs().max())


def main(argv: list[str] | None = None) -> Path:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--tasks", nargs="+", default=list(_common.TASKS), choices=_common.TASKS)
    ap.add_argument("--checkpoint", action="append", default=[], metavar="TASK=FILE")
    ap.add_argument("--repeats", type=int, default=20)
    ap.add_argument("--authors-repeats", type=int, default=3)
    args = ap.parse_args(argv)
    torch.set_num_threads(1)

    from mmfp.methods.fast_sampling import FastSampler
    from mmfp.pipeline.inference import fast_sampling_settings

    checkpoints = dict(item.split("=", 1) for item in args.checkpoint)
    params = _common.load_params()
    settings = fast_sampling_settings(params)
    default_label = "fast, " + ", ".join(f"{k}={v}" for k, v in settings.items())
    rows, headline, notes = [], [], []
    for task in args.tasks:
        model, where = _common.trained_or_fresh(params, task, "mmfp", checkpoints.get(task))
        model._text_encoder.cache_dir = None  # new texts: nothing cached on disk
        cfg = model.flow.cfg
        notes.append(f"{task}: {where}; {cfg.solver} x {cfg.ode_steps} steps, velocity net {list(cfg.velocity_hidden)}, "
                     f"latent {int(model.z_mean.shape[0])}, T = {model.spec.T}")
        model.sample(["warm up the encoder and the networks"], N)
        paths: dict[str, Callable[[str, torch.Generator], Parts]] = {
            "MMFP.sample (reference)": lambda text, g: reference_parts(model, text, g)}
        for label, sampler in (("fast, float32", FastSampler(model)), (default_label, FastSampler(model, **settings))):
            sampler.sample(["warm up the fast path"], N)
            paths[label] = lambda text, g, s=sampler: fast_parts(s, model, text, g)
        measured = {label: median_parts(fn, i, args.repeats) for i, (label, fn) in enumerate(paths.items())}
        theirs = authors_ms(model, args.authors_repeats)
        ours = measured[default_label][3]
        for label, (text_ms, ode_ms, dec_ms, total) in measured.items():
            rows.append([task, label, text_ms, ode_ms, dec_ms, total, theirs / total])
        rows.append([task, "authors' pattern (Euler dt 0.1, guidance 1)", "", "", "", theirs, 1.0])
        diff = authors_match(model, "do it the way the first demonstration does")
        headline.append([task, ours, measured[default_label][0], theirs, theirs / ours, diff])
        print(f"{task}: ours {ours:.2f} ms (text {measured[default_label][0]:.2f}), authors' pattern {theirs:.1f} ms "
              f"({theirs / ours:.0f}x); authors' vs our Euler-10 samples: max |diff| {diff:.1e}", flush=True)
    text = _common.header("Latency: one new sentence -> 100 trajectories (one thread)",
                          _common.command_line("latency.py", argv))
    text += "\nModels: " + "; ".join(notes) + ".\n\n"
    text += f"Median over {args.repeats} distinct new sentences (the authors' pattern: {args.authors_repeats}); ms.\n\n"
    text += _common.md_table(["task", "path", "text encode", "latent ODE", "decode", "total", "authors' / this"], rows)
    text += "\n\n## Headline\n\n"
    text += _common.md_table(["task", "`mmfp sample` ms / 100", "of which text", "authors' pattern ms", "ratio",
                              "authors' vs our Euler-10: max abs diff"], headline)
    text += ("\n\nThe authors' pattern re-encodes the n copies of the sentence (and n copies of a core text, for "
             "guidance) at every ODE step; with guidance 1 its samples equal our Euler 10-step samples (last column: "
             "float rounding), so the ratio is the cost of the pattern on the same networks.\n")
    out = _common.write_report("latency", text)
    print(f"wrote {out.relative_to(_common.REPO)}")
    return out


if __name__ == "__main__":
    main()
