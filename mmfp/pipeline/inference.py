"""Generation and scoring of a trained method, as ``mmfp sample`` and ``mmfp evaluate`` run them: load the
model (a checkpoint file or an MLflow run), run it, and write the results atomically (``.npz``, ``.png``,
``.json``: a file is either complete or absent).

Sampling is bounded: :func:`check_request` estimates the bytes of a request (the trajectories, n x T x prod(Q) x 4,
plus the model's working memory for one chunk) and refuses, in one line, what would not fit in the memory this
machine can spare (``sampling.memory_fraction`` of the available memory) or, with ``--out``, on its disk. The
samples are drawn in chunks of ``sampling.chunk_size`` and streamed into the ``.npz`` (an uncompressed zip member
written chunk by chunk, then renamed into place), so a large ``-n`` never holds more than a chunk of work.

Chunks reproduce one call: MMFP (and every method that draws all its noise with one ``torch.randn`` before a
deterministic solve) consumes the generator sequentially, so drawing the noise chunk by chunk gives the same numbers
as drawing it at once, provided the chunk boundaries fall on multiples of 16 samples (torch fills normal samples in
blocks of 16); chunk sizes are therefore rounded up to a multiple of 16 and a last chunk under 16 samples is merged
into the one before. Methods that draw fresh noise at every step (DDPM, the latent diffusion baselines) or several
times per call (TC-VAE...) give other, equally distributed samples in chunks than in one call; for them ``-n`` up
to ``sampling.chunk_size`` is one call.
"""

from __future__ import annotations

import json
import math
import numbers
import os
import secrets
import shutil
import sys
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Iterator

import torch

from mmfp.errors import MMFPError

SUMMARY_KEYS = ("mmd", "robust_mmd", "mmd_unbiased", "robust_mmd_unbiased", "accuracy", "robust_accuracy", "text_ood",
                "jerk", "sample_ms")
DEFAULT_CHUNK_SIZE = 4096
DEFAULT_MEMORY_FRACTION = 0.5
NOISE_BLOCK = 16  # torch's CPU normal sampler fills blocks of 16 values: chunk boundaries on multiples of it
N_PLOT = 30  # samples drawn by --plot
BYTES_PER_VALUE = 4  # float32 trajectories


@dataclass
class Samples:
    """What :func:`sample_text` made: trajectories in data units, the run they came from, files.

    ``shape`` is (n, T, *Q) of everything sampled; ``trajectories`` holds all of them, except when they were streamed
    to ``npz`` in several chunks: then it holds the first chunk (the rest is only in the file)."""

    trajectories: torch.Tensor
    run_id: str
    npz: Path | None = None
    png: Path | None = None
    shape: tuple[int, ...] = field(default=())
    ood_score: float | None = None  # how far the text lies outside the training texts (> 1: out of distribution)
    redrawn: int = 0  # samples the task rejected (invalid motions) and drawn again

    def __post_init__(self) -> None:
        if not self.shape:
            self.shape = tuple(self.trajectories.shape)


def _gb(n_bytes: float) -> str:
    return f"{n_bytes / 1e9:.1f} GB" if n_bytes >= 1e8 else f"{n_bytes / 1e6:.1f} MB"


def available_memory() -> int | None:
    """Bytes of memory available to a new allocation (psutil, else /proc/meminfo), or None if unknown."""
    try:
        import psutil

        return int(psutil.virtual_memory().available)
    except Exception:  # noqa: BLE001 - psutil missing or failing: read the kernel's estimate
        pass
    try:
        for line in Path("/proc/meminfo").read_text().splitlines():
            if line.startswith("MemAvailable:"):
                return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    return None


def sampling_settings(params: Any) -> tuple[int, float]:
    """(``sampling.chunk_size`` rounded up to a multiple of 16, ``sampling.memory_fraction``), validated."""
    raw = params.get("sampling", {}) or {}
    chunk = raw.get("chunk_size", DEFAULT_CHUNK_SIZE)
    if isinstance(chunk, bool) or not isinstance(chunk, int) or chunk < 1:
        raise MMFPError(f"sampling.chunk_size must be a positive integer (samples per chunk), got {chunk!r}; "
                        f"e.g. --set sampling.chunk_size={DEFAULT_CHUNK_SIZE}")
    fraction = raw.get("memory_fraction", DEFAULT_MEMORY_FRACTION)
    if isinstance(fraction, bool) or not isinstance(fraction, (int, float)) or not 0 < fraction <= 1:
        raise MMFPError(f"sampling.memory_fraction must be a number in (0, 1], got {fraction!r}; "
                        f"e.g. --set sampling.memory_fraction={DEFAULT_MEMORY_FRACTION}")
    return -(-chunk // NOISE_BLOCK) * NOISE_BLOCK, float(fraction)


def fast_sampling_settings(params: Any) -> dict[str, str]:
    """``sampling.text_dtype`` and ``sampling.ode_dtype`` (float32 when absent) for
    :class:`mmfp.methods.fast_sampling.FastSampler`, which checks their values."""
    raw = params.get("sampling", {}) or {}
    return {key: str(raw.get(key, "float32")) for key in ("text_dtype", "ode_dtype")}


def chunk_sizes(n: int, chunk: int) -> list[int]:
    """Sizes of the chunks of ``n`` samples: ``chunk`` each, the remainder last (merged into the chunk before it
    when under 16 samples, so that every chunk of noise is drawn as one call would draw it)."""
    if n <= chunk:
        return [n]
    sizes = [chunk] * (n // chunk)
    rest = n - chunk * len(sizes)
    if rest >= NOISE_BLOCK or (rest and len(sizes) == 0):
        sizes.append(rest)
    elif rest:
        sizes[-1] += rest
    return sizes


def sample_bytes(model: Any) -> int:
    """Bytes of one float32 trajectory (T x prod(Q) x 4) of ``model``'s task."""
    return int(model.spec.T) * math.prod(model.spec.q_shape) * BYTES_PER_VALUE


def working_bytes_per_sample(model: Any) -> int:
    """An upper estimate of what sampling holds per sample besides its output: every linear layer's input and
    output for one sample (an MLP's activations), twice, plus eight trajectories' worth of solver stages, decoding
    and conversion buffers."""
    widths = sum(m.in_features + m.out_features for m in model.modules() if isinstance(m, torch.nn.Linear))
    return 2 * BYTES_PER_VALUE * widths + 8 * sample_bytes(model)


def check_request(model: Any, n: int, chunk: int, fraction: float, npz: Path | None = None,
                  memory: int | None = None) -> int:
    """Refuse (one line) a request of ``n`` samples that would not fit in ``fraction`` of the available memory
    (``memory``: bytes, default :func:`available_memory`) or, with ``npz``, on that file's disk. Returns the chunk
    size to use (``chunk``, smaller when one chunk's working memory would not fit)."""
    per_out, per_work = sample_bytes(model), working_bytes_per_sample(model)
    spec = model.spec
    what = f"{n} samples of {spec.name} (T={spec.T}, q_shape={tuple(spec.q_shape)})"
    memory = available_memory() if memory is None else memory
    if memory is not None:
        budget = int(memory * fraction)
        if chunk * (per_work + per_out) > budget // 2:  # one chunk's work may take half of it
            chunk = max(NOISE_BLOCK, (budget // 2 // (per_work + per_out)) // NOISE_BLOCK * NOISE_BLOCK)
        work = min(n, chunk) * per_work
        need = n * per_out + work
        if need > budget:
            most = max(0, (budget - work) // per_out)
            raise MMFPError(f"-n {n}: {what} need ~{_gb(need)} ({_gb(n * per_out)} of trajectories + {_gb(work)} "
                            f"working memory), more than the {_gb(budget)} this machine can spare "
                            f"({fraction:.0%} of {_gb(memory)} available, sampling.memory_fraction); lower -n "
                            f"(at most ~{most}) or draw them in several runs with different --seed")
    if npz is not None:
        if not npz.parent.is_dir():
            raise MMFPError(f"--out {npz}: folder {npz.parent} does not exist")
        need = n * per_out + (1 << 20)
        free = shutil.disk_usage(npz.parent).free
        if need > free:
            raise MMFPError(f"--out {npz}: {what} need ~{_gb(need)} on disk, {npz.parent} has {_gb(free)} free; "
                            "lower -n or write to another disk")
    return chunk


@contextmanager
def npz_stream(path: Path, name: str, shape: tuple[int, ...], extras: dict[str, Any]) -> Iterator[Callable]:
    """Write an uncompressed ``.npz`` holding float32 array ``name`` of ``shape``, given chunk by chunk along its
    first axis to the yielded ``write(array)``, and the small arrays ``extras``; atomically: a temporary file in
    the same folder renamed over ``path`` when every row was written, removed on any error."""
    import zipfile

    import numpy as np

    tmp = path.with_name(f".{path.name}.{os.getpid()}.{secrets.token_hex(4)}.tmp")
    row = math.prod(shape[1:])
    written = [0]
    try:
        with zipfile.ZipFile(tmp, "w", compression=zipfile.ZIP_STORED, allowZip64=True) as zf:
            with zf.open(f"{name}.npy", "w", force_zip64=True) as fh:
                np.lib.format.write_array_header_1_0(
                    fh, {"descr": np.lib.format.dtype_to_descr(np.dtype("<f4")), "fortran_order": False, "shape": shape})

                def write(a: np.ndarray) -> None:
                    a = np.ascontiguousarray(a, dtype="<f4")
                    if a.size != a.shape[0] * row or written[0] + a.shape[0] > shape[0]:
                        raise ValueError(f"chunk of shape {a.shape} does not fit {shape}")
                    fh.write(a)
                    written[0] += a.shape[0]

                yield write
                if written[0] != shape[0]:
                    raise ValueError(f"wrote {written[0]} of {shape[0]} rows")
            for key, value in extras.items():
                with zf.open(f"{key}.npy", "w") as fh:
                    np.lib.format.write_array(fh, np.asanyarray(value), allow_pickle=False)
        tmp.replace(path)
    finally:
        tmp.unlink(missing_ok=True)


def _check_finite(x: torch.Tensor, method: str, text: str, task: str, start: int) -> None:
    if not bool(torch.isfinite(x).all()):
        bad = start + int((~torch.isfinite(x.reshape(x.shape[0], -1)).all(dim=1)).nonzero()[0])
        raise MMFPError(f"{method} produced non-finite samples (NaN or inf; first: sample {bad}) for {text!r}; "
                        f"nothing was written. The model is broken: retrain it (mmfp train --task {task} "
                        f"--method {method})")


def sample_text(params: Any, task: str, method: str, text: str, n: int, seed: int = 0, run_id: str | None = None,
                checkpoint: Path | None = None, npz: Path | None = None, png: Path | None = None,
                memory: int | None = None, sampling: dict[str, Any] | None = None) -> Samples:
    """``n`` trajectories for ``text`` from a trained method (MMFP through its fast sampler), streamed to ``npz``
    in chunks and drawn to ``png`` when given; a request that would not fit (see :func:`check_request`; ``memory``
    overrides the available bytes) or a non-finite sample is refused with one line, and nothing is written.
    ``sampling``: sampling settings to use instead of the checkpoint's (``--set``, see
    :func:`mmfp.pipeline.runner.apply_sampling_changes`)."""
    from mmfp import tasks
    from mmfp.methods.fast_sampling import FastSampler
    from mmfp.methods.mmfp import MMFP
    from mmfp.pipeline.runner import load_model
    from mmfp.text.encoder import check_text

    check_text(text)
    if isinstance(n, bool) or not isinstance(n, numbers.Integral) or n < 1:
        raise MMFPError(f"-n {n}: the number of samples must be an integer >= 1")
    n = int(n)
    chunk, fraction = sampling_settings(params)
    data = tasks.load(tasks.check_task_name(task, params), params)
    model, rid = load_model(params, task, method, run_id, checkpoint, data=data, sampling=sampling)
    chunk = check_request(model, n, chunk, fraction, npz, memory)
    sampler = FastSampler(model, **fast_sampling_settings(params)) if isinstance(model, MMFP) else model  # fewer ops
    gen = torch.Generator().manual_seed(seed)
    sizes = chunk_sizes(n, chunk)
    shape = (n, int(model.spec.T), *model.spec.q_shape)
    held = torch.empty(shape, dtype=torch.float32) if npz is None and len(sizes) > 1 else None
    first = None

    # scored on the vector the sampler itself conditions on (the fast path encodes the text its own way)
    ood = (model.ood_score_of_vectors(sampler.text_vector(text)[None]) if isinstance(sampler, FastSampler)
           else model.text_ood_score([text]))
    ood_score = None if ood is None else float(ood[0])
    if ood_score is not None and ood_score > 1.0:
        policy = getattr(model.config, "text_support", "score")
        moved = " its condition was moved back inside that region;" if policy == "project" else ""
        share = float(getattr(model.config, "support_quantile", 0.99))
        print(f"mmfp: warning: {text!r} lies outside the training texts (OOD score {ood_score:.2f} > 1: farther from "
              f"the nearest training text than {share:.0%} of its paraphrases);{moved} check that the motion is the "
              "one you asked for", file=sys.stderr)
    redraws = int(params.get("sampling", {}).get("max_redraws", 0))
    redrawn = 0

    def draw(size: int, start: int) -> torch.Tensor:
        """size samples, each one the task rejects (invalid motion) drawn again, up to ``redraws`` rounds."""
        nonlocal redrawn
        x = sampler.sample([text], size, gen)[0]
        _check_finite(x, method, text, task, start)
        bad = _invalid(x)
        for _ in range(redraws):
            if bad is None or not bad.any():
                break
            fresh = sampler.sample([text], int(bad.sum()), gen)[0]
            _check_finite(fresh, method, text, task, start)
            x = x.clone()
            x[torch.as_tensor(bad)] = fresh
            redrawn += int(bad.sum())
            bad = _invalid(x)
        if bad is not None and bad.any():
            raise MMFPError(f"{method} gave {int(bad.sum())} of {size} motions for {text!r} that {task} rejects "
                            f"(invalid: e.g. through an obstacle or past a joint limit) even after {redraws} redraws "
                            "(sampling.max_redraws); nothing was written. Rephrase the text closer to the training "
                            f"texts (mmfp task show {task}) or retrain the model")
        return x

    def _invalid(x: torch.Tensor):
        valid = data.task.valid_motions(data, x) if redraws > 0 else None
        return None if valid is None else ~valid

    def run(write: Callable | None) -> None:
        nonlocal first
        start = 0
        for size in sizes:
            x = draw(size, start)
            if first is None:
                first = x
            if held is not None:
                held[start : start + size] = x
            if write is not None:
                write(x.float().numpy())
            start += size

    if npz is not None:
        import numpy as np

        extras = {"text": np.array(text), "task": np.array(task), "method": np.array(method), "run_id": np.array(rid),
                  "ood_score": np.array(np.nan if ood_score is None else ood_score), "redrawn": np.array(redrawn)}
        with npz_stream(npz, "trajectories", shape, extras) as write:
            run(write)
            extras["redrawn"] = np.array(redrawn)
    else:
        run(None)
    x = held if held is not None else first
    if png is not None:
        from mmfp.reporting.figures import plot_samples

        source = f"run {rid[:8]}" if rid else Path(checkpoint).name if checkpoint is not None else "checkpoint"
        plot_samples(data, [text], x[None, :N_PLOT], png, n_show=min(n, N_PLOT), title=f"{method} ({source})")
    return Samples(x, rid, npz, png, shape, ood_score=ood_score, redrawn=redrawn)


def evaluate_to_json(params: Any, task: str, method: str, run_id: str | None = None, checkpoint: Path | None = None,
                     texts_file: Path | None = None, out: Path | None = None, progress: bool = True,
                     log_mlflow: bool = True, sampling: dict[str, Any] | None = None) -> dict[str, Any]:
    """Score a trained method with the protocol (on ``texts_file``'s texts instead when given); log the result
    to MLflow under the model's run (unless ``log_mlflow`` is false) and write it to ``out``. Returns the blob.
    ``sampling``: sampling settings to use instead of the checkpoint's (``--set``)."""
    from mmfp import tasks
    from mmfp.evaluation.protocol import evaluate, texts_from_file
    from mmfp.pipeline.runner import load_model

    data = tasks.load(task, params)
    texts = texts_from_file(Path(texts_file), data) if texts_file else None
    model, rid = load_model(params, task, method, run_id, checkpoint, data=data, sampling=sampling)
    result = evaluate(model, data, params, texts, progress=progress)
    if not rid:
        from mmfp.pipeline.runner import checkpoint_run_id

        rid = checkpoint_run_id(params, model) if log_mlflow else model.meta.get("run_id", "")
    seed = model.meta.get("seed")
    if seed is None and rid:
        from mmfp.pipeline import tracking

        seed = int(tracking.get_run(params, rid).data.tags.get("seed", 0))
    # the metrics file holds what the model and the seed determine, so that a rerun writes the same bytes (DVC):
    # the model's MLflow run and the sampling time go to MLflow (and the latency benchmark), not into the file
    blob = {"task": task, "method": method, "seed": int(seed or 0), **({"sampling": dict(sampling)} if sampling else {}),
            **result.to_json()}
    if log_mlflow and rid:
        from mmfp.pipeline.evaluation_runs import log_evaluation

        log_evaluation(params, task, method, rid, {**blob, "run_id": rid, "sample_ms": result.sample_ms})
    if out is not None:
        tmp = out.with_suffix(".json.tmp")
        tmp.write_text(json.dumps(blob, indent=1))
        tmp.replace(out)
    return {**blob, "run_id": rid, "sample_ms": result.sample_ms}


def summary(blob: dict[str, Any]) -> dict[str, Any]:
    """The headline numbers of an evaluation blob (what ``mmfp evaluate`` prints without ``--out``)."""
    return {k: blob[k] for k in SUMMARY_KEYS}
