"""Optuna studies: tune MMFP and the baselines the same way.

A study definition (``studies/*.py``) gives a search space (params overrides per trial), a fixed trial
budget, directions and a default trial count. A trial trains on the task with part of the training
paraphrases held back, and scores *validation texts* (those held-back paraphrases; never the held-out
paraphrases of robust MMD): objective = mean validation MMD over levels + (1 - mean accuracy), to be
minimised (a documented scalarisation; both terms are in [0, 2] and equal weight). Each trial is a
nested MLflow run under one parent run per study. Storage: ``sqlite:///studies/optuna.db`` by default,
any RDB URL (PostgreSQL for many workers/machines).
"""

from __future__ import annotations

import copy
import importlib
import pkgutil
from dataclasses import dataclass, field
from typing import Any, Callable

from mmfp.errors import MMFPError

Suggest = Callable[[Any], dict[str, Any]]  # optuna.Trial -> {"dotted.params.key": value}


@dataclass(frozen=True)
class StudyDefinition:
    name: str
    task: str
    method: str
    suggest: Suggest
    budget: dict[str, Any] = field(default_factory=dict)  # fixed overrides for every trial (shorter runs)
    directions: tuple[str, ...] = ("minimize",)
    n_trials: int = 30
    timeout: float | None = None
    n_samples: int = 50  # samples per validation text
    val_fraction: float = 0.34  # share of each text's training paraphrases held back for validation
    seed: int = 0
    # pruning (single objective): the validation metric reported each epoch, divided by the value of the params
    # key ``prune_divide_by`` when set. It must be comparable across trials: MMFP's val/loss adds gamma x the
    # text term and its flow-matching loss grows with the latent dim (pruned on it: 20 of 21 pruned trials had m >= 4).
    prune_monitor: str | None = "val/loss"
    prune_divide_by: str | None = None


_STUDIES: dict[str, StudyDefinition] = {}


def register_study(defn: StudyDefinition) -> StudyDefinition:
    _STUDIES[defn.name] = defn
    return defn


def _load_definitions() -> None:
    import studies

    for info in pkgutil.iter_modules(studies.__path__):
        if not info.name.startswith("_"):
            importlib.import_module(f"studies.{info.name}")


def study_names() -> list[str]:
    _load_definitions()
    return sorted(_STUDIES)


def get_study(name: str) -> StudyDefinition:
    _load_definitions()
    if name not in _STUDIES:
        raise MMFPError(f"unknown study {name!r}; choose one of: {', '.join(sorted(_STUDIES))}")
    return _STUDIES[name]


def set_nested(params: dict[str, Any], dotted: str, value: Any) -> None:
    """Set ``a.b.c`` in params; intermediate task blocks may be created, top-level sections must exist."""
    parts = dotted.split(".")
    if parts[0] not in params:
        raise MMFPError(f"study override {dotted!r}: params.yaml has no section {parts[0]!r}")
    node = params
    for p in parts[:-1]:
        if node.get(p) is None:
            node[p] = {}
        node = node[p]
    node[parts[-1]] = value


def lookup(params: dict[str, Any], dotted: str) -> Any:
    """``params`` value at a dotted key; a task block without the key falls back to its ``default`` block."""
    parts = dotted.split(".")
    node: Any = params
    for i, part in enumerate(parts):
        if isinstance(node, dict) and part in node:
            node = node[part]
        elif i == len(parts) - 1 and isinstance(node, dict) and i >= 1:
            return lookup(params, ".".join(parts[:-2] + ["default", part]))
        else:
            raise MMFPError(f"params.yaml has no key {dotted!r}")
    return node


def pruning_callback(trial, monitor: str, divide_by: float = 1.0):
    """optuna-integration's Lightning pruning callback, reporting ``monitor / divide_by`` each validation epoch."""
    import warnings

    import optuna
    from optuna_integration import PyTorchLightningPruningCallback

    class ScaledPruning(PyTorchLightningPruningCallback):
        def on_validation_end(self, trainer, pl_module) -> None:
            if trainer.sanity_checking:
                return
            score = trainer.callback_metrics.get(self.monitor)
            if score is None:
                warnings.warn(f"pruning: {self.monitor!r} is not logged by this method; the trial is not pruned")
                return
            epoch = pl_module.current_epoch
            self._trial.report(float(score) / divide_by, step=epoch)
            if self._trial.should_prune():
                raise optuna.TrialPruned(f"Trial was pruned at epoch {epoch}.")

    return ScaledPruning(trial, monitor=monitor)


def validation_split(data, fraction: float):
    """(data with fewer training paraphrases, validation EvalTexts from the held-back ones)."""
    from mmfp.evaluation.protocol import EvalText

    train = copy.copy(data)
    train.paraphrases_train = {}
    val = []
    for spec in data.texts:
        ps = list(data.paraphrases_train[spec.text])
        k = max(1, round(fraction * len(ps)))
        train.paraphrases_train[spec.text] = ps[:-k]
        val += [EvalText(p, dict(spec.attributes), "seen") for p in ps[-k:]]
    return train, val


def scalarise(result) -> float:
    """Mean validation MMD over levels + (1 - mean accuracy over the task's accuracy columns)."""
    import numpy as np

    mmd = float(np.mean(list(result.mmd.values())))
    acc = float(np.mean(list(result.accuracy.values()))) if result.accuracy else 0.0
    return mmd + (1.0 - acc)


def worker_id() -> str:
    """``host:pid`` of this worker process (recorded on each trial it runs)."""
    import os
    import socket

    return f"{socket.gethostname()}:{os.getpid()}"


def trial_params(defn: StudyDefinition, base: dict[str, Any], values: dict[str, Any]) -> dict[str, Any]:
    """The trial's params: the study's budget, then the user's ``--set`` overrides, then the suggested values."""
    from mmfp.config import apply_override

    params = copy.deepcopy(base)
    for k, v in defn.budget.items():
        set_nested(params, k, v)
    for item in base.get("_overrides", []):
        apply_override(params, item)
    params.pop("_overrides", None)
    for k, v in values.items():
        set_nested(params, k, v)
    return params


def run_trial(defn: StudyDefinition, base: dict[str, Any], trial, parent_run_id: str | None) -> float:
    """Train and score one trial; logged as a nested MLflow run."""
    import optuna

    from mmfp import tasks
    from mmfp.pipeline import tracking
    from mmfp.config import params_hash
    from mmfp.evaluation.protocol import evaluate
    from mmfp.methods.base import get_method
    from mmfp.pipeline.runner import _mlflow_logger, fit_manifold, fit_method
    from mmfp.text.encoder import TextEncoder

    trial.set_user_attr("worker", worker_id())
    values = defn.suggest(trial)
    params = trial_params(defn, base, values)
    data = tasks.load(defn.task, params)
    train, val_texts = validation_split(data, defn.val_fraction)
    encoder = TextEncoder.from_params(params)
    with tracking.run(params, defn.task, defn.method, defn.seed, "study-trial", params_hash(values),
                      extra_tags={"study": defn.name, "trial": str(trial.number)}, parent_run_id=parent_run_id) as active:
        import mlflow

        mlflow.log_params({k: v for k, v in values.items()})
        manifold = fit_manifold(params, train, defn.seed, progress=False) if get_method(defn.method).needs_manifold else None
        callbacks = []
        if len(defn.directions) == 1 and defn.prune_monitor:
            scale = float(lookup(params, defn.prune_divide_by)) if defn.prune_divide_by else 1.0
            callbacks.append(pruning_callback(trial, defn.prune_monitor, scale))
        try:
            model = fit_method(params, defn.method, train, encoder, defn.seed, manifold, progress=False,
                               logger=_mlflow_logger(params, active.info.run_id), callbacks=callbacks)
        except optuna.TrialPruned:
            mlflow.set_tag("optuna_state", "PRUNED")
            raise
        result = evaluate(model, data, params, texts=val_texts, n_samples=defn.n_samples, progress=False)
        value = scalarise(result)
        from mmfp.pipeline.evaluation_runs import flat_metrics

        mlflow.log_metrics({f"val_{k}": v for k, v in flat_metrics(result.to_json()).items()})
        mlflow.log_metric("objective", value)
        trial.set_user_attr("mlflow_run_id", active.info.run_id)
        return value


def storage_for(url: str):
    """An Optuna storage; RDB URLs get heartbeats so that a killed worker's trial is retried."""
    from pathlib import Path

    import optuna
    from optuna.storages import RetryHeartbeatStaleTrialCallback

    if url.startswith("journal:"):
        from optuna.storages.journal import JournalFileBackend

        Path(url[len("journal:"):]).parent.mkdir(parents=True, exist_ok=True)
        return optuna.storages.JournalStorage(JournalFileBackend(url[len("journal:"):]))
    if url.startswith("sqlite:///"):
        Path(url[len("sqlite:///"):]).parent.mkdir(parents=True, exist_ok=True)
    import warnings

    import sqlalchemy.exc

    hint = "use sqlite:///FILE.db, postgresql://USER@HOST:PORT/DB or journal:FILE"
    try:
        with warnings.catch_warnings():  # heartbeats are "experimental" in Optuna 5 (stable since 2.8 in practice)
            warnings.simplefilter("ignore", optuna.exceptions.ExperimentalWarning)
            return optuna.storages.RDBStorage(
                url, heartbeat_interval=30, grace_period=90,
                heartbeat_stale_trial_callback=RetryHeartbeatStaleTrialCallback(max_retry=1))
    except sqlalchemy.exc.ArgumentError:
        raise MMFPError(f"storage URL {url!r} is not a database URL; {hint}") from None
    except sqlalchemy.exc.NoSuchModuleError:
        raise MMFPError(f"storage URL {url!r} names an unknown database dialect; {hint}") from None
    except ModuleNotFoundError as exc:
        raise MMFPError(f"storage URL {url!r} needs the Python package {exc.name!r}; pip install it") from None
    except (sqlalchemy.exc.OperationalError, ValueError) as exc:
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise MMFPError(f"cannot open storage {url!r}: {first}") from None


def copy_study(name: str, from_url: str, to_url: str) -> int:
    """Copy study ``name`` with all its trials from one storage to another; returns the number of trials.
    The target must not hold a study of that name (nothing is merged or overwritten)."""
    import optuna

    source, target = storage_for(from_url), storage_for(to_url)
    if name not in {s.study_name for s in optuna.get_all_study_summaries(storage=source)}:
        raise MMFPError(f"no study {name!r} in {from_url}; `mmfp study list --storage URL` shows what is there")
    if name in {s.study_name for s in optuna.get_all_study_summaries(storage=target)}:
        raise MMFPError(f"{to_url} already holds a study {name!r}; copy to another storage or delete it there first")
    optuna.copy_study(from_study_name=name, from_storage=source, to_storage=target)
    return len(optuna.load_study(study_name=name, storage=target).trials)


def sampler_seed(study_seed: int, n_trials_stored: int, worker_salt: str = "", study_name: str = "") -> int:
    """The sampler's seed for a process joining a study.

    A fresh study run by one process is seeded with the study's seed, mixed with the study's name when given,
    so that studies of one method family on different tasks do not draw the same random start-up trials
    (reproducible either way). A process that resumes a study, or one of several workers, gets a seed mixed
    with the number of trials already stored and its worker id: with one fixed seed, every resumed or parallel
    process would replay the same random start-up trials (seen here: a resumed study re-ran an earlier
    trial's parameters exactly).
    """
    import zlib

    if n_trials_stored == 0 and not worker_salt:
        return zlib.crc32(f"{study_seed}:{study_name}".encode()) if study_name else int(study_seed)
    return zlib.crc32(f"{study_seed}:{n_trials_stored}:{worker_salt}{study_name}".encode())


def open_study(defn: StudyDefinition, storage_url: str, worker_salt: str = ""):
    import optuna

    kwargs = dict(study_name=defn.name, storage=storage_for(storage_url), load_if_exists=True)
    if len(defn.directions) == 1:
        study = optuna.create_study(direction=defn.directions[0],
                                    pruner=optuna.pruners.MedianPruner(n_startup_trials=5, n_warmup_steps=5), **kwargs)
    else:
        study = optuna.create_study(directions=list(defn.directions), **kwargs)
    seed = sampler_seed(defn.seed, len(study.trials), worker_salt, defn.name)
    study.sampler = optuna.samplers.TPESampler(seed=seed, n_startup_trials=8)
    return study


def parent_run(params: dict[str, Any], defn: StudyDefinition) -> str:
    """The study's parent MLflow run (reused when the study resumes)."""
    from mmfp.pipeline import tracking

    runs = tracking.find_runs_any_status(params, defn.task, {"stage": "study", "study": defn.name})
    if runs:
        return runs[0].info.run_id
    mlflow = tracking.setup(params)
    exp = tracking.experiment_id(params, defn.task)
    run = mlflow.MlflowClient().create_run(exp, run_name=f"study-{defn.name}", tags={
        "task": defn.task, "method": defn.method, "stage": "study", "study": defn.name, "seed": str(defn.seed),
        "git_commit": tracking.git_commit(params.get("_params_dir")), "params_hash": "", "dvc_stage": ""})
    return run.info.run_id


def optimize(defn: StudyDefinition, params: dict[str, Any], storage_url: str, n_trials: int | None,
             timeout: float | None, parent_run_id: str | None = None, worker_salt: str = "") -> Any:
    """Run trials in this process until the study has ``n_trials`` finished trials (resumable).
    ``worker_salt`` (a worker's id) decorrelates the samplers of parallel workers."""
    import optuna

    study = open_study(defn, storage_url, worker_salt)
    parent = parent_run_id or parent_run(params, defn)
    target = n_trials if n_trials is not None else defn.n_trials
    done = sum(t.state.is_finished() for t in study.trials)
    remaining = max(0, target - done)
    if remaining:
        study.optimize(lambda t: run_trial(defn, params, t, parent), n_trials=remaining,
                       timeout=timeout if timeout is not None else defn.timeout, catch=(Exception,),
                       callbacks=[optuna.study.MaxTrialsCallback(target, states=None)])
    return study
