"""``mmfp quick-profile``: the ``-S`` flags of a minutes-long ``dvc exp run`` (profile ``quick``)."""

from __future__ import annotations

import argparse

QUICK = "quick"


def add_parser(sub) -> None:
    sub.add_parser("quick-profile", help="print `-S key=value` flags for a minutes-long `dvc exp run`").set_defaults(
        handler=cmd_quick_profile)


def cmd_quick_profile(args: argparse.Namespace) -> int:
    """``-S profile=quick``, and the profile's ``seeds`` too: dvc.yaml's matrices read ``seeds`` from
    params.yaml itself (``vars``), which does not see the layers."""
    from mmfp.config import load_params, profile_flags

    print(" ".join(f"-S {flag}" for flag in profile_flags(load_params(), QUICK)))
    return 0
