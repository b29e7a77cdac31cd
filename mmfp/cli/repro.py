"""``mmfp repro`` and ``mmfp quick-check``: the DVC pipeline on every core (or a Dask cluster), and its quick profile
in a workspace of its own (:mod:`mmfp.pipeline.parallel`, :mod:`mmfp.pipeline.quick`)."""

from __future__ import annotations

import argparse
import os
from pathlib import Path

from mmfp.cli.common import add_common, load
from mmfp.errors import MMFPError


def cores() -> int:
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not Linux
        return os.cpu_count() or 1


def add_parser(sub) -> None:
    rep = sub.add_parser("repro", help="dvc repro on every core (or a Dask cluster); the same outputs and dvc.lock")
    rep.add_argument("targets", nargs="*", help="stages to bring up to date, with what they need (default: all)")
    rep.add_argument("--jobs", "-j", type=int, default=None, help="stages at once on this machine (default: its cores)")
    rep.add_argument("--scheduler", default=None, metavar="ADDRESS",
                     help="a Dask scheduler, e.g. tcp://10.0.0.5:8786: its workers run the stages (they must see "
                          "this workspace at the same path)")
    rep.add_argument("--keep-workspaces", action="store_true", help="keep the workers' workspaces under .dvc/tmp")
    rep.add_argument("--fresh-processes", action="store_true",
                     help="start every stage command as a new process (default: fork it from a warm one per worker)")
    rep.add_argument("--no-progress", action="store_true", help="no line per finished stage")
    add_common(rep)
    rep.set_defaults(handler=cmd_repro)
    qc = sub.add_parser("quick-check", help="the whole pipeline on tiny budgets, in its own workspace (minutes)")
    qc.add_argument("--jobs", "-j", type=int, default=None, help="stages at once (default: the machine's cores)")
    qc.add_argument("--workspace", default=None, help="its workspace (default: .cache/quick-check in the repository)")
    qc.add_argument("--no-progress", action="store_true")
    add_common(qc)
    qc.set_defaults(handler=cmd_quick_check)


def _jobs(value: int | None) -> int:
    if value is None:
        return cores()
    if value < 1:
        raise MMFPError(f"--jobs {value}: give at least 1")
    return value


def _summary(result, root: Path) -> None:
    cpu = sum(r.cpu_s for r in result.stages)
    print(f"ran {len(result.stages)} stage(s) on {result.workers} worker(s) in {result.wall_s:.0f} s wall "
          f"({cpu:.0f} s CPU); record: {root / 'artifacts' / 'pipeline' / 'stages.json'}")


def cmd_repro(args: argparse.Namespace) -> int:
    from mmfp.pipeline import parallel

    jobs = _jobs(args.jobs)
    params = load(args)
    root = Path(params.root)
    result = parallel.repro(root, params, jobs, args.scheduler, args.targets, args.keep_workspaces,
                            progress=not args.no_progress, forkserver=not args.fresh_processes)
    if result.failed:
        raise MMFPError(f"{len(result.failed)} stage(s) failed, first {result.failed[0]} (its log is named above); "
                        "fix it and run again: finished stages are restored, not rerun")
    _summary(result, root)
    return 0


def cmd_quick_check(args: argparse.Namespace) -> int:
    from mmfp.pipeline import quick

    params = load(args)
    root = Path(params.root)
    workspace = Path(args.workspace) if args.workspace else root / quick.DEFAULT_WORKSPACE
    result = quick.quick_check(root, params, workspace, _jobs(args.jobs), progress=not args.no_progress)
    if result.failed:
        raise MMFPError(f"quick check: {len(result.failed)} stage(s) failed, first {result.failed[0]} (log above)")
    _summary(result, workspace.resolve())
    print(f"quick-check tables (smoke test, not results): {workspace / 'reports' / 'tables'}")
    return 0
