"""Shared plumbing of the benchmark suite: where reports go, the header every report starts with, timing,
models to time, and markdown tables.

Every benchmark prints its figures and writes ``reports/benchmarks/<name>.md`` starting with :func:`header`
(CPU, threads, torch, commit, date), so a report says on what it was measured.
"""

from __future__ import annotations

import os
import platform
import statistics
import time
from datetime import datetime, timezone
from pathlib import Path
from typing import Any, Callable, Sequence

os.environ.setdefault("HF_HUB_OFFLINE", "1")
os.environ.setdefault("TRANSFORMERS_OFFLINE", "1")

REPO = Path(__file__).resolve().parents[1]
REPORTS = REPO / "reports" / "benchmarks"
TASKS = ("toy2d", "pouring", "waving")


def cpu_model() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def matmul_gflops(dtype_name: str = "float32", size: int = 1024) -> float:
    """GFLOP/s of one ``size``-square matmul on one thread (best of 5 after 2 warm-ups): how fast this host is.
    Hosts of the same kind differ by 2-3x (an AMX Xeon: ~158 float32; an AVX-512 EPYC: ~58), so every
    report says which it ran on."""
    import time

    import torch

    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        dtype = getattr(torch, dtype_name)
        a, b = torch.randn(size, size, dtype=dtype), torch.randn(size, size, dtype=dtype)
        best = float("inf")
        for k in range(7):
            t0 = time.perf_counter()
            a @ b
            if k >= 2:
                best = min(best, time.perf_counter() - t0)
        return 2 * size ** 3 / best / 1e9
    finally:
        torch.set_num_threads(threads)


def header(title: str, command: str, commit: str | None = None) -> str:
    """Markdown header: title, the command that wrote the report, machine, threads, torch, commit (``commit``, the
    one measured, where it is not this checkout's HEAD: a clone's), date."""
    import torch

    from mmfp.pipeline.tracking import git_commit

    return "\n".join([
        f"# {title}",
        "",
        f"Written by `{command}`. Machine: {cpu_model()}, {os.cpu_count()} logical CPUs; torch {torch.__version__}, "
        f"{torch.get_num_threads()} thread(s); commit `{(commit or git_commit(REPO))[:12]}`; "
        f"{datetime.now(timezone.utc).strftime('%Y-%m-%d %H:%M UTC')}. One thread's 1024^2 matmul: "
        f"{matmul_gflops('float32'):.0f} GFLOP/s float32, {matmul_gflops('bfloat16'):.0f} bfloat16.",
        "",
    ])


def command_line(script: str, argv: Sequence[str] | None) -> str:
    """``python benchmarks/<script> ARGS`` as run, with file paths shortened to their names (reports hold no
    absolute paths)."""
    import sys

    args = list(sys.argv[1:] if argv is None else argv)
    shown = []
    for arg in args:
        key, sep, value = arg.rpartition("=") if "=" in arg and not arg.startswith("-") else ("", "", arg)
        if "/" in value:
            value = Path(value).name
        shown.append(f"{key}{sep}{value}")
    return " ".join(["python", f"benchmarks/{script}", *shown])


def write_report(name: str, text: str) -> Path:
    """Write ``reports/benchmarks/<name>.md`` atomically and return its path."""
    REPORTS.mkdir(parents=True, exist_ok=True)
    out = REPORTS / f"{name}.md"
    tmp = out.with_suffix(".md.tmp")
    tmp.write_text(text.rstrip() + "\n")
    tmp.replace(out)
    return out


def md_table(columns: Sequence[str], rows: Sequence[Sequence[Any]]) -> str:
    def cell(v: Any) -> str:
        if isinstance(v, float):
            return f"{v:.3g}" if abs(v) < 1000 else f"{v:.0f}"
        return str(v)

    lines = ["| " + " | ".join(columns) + " |", "|" + "|".join("---" for _ in columns) + "|"]
    lines += ["| " + " | ".join(cell(v) for v in row) + " |" for row in rows]
    return "\n".join(lines)


def median_seconds(fn: Callable[[], Any], repeats: int = 20, warmup: int = 3, min_time: float = 0.0) -> float:
    """Median wall seconds of ``fn()`` over ``repeats`` calls after ``warmup`` calls (more calls until
    ``min_time`` seconds were spent, for very short functions)."""
    for _ in range(warmup):
        fn()
    times: list[float] = []
    spent = 0.0
    while len(times) < repeats or spent < min_time:
        t0 = time.perf_counter()
        fn()
        dt = time.perf_counter() - t0
        times.append(dt)
        spent += dt
    return statistics.median(times)


def load_params(profile: str | None = None) -> dict[str, Any]:
    """The repository's params.yaml (optionally under a profile), as the pipeline composes it."""
    from mmfp.config import load_params as _load

    if profile:
        os.environ["MMFP_PROFILE"] = profile
    return _load(REPO / "params.yaml")


def trained_or_fresh(params: dict[str, Any], task: str, method: str, checkpoint: str | None = None):
    """(model with its text encoder, provenance): ``checkpoint`` if given, else the newest finished MLflow run of
    (task, method), else a freshly initialised model of the configured architecture (same shapes, so the same
    cost; its samples are meaningless). Fresh two-stage models get a fresh manifold; every fresh model has its
    normalisation set from the task's data (``setup_data``), as training would."""
    from mmfp import tasks
    from mmfp.errors import MMFPError
    from mmfp.pipeline import runner
    from mmfp.text.encoder import TextEncoder

    data = tasks.load(task, params)
    if checkpoint:
        model, _ = runner.load_model(params, task, method, checkpoint=Path(checkpoint), data=data)
        return model, f"checkpoint {Path(checkpoint).name}"
    try:
        model, run_id = runner.load_model(params, task, method, data=data)
        return model, f"MLflow run {run_id[:8]}"
    except MMFPError:
        pass
    return fresh_model(params, task, method, data, TextEncoder.from_params(params)), "untrained (configured architecture)"


def fresh_model(params: dict[str, Any], task: str, method: str, data, encoder):
    """An untrained ``method`` model for ``data`` with normalisation set from it (no optimisation steps)."""
    import lightning as L

    from mmfp.config import merged_section
    from mmfp.methods.base import TaskSpec
    from mmfp.methods.manifold import ManifoldConfig, MotionManifold
    from mmfp.pipeline import runner

    cls = runner.check_supported(method, task, params)
    cfg = runner.method_config(params, method, task)
    L.seed_everything(0, workers=False, verbose=False)
    if cls.needs_manifold:
        mcfg = ManifoldConfig.from_dict(merged_section(params, "manifold", None, task))
        manifold = MotionManifold(mcfg, TaskSpec.from_task(data, 0))
        manifold.setup_data({"x": data.trajectories})
        model = cls(cfg, TaskSpec.from_task(data, encoder.dim), manifold)
    else:
        model = cls(cfg, TaskSpec.from_task(data, encoder.dim))
    batch = runner.text_batch(data, encoder)
    model.setup_data(batch)
    model.eval()
    model.after_fit(batch)
    if hasattr(model, "fit_prior"):  # MMP: its GMM prior is fitted on the demos' codes after training
        model.fit_prior(data.trajectories)
    return model.attach_text_encoder(encoder)


# --- benchmarks that score the models a `dvc repro` left in a workspace (level1_mmd, sample_spread) ---

def workspace_arguments(ap, seeds: Sequence[int], n: int, out: Path) -> None:
    """The shared options: --workspace, --task, --method, --seeds, -n (samples per text), --out (or - to print)."""
    ap.add_argument("--workspace", type=Path, default=REPO, help="a workspace whose dvc repro left the models")
    ap.add_argument("--task", action="append", help="default: every pipeline task")
    ap.add_argument("--method", action="append", help="default: every pipeline method of the task")
    ap.add_argument("--seeds", type=int, nargs="+", default=list(seeds))
    ap.add_argument("-n", type=int, default=n, help="samples per text")
    ap.add_argument("--out", default=str(out), help="markdown report, or - to print it")


def pipeline_methods(params: Any, task: str) -> list[str]:
    """The methods the pipeline trains on ``task`` (``pipeline.models`` and ``pipeline.latent_models``), in order."""
    pipe = params["pipeline"]
    return [m.split("/", 1)[1] for m in [*pipe["models"], *pipe["latent_models"]] if m.split("/", 1)[0] == task]


def workspace_models(workspace: Path, params: Any, task: str, data: Any, methods: Sequence[str] | None,
                     seeds: Sequence[int]):
    """Yield (method, seed, model) for each ``artifacts/models/<task>/<method>/seed<S>.pt`` of ``workspace``
    (default methods: :func:`pipeline_methods`), loaded like ``mmfp evaluate`` does; a missing one is reported
    on stderr and skipped."""
    import sys

    from mmfp.pipeline.runner import load_model

    for method in methods or pipeline_methods(params, task):
        for seed in seeds:
            ckpt = workspace / "artifacts" / "models" / task / method / f"seed{seed}.pt"
            if not ckpt.is_file():
                print(f"{task}/{method} seed {seed}: no model at {ckpt.name}, skipped", file=sys.stderr)
                continue
            model, _ = load_model(params, task, method, None, ckpt, data=data)
            yield method, seed, model


def workspace_report(title: str, script: str, argv: Sequence[str] | None, doc: str, sections: Sequence[str],
                     out: str) -> None:
    """Header, the script docstring's third paragraph on (what the report measures), the sections; written to
    ``out`` or printed (``-``)."""
    write_or_print("\n".join([header(title, command_line(script, argv)), doc.split("\n\n", 2)[2].strip(), "",
                              *sections]), out)


def write_or_print(text: str, out: str) -> None:
    """Print the report (``out`` is ``-``) or write it to ``out``."""
    if out == "-":
        print(text)
    else:
        Path(out).write_text(text)
        print(f"wrote {out}")
