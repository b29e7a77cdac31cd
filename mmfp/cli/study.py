"""``mmfp study launch | worker | list | best | copy | plot``: Optuna studies (see :mod:`mmfp.tuning`)."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from mmfp.cli.common import Parser, add_common, load, threads


def add_parser(sub) -> None:
    st = sub.add_parser("study", help="Optuna studies: launch, list, best, plot")
    ssub = st.add_subparsers(dest="study_command", parser_class=Parser, required=True)
    for name in ("launch", "worker"):
        sp = ssub.add_parser(name, help="run trials, with --workers processes on this machine" if name == "launch" else
                             "run trials in this one process: start one per machine on a shared --storage URL")
        sp.add_argument("name")
        sp.add_argument("--n-trials", type=int, default=None,
                        help="COMPLETE + PRUNED trials to reach (failed ones do not count; default: the study's)")
        sp.add_argument("--timeout", type=float, default=None, help="seconds")
        sp.add_argument("--storage", default=None, help="default: params.yaml study.storage (journal:studies/optuna.journal); "
                        "any RDB URL (sqlite:///..., postgresql://...) or journal:FILE")
        sp.add_argument("--workers", type=int, default=1, help="worker processes on this machine")
        sp.add_argument("--parent-run", default=None, help=argparse.SUPPRESS)
        add_common(sp)
        sp.set_defaults(handler=cmd_run)
    sl = ssub.add_parser("list", help="studies in a storage")
    sl.add_argument("--storage", default=None)
    add_common(sl)
    sl.set_defaults(handler=cmd_list)
    sb = ssub.add_parser("best", help="print the best trial; write its params to studies/best/NAME.yaml")
    sb.add_argument("name")
    sb.add_argument("--storage", default=None)
    sb.add_argument("--apply", action="store_true",
                    help="also copy it to configs/tuned/NAME.yaml, a layer over params.yaml (which is not edited)")
    add_common(sb)
    sb.set_defaults(handler=cmd_best)
    sc = ssub.add_parser("copy", help="copy a study, trials and all, to another storage (e.g. sqlite -> the journal in git)")
    sc.add_argument("name")
    sc.add_argument("--storage", default=None, help="where it is now (default: params.yaml study.storage)")
    sc.add_argument("--to", required=True, help="where it goes: journal:FILE or an RDB URL; must not hold the study yet")
    add_common(sc)
    sc.set_defaults(handler=cmd_copy)
    spl = ssub.add_parser("plot", help="history, importances, parallel coordinates under reports/studies/NAME/")
    spl.add_argument("name")
    spl.add_argument("--storage", default=None)
    spl.add_argument("--out", default="reports/studies")
    add_common(spl)
    spl.set_defaults(handler=cmd_plot)


def cmd_run(args: argparse.Namespace) -> int:
    """launch / worker: trials apply --set after the study's budget, so params are composed without it."""
    from mmfp.tuning.definitions import get_study
    from mmfp.tuning.orchestration import run_study, state_counts
    from mmfp.tuning.storage import resolve_storage

    params = load(args, with_overrides=False)
    storage = resolve_storage(params, args.storage)
    defn = get_study(args.name)
    threads(params)
    study = run_study(defn, params, storage, n_trials=args.n_trials, timeout=args.timeout, workers=args.workers,
                      overrides=args.overrides, params_file=args.params, parent_run_id=args.parent_run,
                      as_worker=args.study_command == "worker")
    print(json.dumps(state_counts(study)))
    return 0


def cmd_list(args: argparse.Namespace) -> int:
    from mmfp.tuning.definitions import study_names
    from mmfp.tuning.storage import resolve_storage, study_summaries

    storage = resolve_storage(load(args), args.storage)
    for name, n_trials, best in study_summaries(storage):
        print(f"{name:24s} trials={n_trials:4d} best={best}")
    if not study_names():
        print("no study definitions")
    return 0


def cmd_best(args: argparse.Namespace) -> int:
    from mmfp.tuning.definitions import get_study
    from mmfp.tuning.orchestration import apply_best, write_best
    from mmfp.tuning.storage import resolve_storage

    params = load(args)
    storage = resolve_storage(params, args.storage)
    defn = get_study(args.name)
    best, out = write_best(defn, storage, params.root)
    print(json.dumps({"trial": best.number, "values": best.values, "params": best.params}, indent=1))
    print(f"wrote {out}")
    if args.apply:
        tuned = apply_best(defn.name, params.root)
        print(f"applied: wrote {tuned}, a layer over params.yaml (the pipeline reruns the affected stages)")
    return 0


def cmd_copy(args: argparse.Namespace) -> int:
    from mmfp.tuning.definitions import get_study
    from mmfp.tuning.storage import copy_study, resolve_storage

    storage = resolve_storage(load(args), args.storage)
    defn = get_study(args.name)
    n = copy_study(defn.name, storage, args.to)
    print(f"copied study {defn.name} ({n} trials) to {args.to}")
    return 0


def cmd_plot(args: argparse.Namespace) -> int:
    from mmfp.tuning.definitions import get_study
    from mmfp.tuning.orchestration import plot
    from mmfp.tuning.storage import resolve_storage

    storage = resolve_storage(load(args), args.storage)
    for p in plot(get_study(args.name), storage, Path(args.out)):
        print(f"wrote {p}")
    return 0
