"""``mmfp train`` and ``mmfp train-manifold``: one MLflow run per stage; they print the run id.

Everything that can be checked is checked before a run opens (method and manifold configs, the task, the text
model, the writability of ``--out``, ``--manifold`` and the MLflow store), so a rejected command leaves no run.
A long training writes a resume file every ``training.checkpoint_every`` steps; after a kill (SIGTERM: exit 143,
the run KILLED) the same command continues from it."""

from __future__ import annotations

import argparse
from pathlib import Path

from mmfp.cli.common import add_common, load, threads


def add_parser(sub) -> None:
    train = sub.add_parser("train", help="train a method on a task (one MLflow run per stage); prints the run id")
    train.add_argument("--task", required=True)
    train.add_argument("--method", required=True)
    train.add_argument("--seed", type=int, default=0)
    train.add_argument("--out", default=None, help="also write the checkpoint here (for DVC)")
    train.add_argument("--manifold", default=None,
                       help="motion manifold checkpoint to use (two-stage methods); trained and written here if absent")
    train.add_argument("--no-progress", action="store_true")
    add_common(train)
    train.set_defaults(handler=cmd_train)

    man = sub.add_parser("train-manifold", help="train (or reuse) the motion manifold of a task and seed")
    man.add_argument("--task", required=True)
    man.add_argument("--seed", type=int, default=0)
    man.add_argument("--out", required=True, help="checkpoint file")
    man.add_argument("--no-progress", action="store_true")
    add_common(man)
    man.set_defaults(handler=cmd_train_manifold)


def cmd_train(args: argparse.Namespace) -> int:
    from mmfp.pipeline.runner import check_supported, train_method

    params = load(args)
    threads(params)
    check_supported(args.method, args.task, params)
    run_id = train_method(params, args.task, args.method, args.seed, progress=not args.no_progress,
                          out=Path(args.out) if args.out else None,
                          manifold_path=Path(args.manifold) if args.manifold else None)
    print(run_id)
    return 0


def cmd_train_manifold(args: argparse.Namespace) -> int:
    from mmfp import tasks
    from mmfp.config import merged_section
    from mmfp.methods.manifold import ManifoldConfig
    from mmfp.pipeline.runner import check_outputs, get_or_train_manifold

    params = load(args)
    threads(params)
    task = tasks.check_task_name(args.task, params)
    ManifoldConfig.from_dict(merged_section(params, "manifold", None, task))  # before any run or data
    out = Path(args.out)
    check_outputs(params, task, [out])  # creates out's folder; one line when it (or the store) is not writable
    data = tasks.load(task, params)
    model, run_id = get_or_train_manifold(params, data, args.seed, progress=not args.no_progress, out=out)
    if not out.exists():
        model.save(out)
    print(run_id)
    return 0
