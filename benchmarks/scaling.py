"""Benchmark: how the cost of training steps and sampling grows with the horizon T, the number of demonstrations
N and the samples per call, on one thread, with a log-log plot.

- T (480, 960, 1920): pouring (SE(3)) and waving (R^7) demonstrations resampled in time (:func:`resample_time`:
  linear interpolation of R^n values and of SE(3) translations over a normalised time axis, geodesic
  interpolation R_a exp(w log(R_a^T R_b)) of rotations); fresh models are built on each resampled task (their
  input sizes follow T). Measured: one training step and ``sample([text], 100)``.
- N (10, 100, 1000): waving demonstrations replicated (:func:`replicate_demos`: demo k is a copy of demo
  k mod N0, the copies jittered by Gaussian noise; with the annotations and attributes copied along). The
  models' shapes do not depend on N, so each is built once; measured per N: ``setup_data`` (the normalisation
  ``fit`` computes first) and one training step with all N demos in the batch ``fit`` passes.
- samples per call (1, 100, 10,000): ``sample([text], n)`` on toy2d.

Each series gets the least-squares slope of log(time) over log(size) (its exponent); exponents above
``WORSE_THAN_LINEAR`` are flagged. Text encoding is excluded (texts are encoded once before timing).

    python benchmarks/scaling.py [--quick]

Writes ``reports/benchmarks/scaling.md`` and ``reports/benchmarks/scaling.png``.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import os
import sys
import time
from collections import defaultdict
from dataclasses import dataclass, field
from functools import partial
from pathlib import Path
from typing import Any, Sequence

os.environ.setdefault("HF_HUB_OFFLINE", "1")
sys.path.insert(0, str(Path(__file__).resolve().parent))

import torch  # noqa: E402

import _common  # noqa: E402
import limits  # noqa: E402

WORSE_THAN_LINEAR = 1.15
METHODS = ("manifold", "mmfp", "ddpm", "fm", "tcvae")
FULL = {"T": (480, 960, 1920), "N": (10, 100, 1000), "samples": (1, 100, 10_000)}
QUICK = {"T": (480, 960), "N": (10, 100), "samples": (1, 100)}
T_TASKS = ("pouring", "waving")
N_TASK = "waving"
SAMPLES_TASK = "toy2d"
T_SAMPLES = 100  # samples per call on the T axis
JITTER = 0.01  # replicated demos: noise std as a fraction of the data's per-coordinate std
AXIS_LABEL = {"T": "horizon T (steps)", "N": "demonstrations N", "samples": "samples per call"}


# ---- data transformations ------------------------------------------------------------------------------------
def _interp_weights(T_old: int, T_new: int) -> tuple[torch.Tensor, torch.Tensor]:
    """For ``T_new`` points on the normalised time axis [0, 1] of ``T_old`` steps: the left neighbour index
    i0 (T_new,) in [0, T_old - 2] and the weight w (T_new,) in [0, 1] of the right one."""
    pos = torch.linspace(0.0, 1.0, T_new, dtype=torch.float64) * (T_old - 1)
    i0 = pos.floor().long().clamp(0, T_old - 2)
    return i0, pos - i0


def resample_time(x: torch.Tensor, T_new: int, space: str) -> torch.Tensor:
    """Trajectories x (N, T, *Q) -> (N, T_new, *Q) over the same normalised time axis, first and last steps
    kept. R^n: linear interpolation. SE(3) (N, T, 4, 4): translations linearly, rotations along the geodesic
    R_a exp(w log(R_a^T R_b))."""
    from mmfp.core.geometry import so3_exp, so3_log

    i0, w = _interp_weights(x.shape[1], T_new)
    a, b = x[:, i0].double(), x[:, i0 + 1].double()
    if space != "SE3":
        wb = w.view(1, -1, *([1] * (x.dim() - 2)))
        return (a * (1 - wb) + b * wb).to(x.dtype)
    Ra, Rb = a[..., :3, :3], b[..., :3, :3]
    delta = so3_log(Ra.transpose(-1, -2) @ Rb)  # (N, T_new, 3)
    out = torch.zeros(x.shape[0], T_new, 4, 4, dtype=torch.float64)
    out[..., :3, :3] = Ra @ so3_exp(delta * w.view(1, -1, 1))
    out[..., :3, 3] = a[..., :3, 3] * (1 - w.view(1, -1, 1)) + b[..., :3, 3] * w.view(1, -1, 1)
    out[..., 3, 3] = 1.0
    return out.to(x.dtype)


def resample_task(data, T_new: int):
    """The task's data with every demonstration resampled to ``T_new`` steps (:func:`resample_time`)."""
    return dataclasses.replace(data, trajectories=resample_time(data.trajectories, T_new, data.space))


def replicate_demos(data, n: int, noise: float = JITTER, seed: int = 0):
    """The task's data with ``n`` demonstrations: demo k is demo k mod N0 (the first n demos when n <= N0), its
    annotations and attributes copied; every copy k >= N0 gets Gaussian noise of ``noise`` times the data's
    per-coordinate std (SE(3): translations only, so rotations stay valid)."""
    x0 = data.trajectories
    src = torch.arange(n) % x0.shape[0]
    x = x0[src].clone()
    g = torch.Generator().manual_seed(seed)
    copies = torch.arange(n) >= x0.shape[0]
    if bool(copies.any()):
        if data.space == "SE3":
            p = x[copies, :, :3, 3]
            x[copies, :, :3, 3] = p + noise * x0[..., :3, 3].std(dim=(0, 1)) * torch.randn(p.shape, generator=g)
        else:
            v = x[copies]
            x[copies] = v + noise * x0.std(dim=(0, 1)) * torch.randn(v.shape, generator=g)
    by_demo: dict[int, list[tuple[str, int]]] = defaultdict(list)
    for i, text, level in data.annotations:
        by_demo[i].append((text, level))
    annotations = [(k, text, level) for k, i in enumerate(src.tolist()) for text, level in by_demo[i]]
    attributes = [dict(data.attributes[i]) for i in src.tolist()]
    return dataclasses.replace(data, trajectories=x, annotations=annotations, attributes=attributes)


# ---- exponents -----------------------------------------------------------------------------------------------
def loglog_slope(sizes: Sequence[float], values: Sequence[float]) -> float:
    """Least-squares slope of log(values) over log(sizes) (the exponent k of values ~ sizes^k)."""
    if len(sizes) != len(values) or len(sizes) < 2:
        raise ValueError("need at least two (size, value) points")
    lx = [math.log(s) for s in sizes]
    ly = [math.log(v) for v in values]
    mx, my = sum(lx) / len(lx), sum(ly) / len(ly)
    sxx = sum((a - mx) ** 2 for a in lx)
    if sxx == 0:
        raise ValueError("sizes must not all be equal")
    return sum((a - mx) * (b - my) for a, b in zip(lx, ly)) / sxx


@dataclass
class Series:
    """Wall seconds of one measured quantity (``what``) of (task, method) over the sizes of one axis."""

    axis: str
    task: str
    method: str
    what: str
    sizes: list[int] = field(default_factory=list)
    seconds: list[float] = field(default_factory=list)

    @property
    def label(self) -> str:
        return f"{self.task}/{self.method} {self.what}"

    def exponent(self) -> float:
        return loglog_slope(self.sizes, self.seconds)

    def last_slope(self) -> float:
        """Slope between the two largest sizes."""
        return loglog_slope(self.sizes[-2:], self.seconds[-2:])

    def flagged(self, threshold: float = WORSE_THAN_LINEAR) -> bool:
        return self.exponent() > threshold


class Recorder:
    """Collects (size, seconds) points into :class:`Series` and prints each one as it is measured."""

    def __init__(self) -> None:
        self.series: dict[tuple[str, str, str, str], Series] = {}

    def add(self, axis: str, task: str, method: str, what: str, size: int, seconds: float) -> None:
        key = (axis, task, method, what)
        s = self.series.setdefault(key, Series(axis, task, method, what))
        s.sizes.append(size)
        s.seconds.append(seconds)
        print(f"{axis:8s} {task:8s} {method:9s} {what:12s} {size:>6d}  {1e3 * seconds:10.2f} ms", flush=True)

    def of_axis(self, axis: str) -> list[Series]:
        return [s for s in self.series.values() if s.axis == axis]


# ---- measurements --------------------------------------------------------------------------------------------
def build(params: dict[str, Any], method: str, data, encoder):
    """A fresh model (manifold: the motion manifold) with its normalisation set from ``data``."""
    torch.manual_seed(0)
    if method == limits.MANIFOLD:
        return limits.fresh_manifold(params, data)
    return _common.fresh_model(params, data.name, method, data, encoder)


def batch_of(method: str, data, encoder) -> dict[str, Any]:
    """The batch ``fit`` passes to ``training_step``."""
    from mmfp.pipeline import runner

    return {"x": data.trajectories} if method == limits.MANIFOLD else runner.text_batch(data, encoder)


def t_axis(rec: Recorder, params: dict[str, Any], encoder, sizes: Sequence[int], repeats: int) -> None:
    from mmfp import tasks

    for task in T_TASKS:
        base = tasks.load(task, params)
        text = base.texts[0].text
        encoder.encode([text])
        for T in sizes:
            data = resample_task(base, T)
            for method in limits.supported_methods(task, METHODS, params):
                model = build(params, method, data, encoder)
                step = limits.train_step_fn(model, batch_of(method, data, encoder))
                rec.add("T", task, method, "train step", T, limits.adaptive_median(step, repeats))
                if method != limits.MANIFOLD:
                    draw = limits.sample_fn(model, text, T_SAMPLES)
                    rec.add("T", task, method, f"sample {T_SAMPLES}", T, limits.adaptive_median(draw, repeats))


def n_axis(rec: Recorder, params: dict[str, Any], encoder, sizes: Sequence[int], repeats: int) -> dict[str, int]:
    """Returns each method's configured pairs per training step (batch_size), where it has one."""
    from mmfp import tasks

    base = tasks.load(N_TASK, params)
    batch_sizes: dict[str, int] = {}
    for method in limits.supported_methods(N_TASK, METHODS, params):
        model = build(params, method, base, encoder)
        if hasattr(model.config, "batch_size"):
            batch_sizes[method] = int(model.config.batch_size)
        for n in sizes:
            batch = batch_of(method, replicate_demos(base, n), encoder)
            # a setup_data call longer than the timing budget is timed once (adaptive_median)
            setup = partial(model.setup_data, batch)
            rec.add("N", N_TASK, method, "setup_data", n, limits.adaptive_median(setup, repeats))
            rec.add("N", N_TASK, method, "train step", n,
                    limits.adaptive_median(limits.train_step_fn(model, batch), repeats))
    return batch_sizes


def samples_axis(rec: Recorder, params: dict[str, Any], encoder, sizes: Sequence[int], repeats: int) -> None:
    from mmfp import tasks

    data = tasks.load(SAMPLES_TASK, params)
    text = data.texts[0].text
    encoder.encode([text])
    for method in limits.supported_methods(SAMPLES_TASK, METHODS, params):
        if method == limits.MANIFOLD:
            continue
        model = build(params, method, data, encoder)
        for n in sizes:
            rec.add("samples", SAMPLES_TASK, method, "sample", n,
                    limits.adaptive_median(limits.sample_fn(model, text, n), repeats))


# ---- report --------------------------------------------------------------------------------------------------
def axis_table(series: Sequence[Series]) -> str:
    sizes = sorted({n for s in series for n in s.sizes})
    rows = []
    for s in series:
        ms = dict(zip(s.sizes, s.seconds))
        rows.append([s.task, s.method, s.what] + [1e3 * ms[n] if n in ms else "" for n in sizes]
                    + [s.exponent(), s.last_slope(), "worse than linear" if s.flagged() else ""])
    cols = ["task", "method", "what"] + [f"ms @ {n:,}" for n in sizes] + ["exponent", "last-segment slope", "flag"]
    return _common.md_table(cols, rows)


def flag_lines(series: Sequence[Series]) -> list[str]:
    out = [f"- {s.axis}: {s.label}: exponent {s.exponent():.2f} (last segment {s.last_slope():.2f}); "
           f"{1e3 * s.seconds[0]:.3g} ms at {s.sizes[0]:,} -> {1e3 * s.seconds[-1]:.3g} ms at {s.sizes[-1]:,}."
           for s in series if s.flagged()]
    return out or [f"- none: every series has a fitted exponent <= {WORSE_THAN_LINEAR}."]


def steep_end_lines(series: Sequence[Series]) -> list[str]:
    out = [f"- {s.axis}: {s.label}: {s.last_slope():.2f} between {s.sizes[-2]:,} and {s.sizes[-1]:,} "
           f"(fitted exponent {s.exponent():.2f})."
           for s in series if s.last_slope() > WORSE_THAN_LINEAR and not s.flagged()]
    return out or ["- none."]


def report(rec: Recorder, sizes: dict[str, Sequence[int]], batch_sizes: dict[str, int], command: str,
           plot_name: str, load: tuple[float, float]) -> str:
    every = list(rec.series.values())
    bs = ", ".join(f"{m} {b}" for m, b in sorted(batch_sizes.items())) or "none"
    parts = [
        _common.header("Scaling of training steps and sampling", command),
        limits.load_line(*load),
        "",
        f"Wall time on one thread of fresh models of the configured architecture (median of a few calls after a "
        f"warm-up call; a call longer than {limits.TIME_BUDGET_S:g} s is timed once). Exponent: least-squares "
        f"slope of log(time) over log(size); above {WORSE_THAN_LINEAR} the series is flagged worse than linear. "
        f"Fixed per-call overheads make small sizes sub-linear. Text encoding is excluded (each text is encoded "
        f"once before timing). Plot: `{plot_name}` (dashed: slope 1).",
        "",
        "## Horizon T",
        "",
        f"Tasks {', '.join(T_TASKS)} resampled in time to T = {', '.join(map(str, sizes['T']))}: R^n values and "
        f"SE(3) translations by linear interpolation over a normalised time axis, rotations along the geodesic "
        f"between neighbouring steps (R_a exp(w log(R_a^T R_b))). Fresh models per T; `sample {T_SAMPLES}` = "
        f"`sample([text], {T_SAMPLES})`.",
        "",
        axis_table(rec.of_axis("T")),
        "",
        "## Demonstrations N",
        "",
        f"{N_TASK} with N = {', '.join(map(str, sizes['N']))} demonstrations: demo k is a copy of demo k mod N0 "
        f"(the first N when N <= N0), copies jittered by Gaussian noise of {JITTER:g} x the per-joint std, "
        f"annotations and attributes copied with them. `setup_data` is the normalisation `fit` computes before "
        f"training; `train step` gets all N demos in its batch, as in `fit` (the manifold's loss uses all of them, "
        f"as do the steps that encode every demo); configured (demo, text) pairs per step: {bs}.",
        "",
        axis_table(rec.of_axis("N")),
        "",
        "## Samples per call",
        "",
        f"`sample([text], n)` on {SAMPLES_TASK}, n = {', '.join(f'{n:,}' for n in sizes['samples'])}.",
        "",
        axis_table(rec.of_axis("samples")),
        "",
        "## Worse than linear",
        "",
        *flag_lines(every),
        "",
        f"Not flagged, but steeper than {WORSE_THAN_LINEAR} between the two largest sizes:",
        "",
        *steep_end_lines(every),
    ]
    return "\n".join(parts)


def plot(rec: Recorder, out: Path) -> Path:
    """One log-log panel per axis: time (ms) vs size, one line per series, a dashed slope-1 reference."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    axes_present = [a for a in ("T", "N", "samples") if rec.of_axis(a)]
    fig, axs = plt.subplots(1, len(axes_present), figsize=(6 * len(axes_present), 6.5), squeeze=False)
    for ax, axis in zip(axs[0], axes_present):
        series = rec.of_axis(axis)
        markers = {t: m for t, m in zip(dict.fromkeys(s.task for s in series), "os^Dv")}
        for k, s in enumerate(series):
            ax.plot(s.sizes, [1e3 * v for v in s.seconds], marker=markers.get(s.task, "o"), ms=3, lw=1,
                    color=plt.cm.tab20(k % 20), label=f"{s.label} ({s.exponent():.2f})")
        lo = min(min(s.sizes) for s in series)
        hi = max(max(s.sizes) for s in series)
        firsts = [1e3 * s.seconds[0] for s in series if s.sizes[0] == lo]
        y0 = math.exp(sum(map(math.log, firsts)) / len(firsts))
        ax.plot([lo, hi], [y0, y0 * hi / lo], "k--", lw=1.2, label="slope 1")
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xlabel(AXIS_LABEL[axis])
        ax.set_ylabel("ms per call")
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=6, loc="upper center", bbox_to_anchor=(0.5, -0.12), ncol=2, frameon=False)
    fig.tight_layout()
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=120, bbox_inches="tight")
    plt.close(fig)
    return out


# ---- command line --------------------------------------------------------------------------------------------
def parse_args(argv: Sequence[str] | None) -> argparse.Namespace:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true", help="two sizes per axis, fewer repeats")
    ap.add_argument("--axes", nargs="+", choices=tuple(FULL), default=list(FULL))
    ap.add_argument("--no-report", action="store_true", help="print only; write neither report nor plot")
    return ap.parse_args(argv)


def main(argv: Sequence[str] | None = None) -> Recorder:
    args = parse_args(argv)
    torch.set_num_threads(1)
    from mmfp.text.encoder import TextEncoder

    t_start, load_start = time.perf_counter(), limits.load_average()
    sizes = QUICK if args.quick else FULL
    repeats = 2 if args.quick else 5
    params = _common.load_params()
    encoder = TextEncoder.from_params(params)
    rec = Recorder()
    batch_sizes: dict[str, int] = {}
    if "T" in args.axes:
        t_axis(rec, params, encoder, sizes["T"], repeats)
    if "N" in args.axes:
        batch_sizes = n_axis(rec, params, encoder, sizes["N"], repeats)
    if "samples" in args.axes:
        samples_axis(rec, params, encoder, sizes["samples"], repeats)
    every = list(rec.series.values())
    print("\n".join(flag_lines(every)))
    if not args.no_report:
        command = " ".join(["python benchmarks/scaling.py", *(sys.argv[1:] if argv is None else argv)])
        png = plot(rec, _common.REPORTS / "scaling.png")
        text = report(rec, sizes, batch_sizes, command, png.name, (load_start, limits.load_average()))
        print(f"wrote {_common.write_report('scaling', text)} and {png}")
    print(f"wall time {time.perf_counter() - t_start:.1f} s")
    return rec


if __name__ == "__main__":
    main()
