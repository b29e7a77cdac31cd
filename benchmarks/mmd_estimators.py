"""The protocol's biased MMD beside the sample-unbiased one, per task, method and level, from the metrics files.

    python benchmarks/mmd_estimators.py        # every pipeline task -> reports/benchmarks/mmd_estimators.md
    python benchmarks/mmd_estimators.py --task waving --out -

The protocol scores N samples per text with the biased (V-statistic) MMD^2, whose expectation is the true MMD^2 plus
(1 - E k(x, x')) / N. For a sampler that draws the reference demonstrations themselves (the best a model trained on
them can do) that term is exactly (1 - mean k(y, y')) / N, the mean over all pairs of the text's reference
demonstrations, self-pairs included: this script prints it per level as the *floor*. At level 1 the reference is
every demonstration, the floor is as large as the methods' numbers, and a table of biased values ranks samplers
by how much their samples resemble each other as much as by how well they match the demonstrations. The
sample-unbiased estimate (``mmfp.evaluation.metrics.mmd2_estimates``, written beside the biased one into every
metrics file) has expectation exactly MMD^2 to the reference, 0 for those ideal draws.

Reads ``metrics/<task>/<method>/seed*.json`` (``mmd``, ``robust_mmd`` and their ``*_unbiased`` twins) and the
task's demonstrations (for the floor); writes one markdown table per task and group: mean ± std over seeds, the
lowest mean per column in bold, and per level whether MMFP's mean is below every other method's.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np
import torch

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from mmfp.config.compose import load_params  # noqa: E402
from mmfp.evaluation.metrics import bandwidth, pairwise_distance_sq  # noqa: E402
from mmfp.evaluation.protocol import protocol_texts  # noqa: E402
from mmfp.tasks.registry import load  # noqa: E402

GROUPS = (("robust", "robust_mmd", "held-out paraphrases (robust MMD)"), ("seen", "mmd", "training texts (MMD)"))


def floors(task: str, params, n: int) -> dict[str, dict[str, float]]:
    """{group: {"level L": mean over that level's protocol texts of (1 - mean k(y, y')) / n}}: the expected biased
    MMD^2 of n draws (with replacement) from each text's reference demonstrations."""
    data = load(task, params)
    h = bandwidth(data.trajectories, data.space)
    out: dict[str, dict[str, list[float]]] = {}
    for item in protocol_texts(data):
        ref = data.trajectories[data.demos_matching(item.attributes)]
        kyy = float(torch.exp(-pairwise_distance_sq(ref, ref, data.space) / h).mean())
        out.setdefault(item.group, {}).setdefault(f"level {item.level}", []).append((1.0 - kyy) / n)
    return {g: {lv: float(np.mean(v)) for lv, v in sorted(levels.items())} for g, levels in out.items()}


def read_metrics(metrics_dir: Path, task: str, methods: list[str]) -> dict[str, list[dict]]:
    """{method: [blob per seed]} of the pipeline's methods of ``task`` (in the pipeline's order)."""
    out = {}
    for method in methods:
        files = sorted((metrics_dir / task / method).glob("seed*.json"))
        if files:
            out[method] = [json.loads(f.read_text()) for f in files]
    return out


def cell(values: list[float]) -> tuple[float, str]:
    if not values or any(v != v for v in values):
        return float("nan"), "—"
    mean, std = float(np.mean(values)), float(np.std(values))
    return mean, f"{mean:.5f} ± {std:.5f}"


def task_section(task: str, blobs: dict[str, list[dict]], floor: dict[str, dict[str, float]], n: int) -> list[str]:
    lines = [f"## {task}", ""]
    seeds = sorted({len(v) for v in blobs.values()})
    lines.append(f"{n} samples per text; mean ± std over {'/'.join(map(str, seeds))} seed(s); lowest mean per column "
                 "in bold. *floor*: the expected value for draws of the reference demonstrations themselves.")
    lines.append("")
    for group, key, title in GROUPS:
        levels = list(floor.get(group, {}))
        if not levels:
            continue
        lines += [f"### {title}", ""]
        header = ["method"] + [f"{lv} {kind}" for lv in levels for kind in ("biased", "unbiased")]
        lines += ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
        means: dict[tuple[str, str], dict[str, float]] = {}
        texts: dict[str, list[str]] = {}
        for method, runs in blobs.items():
            row = []
            for lv in levels:
                for kind, k in (("biased", key), ("unbiased", f"{key}_unbiased")):
                    mean, text = cell([float(b.get(k, {}).get(lv, float("nan"))) for b in runs])
                    means.setdefault((lv, kind), {})[method] = mean
                    row.append(text)
            texts[method] = row
        best = {col: min((m for m, v in vals.items() if v == v), key=lambda m: vals[m], default=None)
                for col, vals in means.items()}
        cols = [(lv, kind) for lv in levels for kind in ("biased", "unbiased")]
        for method, row in texts.items():
            shown = [f"**{t}**" if best[c] == method else t for c, t in zip(cols, row)]
            lines.append("| " + " | ".join([method] + shown) + " |")
        lines.append("| *floor* | " + " | ".join(f"{floor[group][lv]:.5f} | 0" for lv in levels) + " |")
        lines.append("")
        if "mmfp" in blobs:
            verdicts = []
            for lv, kind in cols:
                vals = means[(lv, kind)]
                rivals = {m: v for m, v in vals.items() if m != "mmfp" and v == v}
                if vals.get("mmfp") != vals.get("mmfp") or not rivals:
                    continue
                beaten = [m for m, v in rivals.items() if v <= vals["mmfp"]]
                verdict = "lowest" if not beaten else "not lowest (" + ", ".join(beaten) + ")"
                verdicts.append(f"{lv} {kind}: {verdict}")
            lines += ["MMFP: " + "; ".join(verdicts) + ".", ""]
    return lines


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--params", type=Path, default=ROOT / "params.yaml")
    ap.add_argument("--metrics-dir", type=Path, default=ROOT / "metrics")
    ap.add_argument("--task", action="append", default=None, help="a task (repeatable; default: the pipeline's)")
    ap.add_argument("--out", default=str(ROOT / "reports" / "benchmarks" / "mmd_estimators.md"),
                    help="markdown file to write, or - for stdout")
    args = ap.parse_args()
    params = load_params(args.params)
    pipeline = params["pipeline"]
    tasks = args.task or list(pipeline["tasks"])
    n = int(params["evaluation"]["n_samples"])
    lines = ["# Biased and sample-unbiased MMD", "",
             "Written by `python benchmarks/mmd_estimators.py` from the metrics files; why the two differ and what "
             "it means for level 1: [docs/robustness.md](../../docs/robustness.md#level-1-at-100-samples).", ""]
    for task in tasks:
        methods = [e.split("/", 1)[1] for e in list(pipeline["models"]) + list(pipeline["latent_models"])
                   if e.split("/", 1)[0] == task]
        blobs = read_metrics(args.metrics_dir, task, methods)
        if not blobs:
            print(f"error: no metrics files under {args.metrics_dir / task}; run the pipeline (mmfp repro) first",
                  file=sys.stderr)
            return 1
        lines += task_section(task, blobs, floors(task, params, n), n)
    text = "\n".join(lines).rstrip() + "\n"
    if args.out == "-":
        sys.stdout.write(text)
    else:
        out = Path(args.out)
        out.parent.mkdir(parents=True, exist_ok=True)
        tmp = out.with_suffix(".md.tmp")
        tmp.write_text(text)
        tmp.replace(out)
        print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
