"""Tasks: each one a :class:`mmfp.tasks.base.Task`; ``load(name, params)`` gives its validated data."""

from mmfp.tasks.registry import check_task_name, get_task, load, load_text_sets, task_module, task_names

__all__ = ["check_task_name", "get_task", "load", "load_text_sets", "task_module", "task_names"]
