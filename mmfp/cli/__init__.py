"""The ``mmfp`` command line: one small module per command group, each a thin layer over the package.

Contract of a command module ``mmfp/cli/<group>.py`` (listed in :data:`COMMAND_MODULES`): it defines
``add_parser(sub) -> None``, which adds its parser(s) to the argparse subparsers ``sub`` and sets
``set_defaults(handler=<function(args) -> int>)`` on each; common options come from
:func:`mmfp.cli.common.add_common`. A handler parses its arguments, calls one function, and prints.

Every user error is one line on stderr and exit code 2; nothing half-written is left behind.
"""

from __future__ import annotations

import os
import sys

os.environ.setdefault("HF_HUB_OFFLINE", "1")
os.environ.setdefault("TRANSFORMERS_OFFLINE", "1")

from mmfp.cli import (classifier, data, evaluate, figures, methods, pipeline, profile, report, sample,  # noqa: E402
                      study, task, train)
from mmfp.cli.common import Parser  # noqa: E402
from mmfp.errors import MMFPError  # noqa: E402

EXIT_USER_ERROR = 2
EXIT_INTERRUPTED = 130

COMMAND_MODULES = (task, data, train, sample, evaluate, report, classifier, figures, study, pipeline, profile, methods)


def build_parser() -> Parser:
    parser = Parser(prog="mmfp", description="Motion Manifold Flow Primitives")
    sub = parser.add_subparsers(dest="command", parser_class=Parser, required=True)
    for module in COMMAND_MODULES:
        module.add_parser(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    try:
        args = build_parser().parse_args(argv)
        handler = getattr(args, "handler", None)
        if handler is None:
            raise MMFPError(f"unknown command {args.command!r}")
        return int(handler(args))
    except MMFPError as exc:
        print(f"mmfp: error: {exc}", file=sys.stderr)
        return EXIT_USER_ERROR
    except KeyboardInterrupt:
        print("mmfp: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED


if __name__ == "__main__":
    sys.exit(main())
