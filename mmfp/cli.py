"""The ``mmfp`` command line: data, train, sample, evaluate (more stages plug in here).

Every user error is one line on stderr and exit code 2; nothing half-written is left behind.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path

os.environ.setdefault("HF_HUB_OFFLINE", "1")
os.environ.setdefault("TRANSFORMERS_OFFLINE", "1")

from mmfp.errors import MMFPError  # noqa: E402

EXIT_USER_ERROR = 2


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> None:  # one line, exit 2
        raise MMFPError(f"{self.prog}: {message} (see --help)")


def _add_common(p: argparse.ArgumentParser) -> None:
    p.add_argument("--params", default=None, help="params file (default: ./params.yaml)")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                   help="override a params value, e.g. --set tasks.toy2d.seed=3 (repeatable)")


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="mmfp", description="Motion Manifold Flow Primitives")
    sub = parser.add_subparsers(dest="command", parser_class=_Parser, required=True)

    data = sub.add_parser("data", help="build, plot and import demonstration data")
    dsub = data.add_subparsers(dest="data_command", parser_class=_Parser, required=True)
    plot = dsub.add_parser("plot", help="draw a task's demonstrations")
    plot.add_argument("--task", required=True)
    plot.add_argument("--out", required=True, help="PNG file")
    _add_common(plot)
    build = dsub.add_parser("build", help="write a task's demonstrations, texts and figure to a folder")
    build.add_argument("--task", required=True)
    build.add_argument("--out", required=True, help="output folder")
    _add_common(build)
    imp = dsub.add_parser("import-pouring", help="convert the upstream pouring pickles (NumPy arrays only)")
    imp.add_argument("raw_dir")
    imp.add_argument("out_dir")
    _add_common(imp)
    return parser


def _cmd_data(args: argparse.Namespace) -> int:
    from mmfp.config import load_params

    params = load_params(args.params, args.overrides)
    if args.data_command == "import-pouring":
        from mmfp.tasks.pouring import import_pouring

        raw = Path(args.raw_dir)
        if not raw.is_dir():
            raise MMFPError(f"RAW_DIR {raw} is not a folder; give the folder holding the upstream *.pkl files")
        cfg = params["tasks"]["pouring"]
        out = import_pouring(raw, Path(args.out_dir), int(cfg["T"]), float(cfg["rotation_tolerance"]))
        print(f"wrote {out / 'pouring.npz'} and {out / 'texts.json'}")
        return 0

    from mmfp import tasks
    from mmfp.plots import plot_demonstrations

    data = tasks.load(tasks.check_task_name(args.task), params)
    if args.data_command == "plot":
        out = Path(args.out)
        if out.suffix.lower() != ".png":
            raise MMFPError(f"--out {out}: give a .png file name")
        plot_demonstrations(data, out)
        print(f"wrote {out}")
        return 0
    from mmfp.datasets import write_task_folder

    out_dir = write_task_folder(data, Path(args.out))
    print(f"wrote {out_dir}")
    return 0


def main(argv: list[str] | None = None) -> int:
    try:
        args = build_parser().parse_args(argv)
        if args.command == "data":
            return _cmd_data(args)
        raise MMFPError(f"unknown command {args.command!r}")
    except MMFPError as exc:
        print(f"mmfp: error: {exc}", file=sys.stderr)
        return EXIT_USER_ERROR
    except KeyboardInterrupt:
        print("mmfp: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
