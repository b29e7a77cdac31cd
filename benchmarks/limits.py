"""Benchmark: the single-thread matmul limit of the CPU and the fraction of it each model's training step and
sampling call reaches.

The limit is the best achieved GFLOP/s of a square matmul (fp32, and bf16 for reference) on one thread. Each
(task, method) pair supported at the default configuration gets a fresh model of the configured architecture
(``_common.fresh_model``); one training step (``compute_loss`` + ``backward`` + the optimiser's step, on the batch
``fit`` gives ``training_step``) and one ``sample([text], 100)`` call are timed (median after warm-up) and their
arithmetic counted with ``torch.utils.flop_counter.FlopCounterMode`` (matmul-class operations only: mm, addmm,
bmm, convolutions, attention; element-wise work is not counted). The motion manifold (stage 1 of the two-stage
methods) is timed as the row ``manifold``.

    python benchmarks/limits.py [--tasks toy2d ...] [--methods mmfp ddpm ...] [--repeats 10]

Writes ``reports/benchmarks/limits.md``.
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Sequence

os.environ.setdefault("HF_HUB_OFFLINE", "1")
sys.path.insert(0, str(Path(__file__).resolve().parent))

import torch  # noqa: E402
from torch.utils.flop_counter import FlopCounterMode  # noqa: E402

import _common  # noqa: E402

MANIFOLD = "manifold"  # the stage-1 row (not a registered method)
MATMUL_SIZES = (512, 1024, 2048)
N_SAMPLES = 100
TIME_BUDGET_S = 2.0  # per timed quantity: repeats within this; a longer single call is timed once
GAP_MIN_MS = 5.0  # rows shorter than this are left out of "Biggest gaps" (fixed overheads dominate them)


# ---- the limit ------------------------------------------------------------------------------------------------
def matmul_gflops(n: int, dtype: torch.dtype, repeats: int = 5, warmup: int = 2) -> float:
    """Best achieved GFLOP/s of one (n, n) @ (n, n) matmul in ``dtype`` (2 n^3 FLOPs): the fastest of
    ``repeats`` calls after ``warmup`` (the limit is what the core can reach, so the best call counts)."""
    g = torch.Generator().manual_seed(0)
    a = torch.randn(n, n, generator=g).to(dtype)
    b = torch.randn(n, n, generator=g).to(dtype)
    for _ in range(warmup):
        a @ b
    best = math.inf
    for _ in range(repeats):
        t0 = time.perf_counter()
        a @ b
        best = min(best, time.perf_counter() - t0)
    return 2.0 * n**3 / best / 1e9


def measure_limit(sizes: Sequence[int] = MATMUL_SIZES, dtypes: Sequence[torch.dtype] = (torch.float32, torch.bfloat16)
                  ) -> dict[str, dict[int, float]]:
    """dtype name -> matrix size -> achieved GFLOP/s of a square matmul on the current thread count."""
    return {str(dt).removeprefix("torch."): {n: matmul_gflops(n, dt) for n in sizes} for dt in dtypes}


# ---- counting and timing --------------------------------------------------------------------------------------
def count_flops(fn: Callable[[], Any]) -> int:
    """FLOPs of the matmul-class operations ``fn()`` runs (forward and, if it calls it, backward)."""
    with FlopCounterMode(display=False) as counter:
        fn()
    return int(counter.get_total_flops())


def adaptive_median(fn: Callable[[], Any], repeats: int, budget_s: float = TIME_BUDGET_S) -> float:
    """Median seconds of ``fn()``: one timed warm-up call, then up to ``repeats`` calls within ``budget_s``
    (at least one); a warm-up call longer than ``budget_s`` is the measurement itself."""
    t0 = time.perf_counter()
    fn()
    first = time.perf_counter() - t0
    if first > budget_s:
        return first
    n = max(1, min(repeats, int(budget_s / max(first, 1e-9))))
    warmup = 1 if first < 0.5 * budget_s else 0
    return _common.median_seconds(fn, repeats=n, warmup=warmup)


def optimiser_of(module: torch.nn.Module) -> torch.optim.Optimizer:
    """The optimiser ``configure_optimizers`` returns: an optimiser, a dict with ``optimizer``, or a
    list/tuple whose first entry is either."""
    conf = module.configure_optimizers()
    while True:
        if isinstance(conf, torch.optim.Optimizer):
            return conf
        if isinstance(conf, dict):
            conf = conf["optimizer"]
        elif isinstance(conf, (list, tuple)) and conf:
            conf = conf[0]
        else:
            raise TypeError(f"configure_optimizers returned {type(conf).__name__}, not an optimiser")


def train_step_fn(module, batch: dict[str, Any]) -> Callable[[], float]:
    """One optimisation step as Lightning's ``training_step`` would do it: zero grads, ``compute_loss(batch)``,
    ``backward``, optimiser step; returns the loss."""
    module.train()
    opt = optimiser_of(module)

    def step() -> float:
        opt.zero_grad(set_to_none=True)
        loss, _ = module.compute_loss(batch)
        loss.backward()
        opt.step()
        return float(loss.detach())

    return step


def sample_fn(model, text: str, n: int, seed: int = 0) -> Callable[[], torch.Tensor]:
    """``model.sample([text], n)`` with a fresh seeded generator per call (eval mode)."""
    model.eval()

    def draw() -> torch.Tensor:
        return model.sample([text], n, torch.Generator().manual_seed(seed))

    return draw


@dataclass
class Row:
    task: str
    method: str
    what: str
    seconds: float
    flops: int

    def gflops_per_s(self) -> float:
        return self.flops / self.seconds / 1e9

    def fraction(self, limit_gflops: float) -> float:
        return self.gflops_per_s() / limit_gflops

    def cells(self, limit_gflops: float) -> list[Any]:
        return [self.task, self.method, self.what, 1e3 * self.seconds, self.flops / 1e9, self.gflops_per_s(),
                100 * self.fraction(limit_gflops), 1e3 * self.flops / 1e9 / limit_gflops]


COLUMNS = ["task", "method", "what", "ms", "GFLOP", "GFLOP/s", "% of fp32 limit", "ms at the limit"]


def measure(task: str, method: str, what: str, fn: Callable[[], Any], repeats: int) -> Row:
    """Count ``fn``'s FLOPs (one call) and time it (median)."""
    flops = count_flops(fn)
    return Row(task, method, what, adaptive_median(fn, repeats), flops)


# ---- models -------------------------------------------------------------------------------------------------
def fresh_manifold(params: dict[str, Any], data):
    """An untrained motion manifold of the configured architecture with its normalisation set from ``data``."""
    import lightning as L

    from mmfp.config import merged_section
    from mmfp.methods.base import TaskSpec
    from mmfp.methods.manifold import ManifoldConfig, MotionManifold

    cfg = ManifoldConfig.from_dict(merged_section(params, "manifold", None, data.name))
    L.seed_everything(0, workers=False, verbose=False)
    model = MotionManifold(cfg, TaskSpec.from_task(data, 0))
    model.setup_data({"x": data.trajectories})
    return model


def supported_methods(task: str, methods: Sequence[str], params: dict[str, Any]) -> list[str]:
    """The methods of ``methods`` that model ``task``'s space (``manifold`` always)."""
    from mmfp.errors import MMFPError
    from mmfp.pipeline import runner

    out = []
    for m in methods:
        if m == MANIFOLD:
            out.append(m)
            continue
        try:
            runner.check_supported(m, task, params)
            out.append(m)
        except MMFPError:
            continue
    return out


def measure_pair(params: dict[str, Any], task: str, method: str, data, encoder, repeats: int) -> list[Row]:
    """Training step (and, for methods, sampling) rows of one (task, method) pair."""
    from mmfp.pipeline import runner

    torch.manual_seed(0)
    if method == MANIFOLD:
        model = fresh_manifold(params, data)
        return [measure(task, method, "train step", train_step_fn(model, {"x": data.trajectories}), repeats)]
    model = _common.fresh_model(params, task, method, data, encoder)
    batch = runner.text_batch(data, encoder)
    rows = [measure(task, method, "train step", train_step_fn(model, batch), repeats)]
    text = data.texts[0].text
    encoder.encode([text])  # held in the encoder's memory: sample() does not run Sentence-BERT
    rows.append(measure(task, method, f"sample {N_SAMPLES}", sample_fn(model, text, N_SAMPLES), repeats))
    return rows


# ---- report -------------------------------------------------------------------------------------------------
def load_average() -> float:
    """The CPU's 1-minute load average (NaN where the OS does not report one)."""
    return os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")


def load_line(start: float, end: float) -> str:
    return (f"1-minute load average {start:.2f} when the benchmark started and {end:.2f} when it ended, on "
            f"{os.cpu_count()} logical CPUs (the benchmark itself adds about 1; more means other processes shared "
            f"the cores and the timings are slower than on an idle CPU).")


def limit_table(limits: dict[str, dict[int, float]]) -> str:
    sizes = sorted({n for per in limits.values() for n in per})
    rows = [[dt] + [per.get(n, float("nan")) for n in sizes] + [max(per.values())] for dt, per in limits.items()]
    return _common.md_table(["dtype"] + [f"{n}^2 GFLOP/s" for n in sizes] + ["best"], rows)


def biggest_gaps(rows: Sequence[Row], limit_gflops: float, k: int = 5, min_ms: float = GAP_MIN_MS) -> list[Row]:
    """The ``k`` rows longer than ``min_ms`` with the lowest fraction of the limit."""
    long = [r for r in rows if 1e3 * r.seconds > min_ms]
    return sorted(long, key=lambda r: r.fraction(limit_gflops))[:k]


def gap_lines(rows: Sequence[Row], limit_gflops: float) -> list[str]:
    out = []
    for r in rows:
        at_limit = 1e3 * r.flops / 1e9 / limit_gflops
        out.append(f"- {r.task} / {r.method} / {r.what}: {1e3 * r.seconds:.1f} ms for {r.flops / 1e9:.3g} GFLOP = "
                   f"{r.gflops_per_s():.3g} GFLOP/s, {100 * r.fraction(limit_gflops):.1f} % of the fp32 limit; the "
                   f"counted matmuls would take {at_limit:.2f} ms at the limit, leaving "
                   f"{1e3 * r.seconds - at_limit:.1f} ms of the call outside them.")
    return out


def report(limits: dict[str, dict[int, float]], rows: Sequence[Row], command: str, repeats: int,
           load: tuple[float, float]) -> str:
    limit = max(limits["float32"].values())
    parts = [
        _common.header("Compute limit and fraction reached", command),
        load_line(*load),
        "",
        "## The limit",
        "",
        "Achieved GFLOP/s of one square matmul (the fastest of 5 calls after 2 warm-up calls), one thread. The "
        "fp32 best is the limit the fractions below refer to; bf16 (AMX tiles where the CPU has them) is shown "
        "for reference.",
        "",
        limit_table(limits),
        "",
        "## Training step and sampling, fresh models of the configured architecture",
        "",
        f"One training step = `compute_loss` + `backward` + the optimiser's step on the batch `fit` gives "
        f"`training_step`; `sample {N_SAMPLES}` = `model.sample([text], {N_SAMPLES})`. Median of up to {repeats} "
        f"calls after a warm-up call (fewer within {TIME_BUDGET_S:g} s; a call longer than that is timed once). "
        f"GFLOP: matmul-class operations counted by `torch.utils.flop_counter.FlopCounterMode` (forward + "
        f"backward); element-wise work is not counted, so "
        f"the fraction is a lower bound on the CPU's utilisation. Text encoding (Sentence-BERT) is excluded here: "
        f"the text is encoded once before timing and held in memory; it is measured in the latency benchmark. "
        f"`ms at the limit` = the counted GFLOP at the fp32 limit.",
        "",
        _common.md_table(COLUMNS, [r.cells(limit) for r in rows]),
        "",
        "## Biggest gaps",
        "",
        f"The rows longer than {GAP_MIN_MS:g} ms with the lowest fraction of the fp32 limit "
        f"({limit:.0f} GFLOP/s):",
        "",
        *gap_lines(biggest_gaps(rows, limit), limit),
    ]
    return "\n".join(parts)


# ---- command line -------------------------------------------------------------------------------------------
def default_methods() -> list[str]:
    from mmfp.methods.registry import method_names

    return [MANIFOLD] + method_names()


def parse_args(argv: Sequence[str] | None) -> argparse.Namespace:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--tasks", nargs="+", default=list(_common.TASKS))
    ap.add_argument("--methods", nargs="+", default=None, help=f"default: {MANIFOLD} and every registered method")
    ap.add_argument("--repeats", type=int, default=10)
    ap.add_argument("--no-report", action="store_true", help="print only; do not write reports/benchmarks/limits.md")
    return ap.parse_args(argv)


def main(argv: Sequence[str] | None = None) -> list[Row]:
    args = parse_args(argv)
    torch.set_num_threads(1)
    from mmfp import tasks
    from mmfp.text.encoder import TextEncoder

    t_start, load_start = time.perf_counter(), load_average()
    params = _common.load_params()
    limits = measure_limit()
    limit = max(limits["float32"].values())
    print(limit_table(limits))
    encoder = TextEncoder.from_params(params)
    rows: list[Row] = []
    for task in args.tasks:
        data = tasks.load(task, params)
        for method in supported_methods(task, args.methods or default_methods(), params):
            for r in measure_pair(params, task, method, data, encoder, args.repeats):
                rows.append(r)
                print(_common.md_table(COLUMNS, [r.cells(limit)]).splitlines()[-1], flush=True)
    command = " ".join(["python benchmarks/limits.py", *(sys.argv[1:] if argv is None else argv)])
    text = report(limits, rows, command, args.repeats, (load_start, load_average()))
    print("\n".join(gap_lines(biggest_gaps(rows, limit), limit)))
    if not args.no_report:
        print(f"wrote {_common.write_report('limits', text)}")
    print(f"wall time {time.perf_counter() - t_start:.1f} s")
    return rows


if __name__ == "__main__":
    main()
