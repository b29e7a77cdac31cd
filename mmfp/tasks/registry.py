"""The tasks: the built-in ones by name -> ``module:Class``, plus every task imported into the project.

``get_task(name, params)`` gives the :class:`~mmfp.tasks.base.Task`; ``load(name, params)`` its validated
data. Imported tasks live in ``imported_tasks_dir`` (params.yaml, default ``user_tasks/``), one folder each.
"""

from __future__ import annotations

import importlib
from pathlib import Path
from typing import Any

from mmfp.errors import MMFPError
from mmfp.tasks.base import Task, TaskData, TextSpec

BUILTIN_TASKS: dict[str, str] = {
    "toy2d": "mmfp.tasks.toy2d:Toy2DTask",
    "pouring": "mmfp.tasks.pouring:PouringTask",
    "waving": "mmfp.tasks.waving:WavingTask",
}
IMPORTED_MODULE = "mmfp.tasks.imported"


def _params(params: Any | None):
    if params is not None:
        return params
    from mmfp.config import load_params

    return load_params()


def imported_tasks_dir(params: Any) -> Path:
    from mmfp.config import resolve_path

    return resolve_path(params, str(params.get("imported_tasks_dir", "user_tasks")))


def imported_task_names(params: Any) -> list[str]:
    from mmfp.tasks.imported import TASK_FILE

    root = imported_tasks_dir(params)
    if not root.is_dir():
        return []
    return sorted(p.name for p in root.iterdir() if (p / TASK_FILE).is_file() and p.name not in BUILTIN_TASKS)


def task_names(params: Any | None = None) -> list[str]:
    """Built-in tasks, then the imported ones (sorted)."""
    return list(BUILTIN_TASKS) + imported_task_names(_params(params))


def check_task_name(name: str, params: Any | None = None) -> str:
    names = task_names(params)
    if name not in names:
        raise MMFPError(f"unknown task {name!r}; choose one of: {', '.join(names)} "
                        "(or import your own: mmfp task import NAME --demos FILE.npz --texts FILE.json)")
    return name


def task_module(name: str) -> str:
    """The module that defines task ``name`` (for code-dependency tracking)."""
    return BUILTIN_TASKS[name].partition(":")[0] if name in BUILTIN_TASKS else IMPORTED_MODULE


def get_task(name: str, params: Any | None = None) -> Task:
    params = _params(params)
    if name in BUILTIN_TASKS:
        module, _, attr = BUILTIN_TASKS[name].partition(":")
        return getattr(importlib.import_module(module), attr)(params)
    check_task_name(name, params)
    from mmfp.tasks.imported import ImportedTask

    return ImportedTask(params, name, imported_tasks_dir(params) / name)


def load(name: str, params: Any | None = None) -> TaskData:
    """Build or read a task's demonstrations and texts, validated."""
    return get_task(name, params).load()


def load_text_sets(name: str, params: Any | None = None) -> tuple[list[TextSpec], dict[str, list[str]], dict[str, list[str]]]:
    """A task's training texts, training paraphrases and held-out paraphrases."""
    return get_task(name, params).text_sets()
