"""``mmfp evaluate``: score a trained method with the protocol (JSON)."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from mmfp.cli.common import add_common, check_out, load, sampling_set, threads


def add_parser(sub) -> None:
    ev = sub.add_parser("evaluate", help="score a trained method with the protocol (JSON)")
    ev.add_argument("--task", required=True)
    ev.add_argument("--method", required=True)
    ev.add_argument("--run", default=None)
    ev.add_argument("--checkpoint", default=None)
    ev.add_argument("--texts", default=None, help="JSON list of {text, <attribute>: <value>} to score instead")
    ev.add_argument("--out", default=None, help="write the JSON here (default: print)")
    ev.add_argument("--no-progress", action="store_true")
    ev.add_argument("--no-mlflow", action="store_true", help="do not log the result to MLflow")
    add_common(ev)
    ev.set_defaults(handler=cmd_evaluate)


def cmd_evaluate(args: argparse.Namespace) -> int:
    from mmfp import tasks
    from mmfp.pipeline.inference import evaluate_to_json, summary
    from mmfp.pipeline.runner import check_supported

    params = load(args)
    threads(params)
    task = tasks.check_task_name(args.task, params)
    check_supported(args.method, task, params)
    out = check_out(args.out, ".json", "--out", create_parent=True)
    blob = evaluate_to_json(params, task, args.method, args.run, Path(args.checkpoint) if args.checkpoint else None,
                            Path(args.texts) if args.texts else None, out, progress=not args.no_progress,
                            log_mlflow=not args.no_mlflow, sampling=sampling_set(args, params, task, args.method))
    if out is not None:
        print(f"wrote {out}")
    else:
        print(json.dumps(summary(blob), indent=1))
    return 0
