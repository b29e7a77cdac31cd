"""``mmfp figures``: the comparison figure of every trained method, and MMFP's latent pictures."""

from __future__ import annotations

import argparse
from pathlib import Path

from mmfp.cli.common import add_common, load, threads


def add_parser(sub) -> None:
    fig = sub.add_parser("figures", help="comparison figure of every trained method, and MMFP's latent pictures")
    fig.add_argument("--task", required=True)
    fig.add_argument("--models", required=True, help="folder of <method>/seed<S>.pt checkpoints")
    fig.add_argument("--seed", type=int, default=0, help="which seed's checkpoints to draw")
    fig.add_argument("--out", required=True, help="output folder")
    add_common(fig)
    fig.set_defaults(handler=cmd_figures)


def cmd_figures(args: argparse.Namespace) -> int:
    from mmfp.reporting.build import build_figures

    params = load(args)
    threads(params)
    for p in build_figures(params, args.task, Path(args.models), Path(args.out), args.seed):
        print(f"wrote {p}")
    return 0
