"""Benchmark: does the fast inference path (`mmfp sample`) keep the evaluation's numbers?

Runs the evaluation protocol (`mmfp.evaluation.protocol.evaluate`: seen texts and held-out paraphrases, 100 samples
each, the same seed) on the same trained MMFP checkpoint three ways -- ``MMFP.sample`` (what the tables use), the
fast path in float32, and the fast path with the ``sampling`` settings of params.yaml (bfloat16 parts) -- and
prints seen and robust accuracy, MMD per level, jerk and the median sampling time per text for each, into
``reports/benchmarks/fast_path_accuracy.md``.

    python benchmarks/fast_path_accuracy.py --task waving [--checkpoint FILE ...] [--ode-steps K]

``--checkpoint`` is repeatable (one per seed); without it the newest finished MLflow run of (task, mmfp) is used.
``--ode-steps`` evaluates every way with that many ODE steps instead of the model's own.
"""

from __future__ import annotations

import argparse
import statistics
import sys
from pathlib import Path

import torch

sys.path.insert(0, str(Path(__file__).resolve().parent))
import _common  # noqa: E402


class FastPathModel:
    """``evaluate``'s view of a :class:`~mmfp.methods.fast_sampling.FastSampler`: the model's name, OOD scores and
    ``sample``, drawn by the fast path."""

    def __init__(self, model, sampler) -> None:
        self.model, self.sampler, self.name = model, sampler, model.name

    def sample(self, texts, n, generator=None) -> torch.Tensor:
        return self.sampler.sample(texts, n, generator)

    def text_ood_score(self, texts):
        return self.model.text_ood_score(texts)


def summarise(result) -> dict[str, float]:
    """Headline numbers of an EvalResult: mean accuracy columns (seen, robust), MMD per level, jerk, ms per text."""
    out: dict[str, float] = {}
    for key, value in (result.accuracy or {}).items():
        out[f"seen {key}"] = 100 * value
    for key, value in (result.robust_accuracy or {}).items():
        out[f"robust {key}"] = 100 * value
    for level, value in (result.mmd or {}).items():
        out[f"MMD {level}"] = value
    out["jerk"] = result.jerk
    out["ms / 100"] = float(result.sample_ms)
    return out


def main(argv: list[str] | None = None) -> Path:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--task", required=True, choices=_common.TASKS)
    ap.add_argument("--checkpoint", action="append", default=None, help="repeatable (one per seed)")
    ap.add_argument("--ode-steps", type=int, default=None)
    ap.add_argument("--threads", type=int, default=1)
    args = ap.parse_args(argv)
    torch.set_num_threads(args.threads)

    from mmfp import tasks
    from mmfp.evaluation.protocol import evaluate
    from mmfp.methods.fast_sampling import FastSampler
    from mmfp.pipeline.inference import fast_sampling_settings

    params = _common.load_params()
    fast_settings = fast_sampling_settings(params)
    data = tasks.load(args.task, params)
    sources = args.checkpoint or [None]
    ways: dict[str, list[dict[str, float]]] = {}
    provenance = []
    for source in sources:
        model, where = _common.trained_or_fresh(params, args.task, "mmfp", source)
        if where.startswith("untrained"):
            raise SystemExit("fast_path_accuracy: no trained MMFP for this task; pass --checkpoint or run `dvc repro`")
        provenance.append(where)
        if args.ode_steps:
            model.flow.cfg.ode_steps = args.ode_steps
        candidates = {
            "MMFP.sample (tables)": model,
            "fast, float32": FastPathModel(model, FastSampler(model)),
            "fast, " + ", ".join(f"{k}={v}" for k, v in fast_settings.items()):
                FastPathModel(model, FastSampler(model, **fast_settings)),
        }
        for name, candidate in candidates.items():
            result = evaluate(candidate, data, params, progress=False)
            ways.setdefault(name, []).append(summarise(result))
            print(f"{where}: {name}: " + ", ".join(f"{k} {v:.4g}" for k, v in ways[name][-1].items()), flush=True)
    columns = list(next(iter(ways.values()))[0])
    rows = []
    for name, runs in ways.items():
        rows.append([name] + [statistics.mean(r[c] for r in runs) for c in columns])
    steps = f", {args.ode_steps} ODE steps" if args.ode_steps else ""
    text = _common.header(f"Fast sampling path vs the evaluation's: {args.task}",
                          _common.command_line("fast_path_accuracy.py", argv))
    text += (f"\nThe evaluation protocol on {len(sources)} model(s) ({'; '.join(provenance)}{steps}), mean over them; "
             "accuracy in %, `ms / 100`: median time to draw one text's 100 samples inside the evaluation (text vector "
             "cached).\n\n")
    text += _common.md_table(["way", *columns], rows)
    out = _common.write_report(f"fast_path_accuracy_{args.task}", text)
    print(f"wrote {out.relative_to(_common.REPO)}")
    return out


if __name__ == "__main__":
    main()
