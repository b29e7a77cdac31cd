"""``mmfp methods``: the registered methods, the spaces they model (euclidean = R^n, SE3)."""

from __future__ import annotations

import argparse


def add_parser(sub) -> None:
    sub.add_parser("methods", help="list the registered methods, the spaces they model (euclidean = R^n, SE3)").set_defaults(
        handler=cmd_methods)


def cmd_methods(args: argparse.Namespace) -> int:
    from mmfp.methods.registry import get_method, method_names

    for name in method_names():
        cls = get_method(name)
        stage = "two-stage (on a motion manifold)" if cls.needs_manifold else "one-stage"
        print(f"{name:20s} {' and '.join(cls.spaces):18s} {stage}")
    return 0
