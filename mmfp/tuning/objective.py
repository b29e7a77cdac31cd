"""One trial: its params, its training, its score.

A trial trains on the task with part of the training paraphrases held back, and scores *validation texts*
(those held-back paraphrases; never the held-out paraphrases of robust MMD). With ``text.finetune`` on, the trials'
text encoder is fine-tuned on the same training split (once per study), so the validation texts are new to it too: objective = mean validation MMD
over levels + (1 - mean accuracy) + jerk_weight x log10(jerk of the samples / jerk of the demonstrations), to be
minimised (a documented scalarisation: the first two terms are in [0, 2] and of equal weight; the smoothness term
keeps a study from trading smooth motions for accuracy, which the first studies without it did). Each trial is a
nested MLflow run under one parent run per study.
"""

from __future__ import annotations

import copy
from typing import Any, Iterable, Mapping

from mmfp.config import Params, get_value, params_hash
from mmfp.tuning.definitions import StudyDefinition


def worker_id() -> str:
    """``host:pid`` of this worker process (recorded on each trial it runs)."""
    import os
    import socket

    return f"{socket.gethostname()}:{os.getpid()}"


def trial_params(defn: StudyDefinition, base: Params, values: Mapping[str, Any],
                 overrides: Iterable[str] = ()) -> Params:
    """The trial's params: ``base`` (composed without ``--set``) <- the study's budget <- the user's ``--set``
    ``overrides`` (so they can shrink or grow the budget) <- the trial's suggested ``values``."""
    base = base if isinstance(base, Params) else Params(base)
    params = base.overlay(dict(defn.budget), f"study {defn.name} budget")
    params = params.overlay(list(overrides), "--set")
    return params.overlay(dict(values), f"study {defn.name} trial")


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


def scalarise(result, jerk_weight: float = 0.0, demo_jerk: float | None = None) -> float:
    """Mean validation MMD over levels + (1 - mean accuracy over the task's accuracy columns)
    [+ jerk_weight x log10(result.jerk / demo_jerk) when both are given]."""
    import math

    import numpy as np

    mmd = float(np.mean(list(result.mmd.values())))
    acc = float(np.mean(list(result.accuracy.values()))) if result.accuracy else 0.0
    value = mmd + (1.0 - acc)
    if jerk_weight and demo_jerk and math.isfinite(result.jerk) and result.jerk > 0:
        value += jerk_weight * math.log10(result.jerk / demo_jerk)
    return value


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


def run_trial(defn: StudyDefinition, base: Params, trial, parent_run_id: str | None,
              overrides: Iterable[str] = ()) -> float:
    """Train and score one trial; logged as a nested MLflow run."""
    import optuna

    from mmfp import tasks
    from mmfp.evaluation.protocol import evaluate
    from mmfp.methods.registry import get_method
    from mmfp.pipeline import tracking
    from mmfp.pipeline.runner import _mlflow_logger, fit_manifold, fit_method
    from mmfp.pipeline.text_encoder import study_text_encoder

    trial.set_user_attr("worker", worker_id())
    values = defn.suggest(trial)
    params = trial_params(defn, base, values, overrides)
    data = tasks.load(defn.task, params)
    train, val_texts = validation_split(data, defn.val_fraction)
    encoder = study_text_encoder(params, train)  # fine-tuned without the validation paraphrases
    with tracking.run(params, defn.task, defn.method, defn.seed, "study-trial", params_hash(values),
                      extra_tags={"study": defn.name, "trial": str(trial.number)}, parent_run_id=parent_run_id) as active:
        import mlflow

        mlflow.log_params({k: v for k, v in values.items()})
        manifold = fit_manifold(params, train, defn.seed, progress=False) if get_method(defn.method).needs_manifold else None
        callbacks = []
        if len(defn.directions) == 1 and defn.prune_monitor:
            scale = float(get_value(params, defn.prune_divide_by)) if defn.prune_divide_by else 1.0
            callbacks.append(pruning_callback(trial, defn.prune_monitor, scale))
        try:
            model = fit_method(params, defn.method, train, encoder, defn.seed, manifold, progress=False,
                               logger=_mlflow_logger(params, active.info.run_id), callbacks=callbacks)
        except optuna.TrialPruned:
            mlflow.set_tag("optuna_state", "PRUNED")
            raise
        result = evaluate(model, data, params, texts=val_texts, n_samples=defn.n_samples, progress=False)
        demo_jerk = None
        if defn.jerk_weight:
            from mmfp.evaluation.metrics import jerk

            demo_jerk = jerk(data.trajectories, data.space)
            mlflow.log_metric("val_jerk_ratio", result.jerk / demo_jerk)
        value = scalarise(result, defn.jerk_weight, demo_jerk)
        from mmfp.pipeline.evaluation_runs import flat_metrics

        mlflow.log_metrics({f"val_{k}": v for k, v in flat_metrics(result.to_json()).items()})
        mlflow.log_metric("objective", value)
        trial.set_user_attr("mlflow_run_id", active.info.run_id)
        return value
