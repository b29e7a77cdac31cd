"""``mmfp task``: bring your own task (import two files), list the tasks, show one."""

from __future__ import annotations

import argparse
import json
from pathlib import Path


def add_parser(sub) -> None:
    from mmfp.cli.common import add_common

    task = sub.add_parser("task", help="import your own task from two files; list and show tasks")
    tsub = task.add_subparsers(dest="task_command", parser_class=type(task), required=True)
    imp = tsub.add_parser("import", help="register a task from DEMOS.npz + TEXTS.json (validated; no code)")
    imp.add_argument("name", help="task name: lower-case letters, digits and _")
    imp.add_argument("--demos", required=True, help=".npz with `trajectories`: (N, T, D) for R^D or (N, T, 4, 4) for SE(3)")
    imp.add_argument("--texts", required=True, help="JSON {attributes, demos, texts} (see the README)")
    imp.add_argument("--space", default=None, help="R^n or SE3 (default: from the array's shape)")
    imp.add_argument("--force", action="store_true", help="replace an imported task of that name")
    add_common(imp)
    imp.set_defaults(handler=_import)
    ls = tsub.add_parser("list", help="the built-in and imported tasks")
    add_common(ls)
    ls.set_defaults(handler=_list)
    show = tsub.add_parser("show", help="a task's space, demos, attributes, texts and accuracy columns (JSON)")
    show.add_argument("name")
    add_common(show)
    show.set_defaults(handler=_show)


def _import(args: argparse.Namespace) -> int:
    from mmfp.config import load_params
    from mmfp.tasks.imported import import_task

    params = load_params(args.params, args.overrides)
    folder = import_task(params, args.name, Path(args.demos), Path(args.texts), args.space, force=args.force)
    summary = _summary(params, args.name)
    print(f"imported task {args.name} into {folder}: {summary['n_demos']} demos of T = {summary['T']} in {summary['space']}, "
          f"{summary['n_texts']} texts; accuracy columns {', '.join(summary['accuracy_columns'])}")
    print(f"next: mmfp train --task {args.name} --method mmfp")
    return 0


def _summary(params, name: str) -> dict:
    from mmfp import tasks

    data = tasks.load(tasks.check_task_name(name, params), params)
    return {"task": data.name, "space": data.space, "n_demos": data.n_demos, "T": data.horizon,
            "attributes": data.attribute_values, "levels": data.task.levels(), "n_texts": len(data.texts),
            "accuracy_columns": data.task.accuracy_columns(),
            "scorer": "classifier" if data.task.uses_classifier else "geometric"}


def _list(args: argparse.Namespace) -> int:
    from mmfp import tasks
    from mmfp.config import load_params
    from mmfp.tasks.registry import BUILTIN_TASKS

    params = load_params(args.params, args.overrides)
    for name in tasks.task_names(params):
        task = tasks.get_task(name, params)
        kind = "built-in" if name in BUILTIN_TASKS else "imported"
        print(f"{name:16s} {task.space:5s} {kind:9s} attributes: {', '.join(task.attribute_names)}")
    return 0


def _show(args: argparse.Namespace) -> int:
    from mmfp.config import load_params

    print(json.dumps(_summary(load_params(args.params, args.overrides), args.name), indent=1))
    return 0
