"""``mmfp train`` and ``mmfp train-manifold``: one MLflow run per stage; they print the run id."""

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
    from mmfp.pipeline.runner import get_or_train_manifold

    params = load(args)
    threads(params)
    data = tasks.load(tasks.check_task_name(args.task, params), params)
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    model, run_id = get_or_train_manifold(params, data, args.seed, progress=not args.no_progress, out=out)
    if not out.exists():
        model.save(out)
    print(run_id)
    return 0
