"""DDPM, FM and RFM directly in trajectory space: widths, steps (diffusion / ODE), lr."""

from __future__ import annotations

from mmfp.study import StudyDefinition, register_study

TASKS = {"ddpm": ("toy2d", "pouring", "waving"), "fm": ("toy2d", "waving"), "rfm": ("pouring",)}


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
                                       budget={f"methods.{_method}.{_task}.steps": 1500}, n_trials=30,
                                       prune_monitor="val/x0_mse" if _method == "ddpm" else "val/flow_matching"))
