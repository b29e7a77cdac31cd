"""MMFP on each task: latent dim m, text dim p, eta, delta, gamma, learning rates, widths."""

from __future__ import annotations

from mmfp.tuning.definitions import StudyDefinition, register_study
from mmfp.tuning.space import Choice, Float, Int, SearchSpace

# Low-fidelity trials (multi-fidelity tuning): about a third of the pipeline's manifold and flow steps, so
# that 30 trials fit in under an hour per task on two cores (toy2d ~1 min, pouring/waving ~1.5 min a trial).
# The ranking favours settings that converge fast; the best ones are re-run at full budget by the pipeline.
TRIAL_BUDGET = {
    "toy2d": {"manifold.toy2d.steps": 1200, "methods.mmfp.toy2d.steps": 3000},
    "pouring": {"manifold.pouring.steps": 1000, "methods.mmfp.pouring.steps": 2500},
    "waving": {"manifold.waving.steps": 1000, "methods.mmfp.waving.steps": 4000},
}

SPACE = SearchSpace(
    params={
        "velocity_width": Choice(128, 256, 512),
        "latent_dim": Int(2, 6),
        "eta": Float(1e-6, 1e-2, log=True),
        "delta": Float(1e-4, 1.0, log=True),
        "manifold_lr": Float(3e-4, 3e-3, log=True),
        "text_dim": Int(2, 8),
        "gamma": Float(1e-2, 10.0, log=True),
        "flow_lr": Float(3e-4, 3e-3, log=True),
    },
    keys={
        "manifold.{task}.latent_dim": "latent_dim",
        "manifold.{task}.eta": "eta",
        "manifold.{task}.delta": "delta",
        "manifold.{task}.lr": "manifold_lr",
        "methods.mmfp.{task}.text_dim": "text_dim",
        "methods.mmfp.{task}.gamma": "gamma",
        "methods.mmfp.{task}.lr": "flow_lr",
        "methods.mmfp.{task}.velocity_hidden": ("velocity_width",) * 3,
    },
)

for _task in ("toy2d", "pouring", "waving"):
    register_study(StudyDefinition(name=f"mmfp-{_task}", task=_task, method="mmfp", space=SPACE.for_task(_task),
                                   budget=TRIAL_BUDGET[_task], n_trials=30,
                                   # flow-matching loss per latent dimension: comparable across m and gamma
                                   prune_monitor="val/flow_matching", prune_divide_by=f"manifold.{_task}.latent_dim"))

# The same search with smoothness in the objective (jerk_weight x log10(jerk / the demonstrations' jerk); see
# mmfp.tuning.objective): the first studies' bests traded smooth samples for accuracy (tuned pouring jerk 4.1e-4
# against 1.2e-4 untuned). Trained with the generated paraphrases of params.yaml, like the pipeline.
SMOOTH_JERK_WEIGHT = 0.2
for _task in ("pouring", "waving"):
    register_study(StudyDefinition(name=f"mmfp-smooth-{_task}", task=_task, method="mmfp", space=SPACE.for_task(_task),
                                   budget=TRIAL_BUDGET[_task], n_trials=12, jerk_weight=SMOOTH_JERK_WEIGHT,
                                   prune_monitor="val/flow_matching", prune_divide_by=f"manifold.{_task}.latent_dim"))
