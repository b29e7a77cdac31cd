"""``mmfp report``: result tables from metrics JSON files or from MLflow."""

from __future__ import annotations

import argparse
from pathlib import Path

from mmfp.cli.common import add_common, load


def add_parser(sub) -> None:
    rep = sub.add_parser("report", help="build result tables from metrics JSON files or from MLflow")
    rep.add_argument("--task", required=True, action="append", help="repeatable")
    rep.add_argument("--metrics-dir", default="metrics", help="folder of <task>/<method>/seed<S>.json files (the seeds of params.yaml `seeds`)")
    rep.add_argument("--from-mlflow", action="store_true", help="read the newest evaluate runs from MLflow instead")
    rep.add_argument("--out", default="reports/tables")
    rep.add_argument("--readme", default=None, help="also replace the <!-- table:TASK --> block of this file")
    rep.add_argument("--keep-previous", action="store_true",
                     help="keep, marked with a dagger, the rows of the pipeline's methods that have no metrics now "
                          "from the table already in --out (a partial rebuild)")
    add_common(rep)
    rep.set_defaults(handler=cmd_report)


def cmd_report(args: argparse.Namespace) -> int:
    from mmfp.reporting.build import build_report

    params = load(args)
    for task in args.task:
        paths = build_report(params, task, Path(args.metrics_dir), Path(args.out), from_mlflow=args.from_mlflow,
                             keep_previous=args.keep_previous, readme=Path(args.readme) if args.readme else None)
        for p in paths:
            print(f"wrote {p}")
        if args.readme:
            print(f"updated the {task} table in {args.readme}")
    return 0
