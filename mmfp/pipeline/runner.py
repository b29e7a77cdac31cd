"""Train, load and sample methods for a task: what the CLI and the pipeline call."""

from __future__ import annotations

import json
import os
import sys
import tempfile
from pathlib import Path
from typing import Any

import torch

from mmfp import tasks
from mmfp.pipeline import tracking
from mmfp.config import merged_section, params_hash, params_root
from mmfp.errors import MMFPError
from mmfp.methods.base import MotionMethod, TaskSpec, space_kind
from mmfp.methods.checkpoint import check_matches, expectation, load_checkpoint
from mmfp.methods.registry import get_method
from mmfp.methods.manifold import ManifoldConfig, MotionManifold
from mmfp.tasks.base import TaskData
from mmfp.text.encoder import TextEncoder
from mmfp.pipeline.training import Resume, fit, resume_info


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
    groups: dict[str, int] = {}
    for k, t in enumerate(texts):
        ps = data.training_paraphrases(t)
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
        # index of each text's attribute set (texts naming the same values share it)
        "text_group": torch.tensor([groups.setdefault(json.dumps(s.attributes, sort_keys=True), len(groups))
                                    for s in data.texts], dtype=torch.long),
    }


def fit_manifold(params: dict[str, Any], data: TaskData, seed: int, logger: Any = None,
                 progress: bool = True, resume: Resume | None = None) -> MotionManifold:
    """Build (seeded) and train the motion manifold of a task; no tracking (``resume``: see :func:`fit`)."""
    import lightning as L

    cfg = ManifoldConfig.from_dict(merged_section(params, "manifold", None, data.name))
    L.seed_everything(seed, workers=False, verbose=False)
    model = MotionManifold(cfg, TaskSpec.from_task(data, 0))
    model.params_hash = manifold_hash(params, data.name, seed)
    return fit(model, {"x": data.trajectories}, seed=seed, logger=logger, progress=progress, resume=resume)


def fit_method(params: dict[str, Any], method: str, data: TaskData, encoder: TextEncoder, seed: int,
               manifold: MotionManifold | None = None, logger: Any = None, progress: bool = True,
               callbacks: list | None = None, resume: Resume | None = None) -> MotionMethod:
    """Build (seeded) and train a method on a task; no tracking. Two-stage methods need ``manifold``
    (``resume``: see :func:`fit`)."""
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
    fit(model, text_batch(data, encoder), seed=seed, logger=logger, progress=progress, callbacks=callbacks,
        resume=resume)
    return model.attach_text_encoder(encoder)


def _mlflow_logger(params: dict[str, Any], run_id: str):
    from lightning.pytorch.loggers import MLFlowLogger

    return MLFlowLogger(tracking_uri=tracking.tracking_uri(params), run_id=run_id)


def _log_params(mlflow, prefix: str, cfg: dict[str, Any]) -> None:
    mlflow.log_params({f"{prefix}.{k}": (json.dumps(v) if isinstance(v, (list, tuple, dict)) else v) for k, v in cfg.items()})


def manifold_hash(params: dict[str, Any], task: str, seed: int) -> str:
    return params_hash({"task": tasks.get_task(task, params).config(), "manifold": merged_section(params, "manifold", None, task),
                        "seed": seed})


def manifold_reuse_key(params: dict[str, Any], data: TaskData, seed: int) -> str:
    """What a trained manifold must share with the one this call would train to be reused for it: its params and
    seed (:func:`manifold_hash`), the demonstrations (:meth:`TaskData.fingerprint`) and the source files of the
    code that trains it (the import closure of this module and the manifold's and task's modules,
    :mod:`mmfp.pipeline.code_deps`). The params alone are not enough: after a fix to the manifold's code, or with
    other demonstrations under the same data path, a workspace whose MLflow store holds the old manifold would
    reuse it where a clean clone trains a new one."""
    return params_hash({"manifold": manifold_hash(params, data.name, seed), "data": data.fingerprint(),
                        "code": _training_code("manifold", data.name)})


def _training_code(method: str, task: str) -> str:
    """sha256 over the source files of the import closure of this module and of ``method``'s and ``task``'s."""
    from mmfp.methods.registry import method_module
    from mmfp.pipeline import code_deps
    from mmfp.tasks.registry import task_module

    return str(code_deps.code_fingerprint([__name__, method_module(method), task_module(task)])["sha256"])


def get_or_train_manifold(params: dict[str, Any], data: TaskData, seed: int, progress: bool = True,
                          out: Path | None = None) -> tuple[MotionManifold, str]:
    """The motion manifold for (task, seed, params): ``out`` or a finished MLflow run when its
    :func:`manifold_reuse_key` is this call's (same params, data and code), else trained."""
    h = manifold_hash(params, data.name, seed)
    key = manifold_reuse_key(params, data, seed)
    if out is not None and Path(out).exists():
        m = load_checkpoint(out)  # an unsafe, corrupt or truncated file is refused (one line), not trained over
        if isinstance(m, MotionManifold) and m.params_hash == h and (m.meta or {}).get("reuse_key") == key:
            check_matches(m.checkpoint(), out, **expectation(data))
            return m, checkpoint_run_id(params, m)
    for run in tracking.find_runs(params, data.name, {"stage": "manifold", "params_hash": h, "reuse_key": key}):
        try:
            path = tracking.download_checkpoint(params, run.info.run_id)
        except MMFPError:
            continue
        label = f"model/model.pt of run {run.info.run_id}"
        m = load_checkpoint(path, label, expect=expectation(data))
        if not isinstance(m, MotionManifold):
            raise MMFPError(f"{label} is a {m.name} model, not a motion manifold")
        if out is not None:
            Path(out).parent.mkdir(parents=True, exist_ok=True)
            m.save(out)
        return m, run.info.run_id
    return train_manifold(params, data, seed, progress=progress, out=out, reuse_key=key)


def train_manifold(params: dict[str, Any], data: TaskData, seed: int, progress: bool = True,
                   out: Path | None = None, reuse_key: str | None = None) -> tuple[MotionManifold, str]:
    """Train the motion manifold in its own MLflow run (resumable, see :func:`resume_for`); everything that can be
    checked is checked before the run opens (config, ``out``'s folder, the artifact store). The run and the
    checkpoint carry its :func:`manifold_reuse_key` (``reuse_key``: computed already)."""
    raw = merged_section(params, "manifold", None, data.name)
    ManifoldConfig.from_dict(raw)  # a bad config is a one-line error, before any run exists
    check_outputs(params, data.name, [out])
    h = manifold_hash(params, data.name, seed)
    key = reuse_key or manifold_reuse_key(params, data, seed)
    resume = resume_for(params, data.name, "manifold", seed, h)
    extra = {"reuse_key": key, **_resume_tags(resume, f"manifold on {data.name} seed {seed}")}
    with tracking.run(params, data.name, "manifold", seed, "manifold", h, extra_tags=extra) as active:
        import mlflow

        _log_params(mlflow, "manifold", raw)
        mlflow.log_param("seed", seed)
        resume = _with_run(resume, active.info.run_id)
        model = fit_manifold(params, data, seed, logger=_mlflow_logger(params, active.info.run_id), progress=progress,
                             resume=resume)
        model.meta = {**checkpoint_meta(data.name, "manifold", seed, h), "reuse_key": key}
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
    """Write ``out`` first (so that it survives a failing upload), then log ``model/model.pt`` to the run; an upload
    failure is a one-line :class:`MMFPError` naming what was kept."""
    with tempfile.TemporaryDirectory() as tmp:
        if out is not None:
            model.save(out)
        path = model.save(Path(tmp) / "model.pt")
        try:
            mlflow.log_artifact(str(path), artifact_path="model")
        except Exception as exc:
            kept = f"the model is saved at {out}, but " if out is not None else ""
            first = (str(exc).strip().splitlines() or [type(exc).__name__])[0]
            raise MMFPError(f"{kept}uploading it to the MLflow artifact store failed ({type(exc).__name__}: {first}); "
                            f"check that the store's artifact folder is writable") from None


# ---- reliability: checks before a run opens, resume files ---------------------------------------------------


def _writable_folder(folder: Path) -> str | None:
    """Why ``folder`` cannot take new files (``None``: it can); the folder is created when missing."""
    folder = Path(folder)
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        return f"cannot create folder {folder} ({exc.strerror or exc})"
    try:
        fd, probe = tempfile.mkstemp(prefix=".mmfp-write-check-", dir=folder)
    except OSError as exc:
        return f"folder {folder} is not writable ({exc.strerror or exc})"
    os.close(fd)
    os.unlink(probe)
    return None


def check_outputs(params: dict[str, Any], task: str, outs: list[Path | None]) -> None:
    """Before training: the folders of ``outs`` and the task's MLflow artifact folder (and a local sqlite store)
    must be writable, else a one-line :class:`MMFPError` (so that no training is lost at its end)."""
    for out in outs:
        if out is not None:
            why = _writable_folder(Path(out).resolve().parent)
            if why:
                raise MMFPError(f"cannot write {out}: {why}")
    uri = tracking.tracking_uri(params)
    if uri.startswith("sqlite:///"):
        db = Path(uri[len("sqlite:///"):])
        if (db.exists() and not os.access(db, os.W_OK)) or (not db.exists() and _writable_folder(db.parent)):
            raise MMFPError(f"the MLflow store {db} is not writable; fix its permissions or point "
                            f"mlflow.tracking_uri / $MLFLOW_TRACKING_URI elsewhere")
    folder = _artifact_folder(params, task)
    if folder is not None:
        why = _writable_folder(folder)
        if why:
            raise MMFPError(f"the MLflow artifact store cannot take this run's model: {why}; fix its permissions "
                            f"or set mlflow.artifact_root")


def _artifact_folder(params: dict[str, Any], task: str) -> Path | None:
    """The local folder of the task experiment's artifacts (``None``: not a local file store)."""
    from urllib.parse import unquote, urlparse

    location = (tracking.artifact_root(params) / task).as_uri()
    try:
        exp = tracking.setup(params).get_experiment_by_name(tracking.experiment_name(params, task))
        if exp is not None:
            location = exp.artifact_location
    except Exception:
        pass
    parsed = urlparse(location)
    if parsed.scheme in ("", "file"):
        return Path(unquote(parsed.path))
    return None


def resume_for(params: dict[str, Any], task: str, method: str, seed: int, stage_hash: str) -> Resume:
    """The resume file of a training stage, keyed by its identity: ``<training.resume_dir>/<task>/
    <method>-seed<seed>-<hash>.ckpt``, written every ``training.checkpoint_every`` steps (0: off)."""
    cfg = params.get("training", {}) or {}
    every = int(cfg.get("checkpoint_every", 0) or 0)
    if every < 0:
        raise MMFPError(f"training.checkpoint_every must be >= 0 (0: off), got {every}")
    root = Path(cfg.get("resume_dir", "artifacts/resume"))
    if not root.is_absolute():
        root = params_root(params) / root
    return Resume(root / task / f"{method}-seed{seed}-{stage_hash[:16]}.ckpt", every)


def checkpoint_meta(task: str, method: str, seed: int, stage_hash: str,
                    text_encoder: str | None = None) -> dict[str, Any]:
    """What a checkpoint says about itself. No MLflow run id: the file's bytes depend only on what was trained
    (DVC compares them across runs and machines); :func:`checkpoint_run_id` finds the run from these fields.
    ``text_encoder``: the identity of the text vectors it was trained on (:attr:`TextEncoder.identity`)."""
    meta = {"task": task, "method": method, "seed": int(seed), "stage_hash": stage_hash}
    if text_encoder is not None:
        meta["text_encoder"] = text_encoder
    return meta


def checkpoint_run_id(params: dict[str, Any], model) -> str:
    """The newest finished MLflow run that trained a model like ``model`` (same task, method, seed and stage
    hash), or the run id an older checkpoint carries, or "" when this store has none (e.g. after ``dvc pull``)."""
    meta = dict(getattr(model, "meta", {}) or {})
    if meta.get("run_id"):
        return str(meta["run_id"])
    if not meta.get("stage_hash") or not meta.get("task"):
        return ""
    stage = "manifold" if meta.get("method") == "manifold" else "model"
    filters = {"stage": stage, "method": str(meta["method"]), "seed": str(meta["seed"]),
               "params_hash": str(meta["stage_hash"])}
    if meta.get("reuse_key"):  # a manifold's: the run that trained it on the same data and code
        filters["reuse_key"] = str(meta["reuse_key"])
    runs = tracking.find_runs(params, str(meta["task"]), filters)
    return runs[0].info.run_id if runs else ""


def _resume_tags(resume: Resume, what: str) -> dict[str, str]:
    """Tags of a run that continues a resume file (and a line on stderr saying so); ``{}`` for a fresh start."""
    if not resume.enabled:
        return {}
    info = resume_info(resume.path)
    if info is None:
        return {}
    step, meta = info
    print(f"mmfp: resuming {what} from step {step} ({resume.path})", file=sys.stderr)
    tags = {"resumed_from_step": str(step)}
    if meta.get("run_id"):
        tags["resumed_from_run"] = str(meta["run_id"])
    return tags


def _with_run(resume: Resume, run_id: str) -> Resume:
    return Resume(resume.path, resume.every, {"run_id": run_id})


def train_method(params: dict[str, Any], task: str, method: str, seed: int, progress: bool = True,
                 out: Path | None = None, manifold_path: Path | None = None) -> str:
    """Train ``method`` on ``task`` with ``seed``; log one MLflow run per stage; return the run id.

    Two-stage methods use the manifold checkpoint at ``manifold_path`` when it exists (it must match
    the task, seed and params), else reuse a matching finished MLflow run, else train one (and save
    it at ``manifold_path`` when given)."""
    cls = check_supported(method, task, params)
    method_config(params, method, task)  # a bad config is a one-line error, before any run exists
    if cls.needs_manifold:
        ManifoldConfig.from_dict(merged_section(params, "manifold", None, task))
    check_outputs(params, task, [out, manifold_path if manifold_path is not None and not Path(manifold_path).exists()
                                 else None])
    data = tasks.load(task, params)
    encoder = TextEncoder.from_params(params, task, data)
    try:
        encoder.dim  # loads the text model (cached): a missing model fails here, not inside a run
    except MMFPError:
        raise
    except Exception as exc:
        raise MMFPError(f"text encoder {params.get('text', {}).get('model', '')!r} is not available "
                        f"({type(exc).__name__}: {(str(exc).splitlines() or [''])[0]}); set text.model") from None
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
    key = training_key(params, cls, method, data, seed, encoder, manifold)
    extra["training_key"] = key
    reused = _reuse_trained(params, cls, method, data, seed, stage_hash, key, encoder, extra, out)
    if reused is not None:
        return reused
    resume = resume_for(params, task, method, seed, stage_hash)
    extra.update(_resume_tags(resume, f"{method} on {task} seed {seed}"))
    with tracking.run(params, task, method, seed, "model", stage_hash, extra_tags=extra,
                      detail="latent flow" if cls.needs_manifold else None) as active:
        import mlflow

        _log_params(mlflow, "method", merged_section(params, "methods", params_key(method), task))
        mlflow.log_params({"seed": seed, "text.model": params.get("text", {}).get("model", "")})
        model = fit_method(params, method, data, encoder, seed, manifold,
                           logger=_mlflow_logger(params, active.info.run_id), progress=progress,
                           resume=_with_run(resume, active.info.run_id))
        model.meta = checkpoint_meta(task, method, seed, stage_hash, text_encoder=encoder.identity)
        _log_checkpoint(mlflow, model, out)
        from mmfp.reporting.figures import training_figures

        with tempfile.TemporaryDirectory() as tmp:
            for f in training_figures(model, data, Path(tmp)):
                mlflow.log_artifact(str(f), artifact_path="figures")
        return active.info.run_id


def training_key(params: dict[str, Any], cls: type[MotionMethod], method: str, data: TaskData, seed: int,
                 encoder: TextEncoder, manifold: MotionManifold | None) -> str:
    """What a trained model must share with the one :func:`train_method` would train to stand in for it: the
    method's settings for the task less its sampling settings (``sampling_fields``: read only when sampling), the
    task's config and demonstrations, the seed, the text vectors' identity, the manifold it was trained on, and the
    source files of the code that trains it (this module's, the method's and the task's import closures)."""
    sampling = set(getattr(cls.config_cls, "sampling_fields", ()))
    section = {k: v for k, v in merged_section(params, "methods", params_key(method), data.name).items()
               if k not in sampling}
    return params_hash({"task": data.task.config(), "method": method, "config": section, "seed": seed,
                        "data": data.fingerprint(), "text": encoder.identity, "code": _training_code(method, data.name),
                        "manifold": (manifold.meta or {}).get("reuse_key", manifold.params_hash) if manifold else None})


def _reuse_trained(params: dict[str, Any], cls: type[MotionMethod], method: str, data: TaskData, seed: int,
                   stage_hash: str, key: str, encoder: TextEncoder, tags: dict[str, str],
                   out: Path | None) -> str | None:
    """When a finished run trained this model under other sampling settings only (same :func:`training_key`,
    other stage hash), its weights are what training would give again: log a run of its own that carries them
    with this config's sampling settings (tag ``reused_from``), write ``out``, and return the new run's id.
    ``None``: no such run, train."""
    runs = [r for r in tracking.find_runs(params, data.name, {"stage": "model", "method": method, "seed": str(seed),
                                                              "training_key": key})
            if r.data.tags.get("params_hash") != stage_hash]
    for run in runs:
        try:
            path = tracking.download_checkpoint(params, run.info.run_id)
        except MMFPError:
            continue
        model = load_checkpoint(path, f"model/model.pt of run {run.info.run_id}", expect=expectation(data, method))
        wanted = method_config(params, method, data.name)
        apply_sampling_changes(model, {f: getattr(wanted, f) for f in cls.config_cls.sampling_fields
                                       if getattr(wanted, f) != getattr(model.config, f)}, "the reused model")
        model.meta = checkpoint_meta(data.name, method, seed, stage_hash, text_encoder=encoder.identity)
        print(f"mmfp: {method} on {data.name} seed {seed}: reusing the weights of run {run.info.run_id} (only "
              f"sampling settings differ)", file=sys.stderr)
        with tracking.run(params, data.name, method, seed, "model", stage_hash,
                          extra_tags={**tags, "reused_from": run.info.run_id},
                          detail="latent flow" if cls.needs_manifold else None) as active:
            import mlflow

            _log_params(mlflow, "method", merged_section(params, "methods", params_key(method), data.name))
            mlflow.log_params({"seed": seed, "text.model": params.get("text", {}).get("model", "")})
            _log_checkpoint(mlflow, model, out)
            return active.info.run_id
    return None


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
    m = load_checkpoint(path, expect=expectation(data))
    if not isinstance(m, MotionManifold):
        raise MMFPError(f"{path} is a {m.name} checkpoint, not a motion manifold; pass --manifold FILE of "
                        f"`mmfp train-manifold --task {data.name} --seed {seed} --out FILE`")
    h = manifold_hash(params, data.name, seed)
    if m.params_hash != h:
        raise MMFPError(f"{path} was trained for other params/seed than {data.name} seed {seed}; retrain it with "
                        f"`mmfp train-manifold --task {data.name} --seed {seed} --out {path}`")
    return m, checkpoint_run_id(params, m)


def sampling_changes(params: dict[str, Any], without_set: dict[str, Any], method: str, task: str) -> dict[str, Any]:
    """The method settings that ``--set`` changed: the fields of ``method``'s config for ``task`` that differ
    between ``params`` and ``without_set`` (the same params without the command's ``methods.*`` overrides)."""
    from dataclasses import fields

    wanted, base = method_config(params, method, task), method_config(without_set, method, task)
    return {f.name: getattr(wanted, f.name) for f in fields(wanted) if getattr(wanted, f.name) != getattr(base, f.name)}


def apply_sampling_changes(model: MotionMethod, changes: dict[str, Any], label: str) -> None:
    """Set the sampling settings ``changes`` on the trained ``model`` (validated as its config); a training
    setting is refused with one line, since the checkpoint's weights were trained with its own."""
    from dataclasses import replace

    cfg = model.config
    allowed = tuple(getattr(cfg, "sampling_fields", ()))
    for name, value in changes.items():
        if name not in allowed:
            which = f"its sampling settings are {', '.join(allowed)}" if allowed else "it has no sampling settings"
            raise MMFPError(f"--set methods.{params_key(model.name)}.*.{name}: {name} is a training setting; {label} "
                            f"was trained with {name}={getattr(cfg, name)!r} (retrain to change it; {which})")
    replace(cfg, **changes)  # validates the values as the config would
    for name, value in changes.items():  # in place: the method's parts share this config object
        setattr(cfg, name, value)


def load_model(params: dict[str, Any], task: str, method: str, run_id: str | None = None,
               checkpoint: Path | None = None, data: TaskData | None = None,
               sampling: dict[str, Any] | None = None) -> tuple[MotionMethod, str]:
    """A trained method with its text encoder attached, from a checkpoint file or an MLflow run. The checkpoint
    is read weights-only, its checksum verified, and it must be a ``method`` model of ``task``'s space, horizon
    and shape (``data``: the task's data, loaded when not given). ``sampling``: sampling settings to set on it
    (:func:`sampling_changes`; the checkpoint's own otherwise)."""
    check_supported(method, task, params)
    if checkpoint is not None:
        path, rid = Path(checkpoint), ""
        label = str(path)
    else:
        rid = resolve_run(params, task, method, run_id)
        path, label = tracking.download_checkpoint(params, rid), f"model/model.pt of run {rid}"
    data = data if data is not None else tasks.load(task, params)
    model = load_checkpoint(path, label, expect=expectation(data, method))
    encoder = TextEncoder.from_params(params, data.name, data)
    trained_on = (getattr(model, "meta", None) or {}).get("text_encoder")
    if trained_on and trained_on != encoder.identity:
        raise MMFPError(f"{label} was trained on the text vectors of {trained_on}, but this config gives "
                        f"{encoder.identity}; use the text encoder it was trained with (text.model, text.finetune, "
                        f"the {data.name} encoder folder) or retrain it")
    if int(model.spec.text_dim) != encoder.dim:
        raise MMFPError(f"{label} was trained on {model.spec.text_dim}-dim text vectors, but text.model "
                        f"{encoder.model_name} gives {encoder.dim}-dim ones; set text.model (--set text.model=...) to "
                        "the encoder it was trained with")
    model.attach_text_encoder(encoder)
    if sampling:
        apply_sampling_changes(model, sampling, label)
    return model, rid
