"""Benchmark: peak memory (RSS) of training and of sampling 10,000 trajectories, per task.

Every measurement runs in its own fresh Python process (this file with ``--child``, one torch thread), which reads
its peak resident set size with ``resource.getrusage(RUSAGE_SELF).ru_maxrss`` and prints it as one JSON line. Each
child also reports its RSS right after its imports and its model / data / text encoder were loaded (the baseline),
so that the increment of the measured work is visible.

Per task:

* training MMFP for ``--steps`` optimiser steps per stage (the motion manifold, then the latent flow; params
  overrides ``manifold.<task>.steps`` and ``methods.mmfp.<task>.steps``), and a trajectory-space baseline (DDPM)
  for as many steps, through ``runner.fit_manifold`` / ``runner.fit_method`` without MLflow. Every step sees a
  batch of the same size, so memory peaks within the first steps: a short run gives the peak of a full one.
* sampling 10,000 trajectories for one training text with MMFP (a trained model if MLflow records one, else an
  untrained model of the configured architecture: memory does not depend on the weights), (a) in memory with
  ``model.sample([text], 10000)`` and (b) as ``mmfp sample --out FILE.npz`` does it
  (``mmfp.pipeline.inference.sample_text``: chunks of ``sampling.chunk_size`` streamed into the ``.npz``),
  next to the size of the samples themselves (10,000 x T x prod(Q) x 4 bytes);
* where (b)'s memory goes: its parts (first text vector, latent ODE of one chunk, decoding of one chunk) in one
  more process, the peak reset (``/proc/self/clear_refs``) before each part.

    python benchmarks/memory.py [--tasks toy2d pouring waving] [--steps 100]
"""

from __future__ import annotations

import argparse
import gc
import json
import math
import os
import resource
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Sequence

os.environ.setdefault("HF_HUB_OFFLINE", "1")
os.environ.setdefault("TRANSFORMERS_OFFLINE", "1")
REPO = Path(__file__).resolve().parents[1]
if str(REPO) not in sys.path:
    sys.path.insert(0, str(REPO))

N_SAMPLES = 10_000
DEFAULT_STEPS = 100
BASELINE_METHOD = "ddpm"
RESULT_PREFIX = "MEMORY_RESULT "  # the child's one line of JSON on stdout starts with this
BYTES_PER_VALUE = 4  # float32
MIB = 1024 * 1024
CHILD_TIMEOUT_S = 600
COLUMNS = ("task", "what", "peak RSS MiB", "RSS after load MiB", "increment MiB", "peak during load MiB",
           "output size MiB", "s")


# ---- reading memory --------------------------------------------------------------------------------------------


def maxrss_to_mib(maxrss: int, platform: str = sys.platform) -> float:
    """``ru_maxrss`` in MiB: the kernel gives KiB on Linux, bytes on macOS."""
    return maxrss / MIB if platform == "darwin" else maxrss / 1024


def peak_rss_mib() -> float:
    """This process's peak resident set size so far, in MiB."""
    return maxrss_to_mib(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss)


def current_rss_mib() -> float:
    """This process's resident set size now, in MiB (``/proc/self/statm``; the peak where that is unreadable)."""
    try:
        resident_pages = int(Path("/proc/self/statm").read_text().split()[1])
    except (OSError, IndexError, ValueError):
        return peak_rss_mib()
    return resident_pages * os.sysconf("SC_PAGE_SIZE") / MIB


def output_mib(n: int, T: int, q_shape: Sequence[int]) -> float:
    """MiB of ``n`` float32 trajectories of ``T`` configurations of shape ``q_shape``."""
    return n * T * math.prod(q_shape) * BYTES_PER_VALUE / MIB


# ---- results ---------------------------------------------------------------------------------------------------


@dataclass
class Measurement:
    """One child's figures: peak RSS, RSS after its loads (baseline) and the peak up to then, in MiB."""

    task: str
    what: str
    peak_mib: float
    load_mib: float
    load_peak_mib: float
    output_mib: float | None = None
    seconds: float = 0.0
    note: str = ""

    @property
    def increment_mib(self) -> float:
        """What the measured work added to the peak, over the RSS it started from."""
        return self.peak_mib - self.load_mib

    def row(self) -> list[Any]:
        """The table's cells (MiB rounded; blank where not measured)."""
        def mib(v: float | None, digits: int = 0) -> Any:
            return "" if v is None or math.isnan(v) else round(v, digits) if digits else round(v)

        return [self.task, self.what, mib(self.peak_mib), mib(self.load_mib), mib(self.increment_mib),
                mib(self.load_peak_mib), mib(self.output_mib, 1), round(self.seconds, 1)]


def emit(result: dict[str, Any]) -> None:
    """Print a child's result as its one ``RESULT_PREFIX`` JSON line."""
    print(RESULT_PREFIX + json.dumps(result), flush=True)


def parse_child_output(stdout: str) -> list[dict[str, Any]]:
    """The JSON results a child printed (lines starting with ``RESULT_PREFIX``); an error if there are none."""
    found = [json.loads(line[len(RESULT_PREFIX):]) for line in stdout.splitlines() if line.startswith(RESULT_PREFIX)]
    if not found:
        raise ValueError(f"no {RESULT_PREFIX.strip()} line in the child's output")
    return found


def _last_line(text: str) -> str:
    lines = [line for line in text.strip().splitlines() if line.strip()]
    return lines[-1][:300] if lines else ""


def run_child(args: Sequence[str], timeout_s: int = CHILD_TIMEOUT_S) -> list[dict[str, Any]]:
    """Run this file as a fresh ``--child`` process on one thread; its results, or RuntimeError with its last line."""
    env = {**os.environ, "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1", "HF_HUB_OFFLINE": "1",
           "TRANSFORMERS_OFFLINE": "1", "PYTHONWARNINGS": "ignore"}
    proc = subprocess.run([sys.executable, str(Path(__file__).resolve()), "--child", *args], capture_output=True,
                          text=True, cwd=REPO, env=env, timeout=timeout_s)
    if proc.returncode != 0:
        raise RuntimeError(f"child {' '.join(args)} exited {proc.returncode}: {_last_line(proc.stderr)}")
    return parse_child_output(proc.stdout)


# ---- children --------------------------------------------------------------------------------------------------


def _child_setup() -> None:
    import torch

    torch.set_num_threads(1)


def _training_params(task: str, steps: int) -> dict[str, Any]:
    """params.yaml with ``steps`` optimiser steps for the manifold, MMFP and the baseline on ``task``."""
    from benchmarks._common import load_params
    from mmfp.config import apply_overrides

    params = load_params()
    apply_overrides(params, {"manifold": {task: {"steps": steps}},
                             "methods": {"mmfp": {task: {"steps": steps}}, BASELINE_METHOD: {task: {"steps": steps}}}})
    return params


def child_train(task: str, method: str, steps: int) -> list[dict[str, Any]]:
    """Peak RSS of training ``method`` on ``task`` for ``steps`` steps (per stage); baseline after the imports,
    the task's data and the text encoder were loaded."""
    import lightning  # noqa: F401 - imported before the baseline: its import is not training memory

    from mmfp import tasks
    from mmfp.pipeline import runner
    from mmfp.text.encoder import TextEncoder

    params = _training_params(task, steps)
    data = tasks.load(task, params)
    encoder = TextEncoder.from_params(params)
    encoder.dim  # loads the sentence model
    load, load_peak = current_rss_mib(), peak_rss_mib()
    results = []
    t0 = time.perf_counter()
    manifold = None
    if runner.check_supported(method, task, params).needs_manifold:
        manifold = runner.fit_manifold(params, data, seed=0, progress=False)
        results.append({"what": f"train {method}: manifold stage ({steps} steps)", "peak_mib": peak_rss_mib(),
                        "load_mib": load, "load_peak_mib": load_peak, "seconds": time.perf_counter() - t0,
                        "note": f"RSS after the stage {current_rss_mib():.0f} MiB"})
    runner.fit_method(params, method, data, encoder, seed=0, manifold=manifold, progress=False)
    stage = "manifold + flow stages" if manifold is not None else "trajectory space"
    results.append({"what": f"train {method}: {stage} ({steps} steps{' each' if manifold is not None else ''})",
                    "peak_mib": peak_rss_mib(), "load_mib": load, "load_peak_mib": load_peak,
                    "seconds": time.perf_counter() - t0})
    return results


def _sampling_model(task: str):
    """(params, model, provenance, text, data) for sampling MMFP on ``task``; an untrained model samples with
    ``sampling.max_redraws`` 0 (its motions would all be rejected and redrawn)."""
    from benchmarks._common import load_params, trained_or_fresh
    from mmfp import tasks

    params = load_params()
    model, provenance = trained_or_fresh(params, task, "mmfp")
    if provenance.startswith("untrained"):
        params["sampling"]["max_redraws"] = 0
    data = tasks.load(task, params)
    return params, model, provenance, data.texts[0].text, data


def child_sample(task: str, mode: str, n: int = N_SAMPLES) -> list[dict[str, Any]]:
    """Peak RSS of drawing ``n`` MMFP trajectories for one text: ``mode`` "memory" (``model.sample``) or "stream"
    (``sample_text`` into an ``.npz``, as ``mmfp sample --out`` does); baseline after the model was loaded."""
    import torch

    from mmfp.pipeline.inference import sample_text, sampling_settings

    params, model, provenance, text, _ = _sampling_model(task)
    size = output_mib(n, int(model.spec.T), model.spec.q_shape)
    chunk, _ = sampling_settings(params)
    redraws = int(params["sampling"].get("max_redraws", 0))
    with tempfile.TemporaryDirectory() as tmp:
        if mode == "memory":
            load, load_peak = current_rss_mib(), peak_rss_mib()
            t0 = time.perf_counter()
            with torch.no_grad():
                x = model.sample([text], n)
            what, note = f"sample {n} in memory (MMFP.sample)", f"shape {tuple(x.shape)}; {provenance}"
        else:
            ckpt = model.save(Path(tmp) / "model.pt")  # sample_text loads its model itself, as `mmfp sample` does
            del model
            gc.collect()
            load, load_peak = current_rss_mib(), peak_rss_mib()
            t0 = time.perf_counter()
            out = Path(tmp) / "samples.npz"
            s = sample_text(params, task, "mmfp", text, n, seed=0, checkpoint=ckpt, npz=out)
            what = f"sample {n} streamed to .npz (mmfp sample)"
            note = (f"chunk_size {chunk}, max_redraws {redraws}, {s.redrawn} redrawn; file "
                    f"{out.stat().st_size / MIB:.1f} MiB; baseline incl. the model, before sample_text loads it "
                    f"again; {provenance}")
        seconds = time.perf_counter() - t0
    return [{"what": what, "peak_mib": peak_rss_mib(), "load_mib": load, "load_peak_mib": load_peak,
             "output_mib": size, "seconds": seconds, "note": note}]


def reset_peak() -> bool:
    """Reset this process's peak RSS to its current RSS (Linux: ``5`` into ``/proc/self/clear_refs``, which
    ``ru_maxrss`` follows); False where that is not possible."""
    before = peak_rss_mib()
    try:
        Path("/proc/self/clear_refs").write_text("5")
    except OSError:
        return False
    return peak_rss_mib() <= before


def child_fast_parts(task: str) -> list[dict[str, Any]]:
    """Peak RSS of the parts of ``mmfp sample``'s fast path (:class:`FastSampler`, as ``sample_text`` builds it),
    each over the RSS just before it, the peak reset in between: the first text vector (with ``sampling.text_dtype``
    other than float32 it makes a reduced-precision copy of the text model) and one chunk of latent ODE + decoding.
    The model gets a new text encoder, as ``load_model`` gives it (nothing encoded in memory yet)."""
    import torch

    from mmfp.methods.fast_sampling import FastSampler
    from mmfp.pipeline.inference import check_request, sampling_settings
    from mmfp.text.encoder import TextEncoder

    params, model, provenance, text, _ = _sampling_model(task)
    model.attach_text_encoder(TextEncoder.from_params(params))
    dtype = str(params["sampling"].get("text_dtype", "float32"))
    chunk, fraction = sampling_settings(params)
    chunk = min(N_SAMPLES, check_request(model, N_SAMPLES, chunk, fraction))
    sampler = FastSampler(model, dtype)
    results = []

    def part(what: str, fn, out: float | None = None) -> Any:
        reset = reset_peak()
        load = current_rss_mib()
        t0 = time.perf_counter()
        value = fn()
        note = "" if reset else "peak not reset: includes the parts before; "
        results.append({"what": what, "peak_mib": peak_rss_mib(), "load_mib": load, "load_peak_mib": load,
                        "output_mib": out, "seconds": time.perf_counter() - t0,
                        "note": f"{note}RSS after {current_rss_mib():.0f} MiB; {provenance}"})
        return value

    vec = part(f"fast path part: first text vector (text_dtype {dtype})", lambda: sampler.text_vector(text))
    with torch.inference_mode():
        tau = model.condition(model.flow.h(vec[None]))[0]
    z0 = torch.randn(chunk, sampler.m, generator=torch.Generator().manual_seed(0))
    z = part(f"fast path part: latent ODE of one chunk ({chunk})", lambda: sampler.latent(tau, z0))
    part(f"fast path part: decode one chunk ({chunk})", lambda: sampler.decode(z),
         output_mib(chunk, int(model.spec.T), model.spec.q_shape))
    return results


def child_alloc(mib: int) -> list[dict[str, Any]]:
    """Peak RSS of allocating and touching a ``mib`` MiB float32 tensor (checks the RSS reading itself)."""
    import torch

    load, load_peak = current_rss_mib(), peak_rss_mib()
    t0 = time.perf_counter()
    x = torch.ones(mib * MIB // BYTES_PER_VALUE, dtype=torch.float32)
    return [{"what": f"allocate {mib} MiB", "peak_mib": peak_rss_mib(), "load_mib": load, "load_peak_mib": load_peak,
             "output_mib": x.numel() * BYTES_PER_VALUE / MIB, "seconds": time.perf_counter() - t0}]


def child_main(argv: Sequence[str]) -> int:
    """``--child train TASK METHOD STEPS`` | ``--child sample TASK memory|stream`` | ``--child fast_parts TASK``
    | ``--child alloc MIB``."""
    _child_setup()
    kind, *rest = argv
    if kind == "train":
        results = child_train(rest[0], rest[1], int(rest[2]))
    elif kind == "sample":
        results = child_sample(rest[0], rest[1])
    elif kind == "fast_parts":
        results = child_fast_parts(rest[0])
    elif kind == "alloc":
        results = child_alloc(int(rest[0]))
    else:
        raise SystemExit(f"unknown child {kind!r}")
    for r in results:
        emit(r)
    return 0


# ---- the benchmark ---------------------------------------------------------------------------------------------


def child_jobs(task: str, steps: int) -> list[list[str]]:
    """The children measured for ``task``, in order."""
    return [["train", task, "mmfp", str(steps)], ["train", task, BASELINE_METHOD, str(steps)],
            ["sample", task, "memory"], ["sample", task, "stream"], ["fast_parts", task]]


def measure(task_names: Sequence[str], steps: int) -> list[Measurement]:
    """Every child of every task, each in its own process; a failing child is a row saying why."""
    rows: list[Measurement] = []
    for task in task_names:
        for job in child_jobs(task, steps):
            t0 = time.perf_counter()
            try:
                results = run_child(job)
            except (RuntimeError, ValueError, subprocess.TimeoutExpired) as exc:
                rows.append(Measurement(task, " ".join(job[:1] + job[2:]), math.nan, math.nan, math.nan,
                                        seconds=time.perf_counter() - t0, note=f"failed: {exc}"))
                print(f"{task}: {' '.join(job)} failed: {exc}", file=sys.stderr)
                continue
            for r in results:
                r["load_peak_mib"] = max(r["load_peak_mib"], r["load_mib"])  # ru_maxrss lags RSS by a few pages
                m = Measurement(task=task, **r)
                rows.append(m)
                print(f"{task:8s} {m.what:52s} peak {m.peak_mib:7.0f} MiB  after load {m.load_mib:6.0f} MiB  "
                      f"+{m.increment_mib:6.0f} MiB  ({m.seconds:.1f} s)", flush=True)
    return rows


def report(rows: Sequence[Measurement], steps: int, command: str, wall_s: float) -> str:
    """The markdown report: header, table, notes per row, how it was measured."""
    from benchmarks._common import header, md_table

    notes = [f"- {m.task}, {m.what}: {m.note}" for m in rows if m.note]
    return "\n".join([
        header("Peak memory of training and of sampling 10,000 trajectories", command),
        md_table(COLUMNS, [m.row() for m in rows]),
        "",
        "Peak RSS: `ru_maxrss` of a fresh process per measurement (one torch thread). RSS after load: its resident "
        "set once the imports, the task's data, the text encoder and (sampling) the model were loaded; increment = "
        "peak - that. Peak during load: `ru_maxrss` at that point (a peak equal to it: the work did not raise it). "
        f"Output size: samples x T x prod(Q) x 4 bytes. s: seconds of the measured work. Training runs {steps} "
        "optimiser steps per stage: every step sees a batch of the same size, so the peak is reached within the "
        "first steps and a full-length run peaks at the same level. A two-stage training's second row is the peak "
        "of the whole process (manifold and flow stage). The `fast path part` rows split `mmfp sample`'s path "
        "(`FastSampler`) in one more process, the peak reset (`/proc/self/clear_refs`) before each part and the "
        "increment taken over the RSS just before it.",
        "",
        *notes,
        "",
        f"Whole benchmark: {wall_s:.0f} s wall.",
    ])


def main(argv: Sequence[str] | None = None) -> int:
    """Measure, print and write ``reports/benchmarks/memory.md``."""
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv[:1] == ["--child"]:
        return child_main(argv[1:])
    from benchmarks._common import TASKS, write_report

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--tasks", nargs="+", default=list(TASKS), choices=list(TASKS))
    ap.add_argument("--steps", type=int, default=DEFAULT_STEPS, help="optimiser steps per training stage")
    args = ap.parse_args(argv)
    if args.steps < 1:
        ap.error("--steps must be >= 1")
    import torch

    torch.set_num_threads(1)  # the header reports the children's thread count
    t0 = time.perf_counter()
    rows = measure(args.tasks, args.steps)
    wall = time.perf_counter() - t0
    command = f"python benchmarks/memory.py --tasks {' '.join(args.tasks)} --steps {args.steps}"
    out = write_report("memory", report(rows, args.steps, command, wall))
    from benchmarks._common import md_table

    print()
    print(md_table(COLUMNS, [m.row() for m in rows]))
    print(f"\nwrote {out.relative_to(REPO)} ({wall:.0f} s)")
    return 1 if any(m.note.startswith("failed") for m in rows) else 0


if __name__ == "__main__":
    sys.exit(main())
