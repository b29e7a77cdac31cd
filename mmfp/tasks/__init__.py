"""Tasks: each one a class behind :class:`mmfp.tasks.base.Task`; ``load(name, params)`` gives its data."""

from mmfp.tasks.registry import check_task_name, load, load_text_sets, task_names

__all__ = ["check_task_name", "load", "load_text_sets", "task_names"]
