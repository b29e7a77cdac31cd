"""MMFP on each task: latent dim m, text dim p, eta, delta, gamma, learning rates, widths."""

from __future__ import annotations

from mmfp.tuning.study import StudyDefinition, register_study

# Low-fidelity trials (multi-fidelity tuning): about a third of the pipeline's manifold and flow steps, so
# that 30 trials fit in under an hour per task on two cores (toy2d ~1 min, pouring/waving ~1.5 min a trial).
# The ranking favours settings that converge fast; the best ones are re-run at full budget by the pipeline.
TRIAL_BUDGET = {
    "toy2d": {"manifold.toy2d.steps": 1200, "methods.mmfp.toy2d.steps": 3000},
    "pouring": {"manifold.pouring.steps": 1000, "methods.mmfp.pouring.steps": 2500},
    "waving": {"manifold.waving.steps": 1000, "methods.mmfp.waving.steps": 4000},
}


def _space(task: str):
    def suggest(trial) -> dict:
        width = trial.suggest_categorical("velocity_width", [128, 256, 512])
        return {
            f"manifold.{task}.latent_dim": trial.suggest_int("latent_dim", 2, 6),
            f"manifold.{task}.eta": trial.suggest_float("eta", 1e-6, 1e-2, log=True),
            f"manifold.{task}.delta": trial.suggest_float("delta", 1e-4, 1.0, log=True),
            f"manifold.{task}.lr": trial.suggest_float("manifold_lr", 3e-4, 3e-3, log=True),
            f"methods.mmfp.{task}.text_dim": trial.suggest_int("text_dim", 2, 8),
            f"methods.mmfp.{task}.gamma": trial.suggest_float("gamma", 1e-2, 10.0, log=True),
            f"methods.mmfp.{task}.lr": trial.suggest_float("flow_lr", 3e-4, 3e-3, log=True),
            f"methods.mmfp.{task}.velocity_hidden": [width] * 3,
        }

    return suggest


for _task in ("toy2d", "pouring", "waving"):
    register_study(StudyDefinition(name=f"mmfp-{_task}", task=_task, method="mmfp", suggest=_space(_task),
                                   budget=TRIAL_BUDGET[_task], n_trials=30,
                                   # flow-matching loss per latent dimension: comparable across m and gamma
                                   prune_monitor="val/flow_matching", prune_divide_by=f"manifold.{_task}.latent_dim"))
