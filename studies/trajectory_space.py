"""DDPM, FM and RFM directly in trajectory space: widths, steps (diffusion / ODE), lr."""

from __future__ import annotations

from mmfp.tuning.study import StudyDefinition, register_study

TASKS = {"ddpm": ("toy2d", "pouring", "waving"), "fm": ("toy2d", "waving"), "rfm": ("pouring",)}

# Training steps per trial. These three studies ran (session 5) at 1500 steps, half the pipeline's budget: their
# bests did not hold up at the full budget on ddpm-pouring (params.yaml). Every other study trains at the
# pipeline's own steps (no override), so a trial ranks settings as the pipeline will train them.
SHORT_BUDGET_STEPS = {("ddpm", "toy2d"): 1500, ("fm", "toy2d"): 1500, ("ddpm", "pouring"): 1500}


def _budget(method: str, task: str) -> dict:
    steps = SHORT_BUDGET_STEPS.get((method, task))
    return {} if steps is None else {f"methods.{method}.{task}.steps": steps}


def _space(method: str, task: str):
    def suggest(trial) -> dict:
        width = trial.suggest_categorical("width", [256, 512, 1024])
        depth = trial.suggest_int("depth", 2, 4)
        hidden_key = "hidden" if method == "ddpm" else "velocity_hidden"
        out = {
            f"methods.{method}.{task}.{hidden_key}": [width] * depth,
            f"methods.{method}.{task}.lr": trial.suggest_float("lr", 1e-4, 3e-3, log=True),
        }
        if method == "ddpm":
            out[f"methods.ddpm.{task}.diffusion_steps"] = trial.suggest_categorical("diffusion_steps", [50, 100, 200])
        else:
            out[f"methods.{method}.{task}.ode_steps"] = trial.suggest_categorical("ode_steps", [10, 20, 40])
        return out

    return suggest


for _method, _tasks in TASKS.items():
    for _task in _tasks:
        register_study(StudyDefinition(name=f"{_method}-{_task}", task=_task, method=_method,
                                       suggest=_space(_method, _task),
                                       budget=_budget(_method, _task), n_trials=30,
                                       prune_monitor="val/x0_mse" if _method == "ddpm" else "val/flow_matching"))
