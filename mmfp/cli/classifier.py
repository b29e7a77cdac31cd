"""``mmfp classifier``: a task's attribute classifiers (for the accuracy columns)."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from mmfp.cli.common import add_common, load, threads


def add_parser(sub) -> None:
    clf = sub.add_parser("classifier", help="train a task's attribute classifiers (a task scored geometrically, "
                         "e.g. toy2d, gets a small record instead): the scorer of its accuracy columns")
    clf.add_argument("--task", required=True)
    clf.add_argument("--out", default=None, help="checkpoint (default: evaluation.classifier_dir/<task>/scorer.pt)")
    add_common(clf)
    clf.set_defaults(handler=cmd_classifier)


def cmd_classifier(args: argparse.Namespace) -> int:
    from mmfp import tasks
    from mmfp.evaluation.classifiers import classifier_path, prepare_scorer

    params = load(args)
    threads(params)
    data = tasks.load(tasks.check_task_name(args.task, params), params)
    out = Path(args.out) if args.out else classifier_path(params, data.name)
    summary = prepare_scorer(data, params, out)
    print(json.dumps(summary))
    low = {k: v for k, v in summary.get("held_out_augmented_accuracy", {}).items() if v < 0.99}
    if low:
        print(f"warning: classifier accuracy below 99 % on augmented demos: {low}", file=sys.stderr)
    return 0
