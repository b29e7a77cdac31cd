"""Train, load and sample methods for a task: what the CLI and the pipeline call."""

from __future__ import annotations

import json
import tempfile
from pathlib import Path
from typing import Any

import torch

from mmfp import tasks
from mmfp.pipeline import tracking
from mmfp.config import merged_section, params_hash
from mmfp.errors import MMFPError
from mmfp.methods.base import MotionMethod, TaskSpec, space_kind
from mmfp.methods.checkpoint import load_checkpoint
from mmfp.methods.registry import get_method
from mmfp.methods.manifold import ManifoldConfig, MotionManifold
from mmfp.tasks.base import TaskData
from mmfp.text.encoder import TextEncoder
from mmfp.pipeline.training import fit


def params_key(method: str) -> str:
    """The ``methods.<key>`` section a method reads (``params_section`` lets variants share one)."""
    cls = get_method(method)
    return cls.params_section or cls.name


def method_config(params: dict[str, Any], method: str, task: str):
    cls = get_method(method)
    return cls.config_cls.from_dict(merged_section(params, "methods", params_key(method), task))


def check_supported(method: str, task: str, params: dict[str, Any] | None = None) -> type[MotionMethod]:
    """The method's class, if it can model the task's configuration space (e.g. FM: R^n only)."""
    cls = get_method(method)
    tasks.check_task_name(task, params)
    space = tasks.get_task(task, params).space
    if space_kind(space) not in cls.spaces:
        raise MMFPError(f"method {method!r} does not support task {task!r} ({space} trajectories); "
                        f"it models {' and '.join(cls.spaces)} spaces")
    return cls


def text_batch(data: TaskData, encoder: TextEncoder) -> dict[str, torch.Tensor]:
    """Training tensors for text-conditioned methods: demos x, (demo, text) pairs, text vectors,
    and the training paraphrases' vectors with the index of the text each one paraphrases."""
    texts = [s.text for s in data.texts]
    pairs = torch.tensor([[i, texts.index(t)] for i, t, _ in data.annotations], dtype=torch.long)
    para, owner, counts, offsets = [], [], [], []
    for k, t in enumerate(texts):
        ps = data.paraphrases_train.get(t, [])
        offsets.append(len(para))
        counts.append(len(ps))
        para += ps
        owner += [k] * len(ps)
    return {
        "x": data.trajectories,
        "pairs": pairs,
        "text_vecs": encoder.encode(texts),
        "para_vecs": encoder.encode(para) if para else torch.zeros(0, encoder.dim),
        "para_owner": torch.tensor(owner, dtype=torch.long),
        "para_count": torch.tensor(counts, dtype=torch.long),
        "para_offset": torch.tensor(offsets, dtype=torch.long),
    }


def fit_manifold(params: dict[str, Any], data: TaskData, seed: int, logger: Any = None,
                 progress: bool = True) -> MotionManifold:
    """Build (seeded) and train the motion manifold of a task; no tracking."""
    import lightning as L

    cfg = ManifoldConfig.from_dict(merged_section(params, "manifold", None, data.name))
    L.seed_everything(seed, workers=False, verbose=False)
    model = MotionManifold(cfg, TaskSpec.from_task(data, 0))
    model.params_hash = manifold_hash(params, data.name, seed)
    return fit(model, {"x": data.trajectories}, seed=seed, logger=logger, progress=progress)


def fit_method(params: dict[str, Any], method: str, data: TaskData, encoder: TextEncoder, seed: int,
               manifold: MotionManifold | None = None, logger: Any = None, progress: bool = True,
               callbacks: list | None = None) -> MotionMethod:
    """Build (seeded) and train a method on a task; no tracking. Two-stage methods need ``manifold``."""
    import lightning as L

    cls = check_supported(method, data.name, params)
    cfg = method_config(params, method, data.name)
    spec = TaskSpec.from_task(data, encoder.dim)
    L.seed_everything(seed, workers=False, verbose=False)
    if cls.needs_manifold:
        if manifold is None:
            raise MMFPError(f"{method} needs a trained motion manifold")
        model = cls(cfg, spec, manifold)
    else:
        model = cls(cfg, spec)
    fit(model, text_batch(data, encoder), seed=seed, logger=logger, progress=progress, callbacks=callbacks)
    return model.attach_text_encoder(encoder)


def _mlflow_logger(params: dict[str, Any], run_id: str):
    from lightning.pytorch.loggers import MLFlowLogger

    return MLFlowLogger(tracking_uri=tracking.tracking_uri(params), run_id=run_id)


def _log_params(mlflow, prefix: str, cfg: dict[str, Any]) -> None:
    mlflow.log_params({f"{prefix}.{k}": (json.dumps(v) if isinstance(v, (list, tuple, dict)) else v) for k, v in cfg.items()})


def manifold_hash(params: dict[str, Any], task: str, seed: int) -> str:
    return params_hash({"task": tasks.get_task(task, params).config(), "manifold": merged_section(params, "manifold", None, task),
                        "seed": seed})


def get_or_train_manifold(params: dict[str, Any], data: TaskData, seed: int, progress: bool = True,
                          out: Path | None = None) -> tuple[MotionManifold, str]:
    """The motion manifold for (task, seed, params): reused from a finished MLflow run, else trained."""
    h = manifold_hash(params, data.name, seed)
    if out is not None and Path(out).exists():
        m = load_checkpoint(out)
        if isinstance(m, MotionManifold) and m.params_hash == h:
            return m, m.meta.get("run_id", "")
    for run in tracking.find_runs(params, data.name, {"stage": "manifold", "params_hash": h}):
        try:
            path = tracking.download_checkpoint(params, run.info.run_id)
        except MMFPError:
            continue
        m = load_checkpoint(path)
        if out is not None:
            Path(out).parent.mkdir(parents=True, exist_ok=True)
            m.save(out)
        return m, run.info.run_id
    return train_manifold(params, data, seed, progress=progress, out=out)


def train_manifold(params: dict[str, Any], data: TaskData, seed: int, progress: bool = True,
                   out: Path | None = None) -> tuple[MotionManifold, str]:
    raw = merged_section(params, "manifold", None, data.name)
    h = manifold_hash(params, data.name, seed)
    with tracking.run(params, data.name, "manifold", seed, "manifold", h) as active:
        import mlflow

        _log_params(mlflow, "manifold", raw)
        mlflow.log_param("seed", seed)
        model = fit_manifold(params, data, seed, logger=_mlflow_logger(params, active.info.run_id), progress=progress)
        model.meta = {"run_id": active.info.run_id, "task": data.name, "seed": seed, "method": "manifold"}
        with torch.no_grad():
            from mmfp.core.geometry import trajectory_distance_sq

            recon = trajectory_distance_sq(model.decode(model.encode(data.trajectories)), data.trajectories, data.space)
        mlflow.log_metric("final/recon", float(recon.mean()))
        _log_checkpoint(mlflow, model, out)
        from mmfp.reporting.figures import plot_latent_codes

        with tempfile.TemporaryDirectory() as tmp:
            plot_latent_codes(model.encode(data.trajectories).detach(), data, Path(tmp) / "latent_codes.png")
            mlflow.log_artifact(str(Path(tmp) / "latent_codes.png"), artifact_path="figures")
        return model, active.info.run_id


def _log_checkpoint(mlflow, model, out: Path | None) -> None:
    with tempfile.TemporaryDirectory() as tmp:
        path = model.save(Path(tmp) / "model.pt")
        mlflow.log_artifact(str(path), artifact_path="model")
        if out is not None:
            model.save(out)


def train_method(params: dict[str, Any], task: str, method: str, seed: int, progress: bool = True,
                 out: Path | None = None, manifold_path: Path | None = None) -> str:
    """Train ``method`` on ``task`` with ``seed``; log one MLflow run per stage; return the run id.

    Two-stage methods use the manifold checkpoint at ``manifold_path`` when it exists (it must match
    the task, seed and params), else reuse a matching finished MLflow run, else train one (and save
    it at ``manifold_path`` when given)."""
    cls = check_supported(method, task, params)
    data = tasks.load(task, params)
    encoder = TextEncoder.from_params(params)
    stage_hash = params_hash({"task": data.task.config(), "method": method,
                              "config": merged_section(params, "methods", params_key(method), task),
                              "text": params.get("text", {}), "seed": seed})
    extra = {}
    manifold = None
    if cls.needs_manifold:
        if manifold_path is not None and Path(manifold_path).exists():
            manifold, manifold_run = load_manifold_file(params, data, seed, Path(manifold_path))
        else:
            manifold, manifold_run = get_or_train_manifold(params, data, seed, progress=progress, out=manifold_path)
        extra["manifold_run_id"] = manifold_run
        stage_hash = params_hash([stage_hash, manifold_hash(params, task, seed)])
    with tracking.run(params, task, method, seed, "model", stage_hash, extra_tags=extra,
                      detail="latent flow" if cls.needs_manifold else None) as active:
        import mlflow

        _log_params(mlflow, "method", merged_section(params, "methods", params_key(method), task))
        mlflow.log_params({"seed": seed, "text.model": params.get("text", {}).get("model", "")})
        model = fit_method(params, method, data, encoder, seed, manifold,
                           logger=_mlflow_logger(params, active.info.run_id), progress=progress)
        model.meta = {"run_id": active.info.run_id, "task": task, "seed": seed, "method": method}
        _log_checkpoint(mlflow, model, out)
        from mmfp.reporting.figures import training_figures

        with tempfile.TemporaryDirectory() as tmp:
            for f in training_figures(model, data, Path(tmp)):
                mlflow.log_artifact(str(f), artifact_path="figures")
        return active.info.run_id


def resolve_run(params: dict[str, Any], task: str, method: str, run_id: str | None) -> str:
    if run_id:
        run = tracking.get_run(params, run_id)
        tags = run.data.tags
        if tags.get("task") != task or tags.get("method") != method:
            raise MMFPError(f"run {run_id} is {tags.get('method')} on {tags.get('task')}, not {method} on {task}")
        return run_id
    runs = tracking.find_runs(params, task, {"method": method, "stage": "model"})
    if not runs:
        raise MMFPError(f"no finished {method} run for task {task}; train one: mmfp train --task {task} --method {method}")
    return runs[0].info.run_id


def load_manifold_file(params: dict[str, Any], data: TaskData, seed: int, path: Path) -> tuple[MotionManifold, str]:
    """A manifold checkpoint that must match this task, seed and params (DVC passes it as a dep)."""
    m = load_checkpoint(path)
    if not isinstance(m, MotionManifold):
        raise MMFPError(f"{path} is not a motion manifold checkpoint")
    h = manifold_hash(params, data.name, seed)
    if m.params_hash != h:
        raise MMFPError(f"{path} was trained for other params/seed than {data.name} seed {seed}; retrain it with "
                        f"`mmfp train-manifold --task {data.name} --seed {seed} --out {path}`")
    return m, m.meta.get("run_id", "")


def load_model(params: dict[str, Any], task: str, method: str, run_id: str | None = None,
               checkpoint: Path | None = None) -> tuple[MotionMethod, str]:
    """A trained method with its text encoder attached, from a checkpoint file or an MLflow run."""
    check_supported(method, task, params)
    if checkpoint is not None:
        model, rid = load_checkpoint(checkpoint), ""
    else:
        rid = resolve_run(params, task, method, run_id)
        model = load_checkpoint(tracking.download_checkpoint(params, rid))
    if model.name != method:
        raise MMFPError(f"checkpoint holds {model.name}, not {method}")
    model.attach_text_encoder(TextEncoder.from_params(params))
    return model, rid
