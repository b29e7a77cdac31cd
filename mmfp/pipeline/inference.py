"""Generation and scoring of a trained method, as ``mmfp sample`` and ``mmfp evaluate`` run them: load the
model (a checkpoint file or an MLflow run), run it, and write the results atomically (``.npz``, ``.png``,
``.json``: a file is either complete or absent)."""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import torch

from mmfp.errors import MMFPError

SUMMARY_KEYS = ("mmd", "robust_mmd", "accuracy", "jerk", "sample_ms")


@dataclass
class Samples:
    """What :func:`sample_text` made: trajectories (n, T, *Q) in data units, the run they came from, files."""

    trajectories: torch.Tensor
    run_id: str
    npz: Path | None = None
    png: Path | None = None


def sample_text(params: Any, task: str, method: str, text: str, n: int, seed: int = 0, run_id: str | None = None,
                checkpoint: Path | None = None, npz: Path | None = None, png: Path | None = None) -> Samples:
    """``n`` trajectories for ``text`` from a trained method (MMFP through its fast sampler), written to ``npz``
    and drawn to ``png`` when given."""
    from mmfp import tasks
    from mmfp.methods.fast_sampling import FastSampler
    from mmfp.methods.mmfp import MMFP
    from mmfp.pipeline.runner import load_model
    from mmfp.text.encoder import check_text

    check_text(text)
    if n < 1:
        raise MMFPError(f"-n {n}: the number of samples must be >= 1")
    model, rid = load_model(params, tasks.check_task_name(task, params), method, run_id, checkpoint)
    text_dtype = str(params.get("sampling", {}).get("text_dtype", "float32"))
    sampler = FastSampler(model, text_dtype) if isinstance(model, MMFP) else model  # fewer ops (see the module)
    x = sampler.sample([text], n, torch.Generator().manual_seed(seed))[0]
    if npz is not None:
        import numpy as np

        tmp = npz.with_suffix(".tmp.npz")
        np.savez(tmp, trajectories=x.numpy(), text=np.array(text), task=np.array(task), method=np.array(method),
                 run_id=np.array(rid))
        tmp.replace(npz)
    if png is not None:
        from mmfp.reporting.figures import plot_samples

        data = tasks.load(task, params)
        plot_samples(data, [text], x[None], png, n_show=min(n, 30), title=f"{method} (run {rid[:8]})")
    return Samples(x, rid, npz, png)


def evaluate_to_json(params: Any, task: str, method: str, run_id: str | None = None, checkpoint: Path | None = None,
                     texts_file: Path | None = None, out: Path | None = None, progress: bool = True,
                     log_mlflow: bool = True) -> dict[str, Any]:
    """Score a trained method with the protocol (on ``texts_file``'s texts instead when given); log the result
    to MLflow under the model's run (unless ``log_mlflow`` is false) and write it to ``out``. Returns the blob."""
    from mmfp import tasks
    from mmfp.evaluation.protocol import evaluate, texts_from_file
    from mmfp.pipeline.runner import load_model

    data = tasks.load(task, params)
    texts = texts_from_file(Path(texts_file), data) if texts_file else None
    model, rid = load_model(params, task, method, run_id, checkpoint)
    result = evaluate(model, data, params, texts, progress=progress)
    rid = rid or model.meta.get("run_id", "")
    seed = model.meta.get("seed")
    if seed is None and rid:
        from mmfp.pipeline import tracking

        seed = int(tracking.get_run(params, rid).data.tags.get("seed", 0))
    blob = {"task": task, "method": method, "seed": int(seed or 0), "run_id": rid, **result.to_json()}
    if log_mlflow and rid:
        from mmfp.pipeline.evaluation_runs import log_evaluation

        log_evaluation(params, task, method, rid, blob)
    if out is not None:
        tmp = out.with_suffix(".json.tmp")
        tmp.write_text(json.dumps(blob, indent=1))
        tmp.replace(out)
    return blob


def summary(blob: dict[str, Any]) -> dict[str, Any]:
    """The headline numbers of an evaluation blob (what ``mmfp evaluate`` prints without ``--out``)."""
    return {k: blob[k] for k in SUMMARY_KEYS}
