"""``mmfp text finetune``: build a task's text encoder folder (the ``text_encoder`` DVC stage), tracked in MLflow.

With ``text.finetune.enabled`` the folder holds the fine-tuned transformer weights (:mod:`mmfp.text.finetune`);
otherwise only a record saying the frozen base model is used, so that the pipeline's stages depend on one folder
either way. The folder's bytes depend only on the task's sentences, the base model and the settings (the record
holds no timings: those go to MLflow)."""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

from mmfp.config import params_hash
from mmfp.errors import MMFPError

RECORD_VERSION = 1


def build_text_encoder(params: dict[str, Any], task: str, out: Path | None = None, progress: bool = True,
                       data: Any = None) -> Path:
    """Fine-tune (or record the frozen base model) for ``task`` into ``out`` (default
    ``<text.finetune.dir>/<task>/encoder``); return the folder. ``data``: the task's sentences to train on (a
    :class:`TaskData`, e.g. a study's training split); default: the whole task."""
    from mmfp import tasks
    from mmfp.pipeline import tracking
    from mmfp.text.encoder import DEFAULT_MODEL, ENSEMBLE_SEPARATOR, load_fresh, resolve_model_path
    from mmfp.text.finetune import (FinetuneConfig, encoder_dir, finetune, label_sets, labelled_sentences,
                                    read_record, sentences_sha256, write_encoder)

    cfg = FinetuneConfig.from_params(params)
    model_name = str(params.get("text", {}).get("model", DEFAULT_MODEL))
    out = Path(out) if out is not None else encoder_dir(params, task)
    data = data if data is not None else tasks.load(task, params)
    sentences = labelled_sentences(data)
    record: dict[str, Any] = {"version": RECORD_VERSION, "task": data.name, "base_model": model_name,
                              "config": cfg.training(), "finetuned": bool(cfg.enabled),
                              "n_sentences": len(sentences), "sentences_sha256": sentences_sha256(sentences)}
    if not cfg.enabled:
        return write_encoder(out, record, None)
    if ENSEMBLE_SEPARATOR in model_name:
        raise MMFPError(f"text.model {model_name!r} is an ensemble, which is not fine-tuned; set "
                        "text.finetune.enabled=false or a single text.model")
    labels = label_sets(data)
    model = load_fresh(resolve_model_path(model_name))  # fine-tuned in place; a cached base model stays as it is
    h = params_hash({"task": data.task.config(), "text": params.get("text", {}), "sentences": record["sentences_sha256"]})
    n_steps = cfg.steps(len(sentences))
    with tracking.run(params, data.name, "text_encoder", cfg.seed, "text_encoder", h):
        import mlflow

        mlflow.log_params({"text.model": model_name, "n_sentences": len(sentences), "steps": n_steps,
                           **{f"finetune.{k}": v for k, v in cfg.training().items()}})
        bar = None
        if progress:
            from tqdm import tqdm

            bar = tqdm(total=n_steps, desc=f"fine-tune text encoder ({data.name})", unit="step")

        def on_step(step: int, loss: float) -> None:
            if bar is not None:
                bar.update(1)
                bar.set_postfix(loss=f"{loss:.3f}")
            if step % 10 == 0 or step == n_steps - 1:
                mlflow.log_metric("train/loss", loss, step=step)

        start = time.perf_counter()
        try:
            result = finetune(model, sentences, labels, cfg, on_step=on_step)
        finally:
            if bar is not None:
                bar.close()
        mlflow.log_metric("train_seconds", time.perf_counter() - start)
        for attribute, acc in result.train_accuracy.items():
            mlflow.log_metric(f"train_accuracy/{attribute}", acc)
        record.update({"steps": result.steps, "labels": labels, "final_loss": round(result.final_loss, 6),
                       "train_accuracy": result.train_accuracy})
        folder = write_encoder(out, record, result.state_dict)
        mlflow.set_tag("weights_sha256", read_record(folder)["weights_sha256"])
        return folder


def study_text_encoder(params: dict[str, Any], train: Any):
    """The text encoder of a study's trials: with ``text.finetune.enabled``, one fine-tuned on the trials' training
    split ``train`` only (a :class:`TaskData` without the validation paraphrases), so that the trials' validation
    texts are as new to the encoder as to the model. Built once per split under
    ``<text.finetune.dir>/<task>/study-<sha16 of its sentences>/encoder`` (under a file lock: a study's workers share
    it) and reused by every trial. Otherwise the task's encoder, as in the pipeline."""
    import fcntl

    from mmfp.text.encoder import ENSEMBLE_SEPARATOR, TextEncoder
    from mmfp.text.finetune import FinetuneConfig, encoder_dir, labelled_sentences, read_record, sentences_sha256

    cfg = FinetuneConfig.from_params(params)
    model_name = str(params.get("text", {}).get("model", ""))
    if not cfg.enabled or ENSEMBLE_SEPARATOR in model_name:
        return TextEncoder.from_params(params, train.name)
    digest = sentences_sha256(labelled_sentences(train))[:16]
    folder = encoder_dir(params, train.name).parent / f"study-{digest}" / "encoder"
    folder.parent.mkdir(parents=True, exist_ok=True)
    with open(folder.parent / "build.lock", "a") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        try:
            current = (folder / "encoder.json").is_file() and read_record(folder).get("config") == cfg.training()
            if not current:
                build_text_encoder(params, train.name, out=folder, progress=False, data=train)
        finally:
            fcntl.flock(lock, fcntl.LOCK_UN)
    return TextEncoder.from_params(params, train.name, train, folder=folder)
