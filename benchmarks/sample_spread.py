"""How far do samples stray from the demonstrations they should reproduce? Distance to the nearest matching one.

    python benchmarks/sample_spread.py --workspace WS     # every pipeline task -> reports/benchmarks/sample_spread.md
    python benchmarks/sample_spread.py --workspace WS --task pouring --method mmfp --seeds 0 1 2 --out -

MMD and accuracy average over a text's samples, so a few samples between the demonstrations' modes (a blend of two
requests' motions, visible in ``reports/figures/<task>/comparison.png``) barely move them. This script measures
those samples one by one. For each training text of the protocol it draws ``-n`` samples (default 100, each text
from its own seeded stream, apart from the protocol's) and takes each sample's protocol distance (the square root
of ``mmfp.core.geometry.trajectory_distance_sq``) to the nearest demonstration whose attributes the text names.
The unit is the task's *gap*: the median, over demonstrations, of the distance to the nearest demonstration of
another attribute set (another request's motion). A sample beyond a quarter of the gap from every matching
demonstration is counted as *astray*. Per level, mean over seeds: the median and 95th percentile of the distance
(in gaps) and the share of samples astray.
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

from _common import REPORTS, workspace_arguments  # noqa: E402
from _common import workspace_models, workspace_report  # noqa: E402
from level1_mmd import SEED_OFFSET, sample_text  # noqa: E402
from mmfp.config.compose import load_params  # noqa: E402
from mmfp.core.geometry import trajectory_distance_sq  # noqa: E402
from mmfp.evaluation.protocol import protocol_texts  # noqa: E402
from mmfp.tasks.base import TaskData  # noqa: E402
from mmfp.tasks.registry import load  # noqa: E402

ASTRAY = 0.25  # a sample this many gaps from every matching demonstration is astray


def nearest_distance(x: torch.Tensor, demos: torch.Tensor, space: str) -> torch.Tensor:
    """x (n, T, *Q) samples, demos (k, T, *Q) -> (n,) protocol distance of each sample to its nearest demo."""
    rows = [trajectory_distance_sq(x[i:i + 25, None], demos[None], space).min(1).values for i in range(0, len(x), 25)]
    return torch.cat(rows).clamp_min(0).sqrt()


def gap(data: TaskData) -> float:
    """Median over demonstrations of the distance to the nearest demonstration of another attribute set."""
    x, space = data.trajectories, data.space
    keys = [tuple(sorted(a.items())) for a in data.attributes]
    out = []
    for i in range(len(x)):
        others = [j for j in range(len(x)) if keys[j] != keys[i]]
        out.append(float(nearest_distance(x[i:i + 1], x[others], space)[0]))
    return float(np.median(out))


def spread(model, data: TaskData, items, n: int, base_seed: int, unit: float) -> dict[int, np.ndarray]:
    """{level: distances (in gaps) of all that level's samples to their text's nearest matching demonstration}."""
    out: dict[int, list[torch.Tensor]] = {}
    for k, item in enumerate(items):
        demos = data.trajectories[data.demos_matching(item.attributes)]
        x = sample_text(model, item.text, n, base_seed + 2 * SEED_OFFSET + k)
        out.setdefault(item.level, []).append(nearest_distance(x, demos, data.space) / unit)
    return {level: torch.cat(v).numpy() for level, v in sorted(out.items())}


def summarise(d: np.ndarray) -> tuple[float, float, float]:
    """(median, 95th percentile, share astray) of distances in gaps."""
    return float(np.median(d)), float(np.quantile(d, 0.95)), float(np.mean(d > ASTRAY))


def task_section(task: str, rows: dict[str, list[dict[int, tuple[float, float, float]]]], unit: float, n: int,
                 counts: dict[int, int], seeds: list[int]) -> list[str]:
    levels = sorted(counts)
    lines = [f"## {task}", "",
             f"Gap {unit:.4g} (protocol distance); {n} samples per training text "
             f"({', '.join(f'level {lv}: {counts[lv]}' for lv in levels)}); mean over seeds "
             f"{', '.join(map(str, seeds))}. Cells: median / 95th percentile of the distance to the nearest "
             f"matching demonstration, in gaps; share astray (beyond {ASTRAY:g} gap).", "",
             "| method | " + " | ".join(f"level {lv}" for lv in levels) + " |", "|---|" + "---|" * len(levels)]
    for method, per_seed in rows.items():
        cells = []
        for lv in levels:
            med, p95, share = (float(np.mean([s[lv][i] for s in per_seed])) for i in range(3))
            cells.append(f"{med:.3f} / {p95:.3f}; {100 * share:.1f} %")
        lines.append(f"| {method} | " + " | ".join(cells) + " |")
    lines.append("")
    return lines


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    workspace_arguments(ap, seeds=(0,), n=100, out=REPORTS / "sample_spread.md")
    args = ap.parse_args(argv)

    torch.set_num_threads(1)
    params = load_params(args.workspace / "params.yaml")
    base_seed = int(params.get("evaluation", {}).get("seed", 12345))
    sections = []
    for task in args.task or list(params["pipeline"]["tasks"]):
        data = load(task, params)
        items = [it for it in protocol_texts(data) if it.group == "seen"]
        counts = {lv: sum(it.level == lv for it in items) for lv in sorted({it.level for it in items})}
        unit = gap(data)
        rows: dict[str, list[dict[int, tuple[float, float, float]]]] = {}
        for method, seed, model in workspace_models(args.workspace, params, task, data, args.method, args.seeds):
            t0 = time.perf_counter()
            got = {lv: summarise(d) for lv, d in spread(model, data, items, args.n, base_seed, unit).items()}
            rows.setdefault(method, []).append(got)
            shown = ", ".join(f"L{lv} p95 {v[1]:.3f} astray {100 * v[2]:.1f} %" for lv, v in got.items())
            print(f"{task}/{method} seed {seed}: {shown} ({time.perf_counter() - t0:.0f} s)", flush=True)
        sections += task_section(task, rows, unit, args.n, counts, args.seeds)
    workspace_report("Samples astray from the demonstrations", "sample_spread.py", argv, __doc__, sections, args.out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
