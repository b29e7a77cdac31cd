"""DDPM, FM and RFM directly in trajectory space: widths, steps (diffusion / ODE), lr."""

from __future__ import annotations

from mmfp.tuning.definitions import StudyDefinition, register_study
from mmfp.tuning.space import Choice, Float, Int, Repeat, SearchSpace

TASKS = {"ddpm": ("toy2d", "pouring", "waving"), "fm": ("toy2d", "waving"), "rfm": ("pouring",)}

# Training steps per trial. These three studies ran at 1500 steps, half the pipeline's budget: their
# bests did not hold up at the full budget on ddpm-pouring (docs/tuning.md). Every other study trains at the
# pipeline's own steps (no override), so a trial ranks settings as the pipeline will train them.
SHORT_BUDGET_STEPS = {("ddpm", "toy2d"): 1500, ("fm", "toy2d"): 1500, ("ddpm", "pouring"): 1500}


def _budget(method: str, task: str) -> dict:
    steps = SHORT_BUDGET_STEPS.get((method, task))
    return {} if steps is None else {f"methods.{method}.{task}.steps": steps}


def space(method: str) -> SearchSpace:
    hidden = "hidden" if method == "ddpm" else "velocity_hidden"
    own = {"diffusion_steps": Choice(50, 100, 200)} if method == "ddpm" else {"ode_steps": Choice(10, 20, 40)}
    return SearchSpace(
        params={"width": Choice(256, 512, 1024), "depth": Int(2, 4), "lr": Float(1e-4, 3e-3, log=True), **own},
        keys={f"methods.{method}.{{task}}.{hidden}": Repeat("width", "depth"), f"methods.{method}.{{task}}.lr": "lr",
              **{f"methods.{method}.{{task}}.{k}": k for k in own}},
    )


for _method, _tasks in TASKS.items():
    for _task in _tasks:
        register_study(StudyDefinition(name=f"{_method}-{_task}", task=_task, method=_method,
                                       space=space(_method).for_task(_task),
                                       budget=_budget(_method, _task), n_trials=30,
                                       prune_monitor="val/x0_mse" if _method == "ddpm" else "val/flow_matching"))
