"""Level-1 MMD with many samples per text: can the tables' level-1 columns tell the methods apart?

    python benchmarks/level1_mmd.py --workspace WS      # every pipeline task -> reports/benchmarks/level1_mmd.md
    python benchmarks/level1_mmd.py --workspace WS --task toy2d -n 1000 --seeds 0 1 2 --out -

A level-1 text names no attribute, so its reference is every demonstration. At the protocol's 100 samples a text's
biased MMD^2 is mostly its 1/100 term, and how 100 samples split over the modes moves it by about +-0.004
(docs/robustness.md, "Level 1 at 100 samples"). This script scores the same level-1 texts (the training one and
its held-out paraphrases) with ``-n`` samples each (default 1,000: a tenth of that term and of that noise) for
every method and seed of the pipeline, from the models a ``dvc repro`` left in ``WS`` (``artifacts/models/<task>/
<method>/seed<S>.pt``). The MMD, kernel and bandwidth are the protocol's (``mmfp.evaluation.metrics``); each text
is drawn from its own seeded stream (seed 12345 + 100000 + k, not the protocol's streams), in calls of at most a
method's ``sample_batch_limit`` samples. Writes mean ± std over seeds of the biased and the sample-unbiased
estimate, and the *floor*: the biased value expected for draws of the demonstrations themselves.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np
import torch

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "benchmarks"))

from _common import REPORTS, pipeline_methods, workspace_arguments  # noqa: E402
from _common import workspace_models, workspace_report  # noqa: E402
from mmfp.config.compose import load_params  # noqa: E402
from mmfp.core.noise import TextStreams  # noqa: E402
from mmd_estimators import floors  # noqa: E402
from mmfp.evaluation.metrics import bandwidth, mmd2_estimates  # noqa: E402
from mmfp.evaluation.protocol import protocol_texts  # noqa: E402
from mmfp.tasks.registry import load  # noqa: E402

SEED_OFFSET = 100_000  # streams apart from the protocol's (seed + k)
GROUPS = (("robust", "held-out paraphrase"), ("seen", "training text"))


def sample_text(model, text: str, n: int, seed: int) -> torch.Tensor:
    """n samples of one text (n, T, *Q), in calls of at most the method's ``sample_batch_limit``."""
    chunk = int(getattr(model, "sample_batch_limit", None) or n)
    parts = []
    for c, start in enumerate(range(0, n, chunk)):
        m = min(chunk, n - start)
        streams = TextStreams.seeded([seed * 1000 + c], m)
        noise = streams if getattr(model, "per_text_streams", False) else streams.generators[0]
        parts.append(model.sample([text], m, noise)[0])
    return torch.cat(parts)


def score(model, data, items, n: int, base_seed: int) -> dict[str, tuple[float, float]]:
    """{group: (mean biased, mean unbiased MMD^2 over the group's level-1 texts)}."""
    h = bandwidth(data.trajectories, data.space)
    ref = data.trajectories
    out: dict[str, list[tuple[float, float]]] = {}
    for k, item in enumerate(items):
        x = sample_text(model, item.text, n, base_seed + SEED_OFFSET + k)
        out.setdefault(item.group, []).append(mmd2_estimates(x, ref, h, data.space))
    return {g: (float(np.mean([b for b, _ in v])), float(np.mean([u for _, u in v]))) for g, v in out.items()}


def floor(task: str, params, n: int) -> float:
    """The biased MMD^2 expected for n draws of the demonstrations themselves against all of them (every level-1
    text's reference): ``mmd_estimators.floors`` at level 1."""
    return floors(task, params, n)["seen"]["level 1"]


def fmt(values: list[float]) -> str:
    return f"{np.mean(values):.5f} ± {np.std(values):.5f}" if values else "—"


def task_section(task: str, rows: dict[str, dict[str, list[tuple[float, float]]]], n: int, fl: float,
                 n_texts: dict[str, int], seeds: list[int]) -> list[str]:
    counts = ", ".join(f"{n_texts[g]} {t}" + "s" * (n_texts[g] != 1) for g, t in GROUPS if g in n_texts)
    lines = [f"## {task}", "",
             f"{n} samples per level-1 text ({counts}); "
             f"mean ± std over seeds {', '.join(map(str, seeds))}; lowest mean per column in bold. Floor (biased, "
             f"draws of the demonstrations themselves): {fl:.5f}.", ""]
    cols = [(g, i) for g, _ in GROUPS if g in n_texts for i in (0, 1)]
    names = {("robust", 0): "held-out biased", ("robust", 1): "held-out unbiased", ("seen", 0): "training biased",
             ("seen", 1): "training unbiased"}
    best = {c: min(((float(np.mean([v[c[1]] for v in r[c[0]]])), m) for m, r in rows.items() if r.get(c[0])),
                   default=(0.0, None))[1] for c in cols}
    lines.append("| method | " + " | ".join(names[c] for c in cols) + " |")
    lines.append("|---|" + "---|" * len(cols))
    for method, r in rows.items():
        cells = []
        for c in cols:
            text = fmt([v[c[1]] for v in r.get(c[0], [])])
            cells.append(f"**{text}**" if best[c] == method else text)
        lines.append(f"| {method} | " + " | ".join(cells) + " |")
    lines.append("")
    return lines


def level1_items(data):
    """The protocol's level-1 texts of a task: its training texts and their held-out paraphrases."""
    return [it for it in protocol_texts(data) if it.level == 1]


def score_unit(workspace: Path, task: str, method: str, seed: int, n: int, base_seed: int):
    """(task, method, seed, {group: (biased, unbiased)}) for one model of the workspace (None: no such model)."""
    torch.set_num_threads(1)
    params = load_params(workspace / "params.yaml")
    data = load(task, params)
    for _, _, model in workspace_models(workspace, params, task, data, [method], [seed]):
        t0 = time.perf_counter()
        got = score(model, data, level1_items(data), n, base_seed)
        scores = ", ".join(f"{g} {b:.5f} / {u:.5f}" for g, (b, u) in got.items())
        print(f"{task}/{method} seed {seed}: {scores} ({time.perf_counter() - t0:.0f} s)", flush=True)
        return task, method, seed, got
    return task, method, seed, None


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    workspace_arguments(ap, seeds=(0, 1, 2), n=1000, out=REPORTS / "level1_mmd.md")
    ap.add_argument("--jobs", type=int, default=1, help="models scored at once, one process and thread each")
    args = ap.parse_args(argv)

    torch.set_num_threads(1)
    params = load_params(args.workspace / "params.yaml")
    base_seed = int(params.get("evaluation", {}).get("seed", 12345))
    tasks = args.task or list(params["pipeline"]["tasks"])
    units = [(args.workspace, task, method, seed, args.n, base_seed)
             for task in tasks for method in args.method or pipeline_methods(params, task) for seed in args.seeds]
    if args.jobs > 1:
        import multiprocessing
        from concurrent.futures import ProcessPoolExecutor

        with ProcessPoolExecutor(args.jobs, mp_context=multiprocessing.get_context("fork")) as pool:
            results = list(pool.map(score_unit, *zip(*units)))
    else:
        results = [score_unit(*u) for u in units]
    sections = []
    for task in tasks:
        data = load(task, params)
        items = level1_items(data)
        n_texts = {g: sum(it.group == g for it in items) for g, _ in GROUPS if any(it.group == g for it in items)}
        rows: dict[str, dict[str, list[tuple[float, float]]]] = {}
        for t, method, _, got in results:
            if t != task or got is None:  # another task's model, or no such model in the workspace
                continue
            for g, v in got.items():
                rows.setdefault(method, {}).setdefault(g, []).append(v)
        sections += task_section(task, rows, args.n, floor(task, params, args.n), n_texts, args.seeds)
    workspace_report("Level-1 MMD with many samples per text", "level1_mmd.py", argv, __doc__, sections, args.out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
