"""The ``mmfp`` command line: one small module per command group, each a thin layer over the package.

Contract of a command module ``mmfp/cli/<group>.py`` (listed in :data:`COMMAND_MODULES`): it defines
``add_parser(sub) -> None``, which adds its parser(s) to the argparse subparsers ``sub`` and sets
``set_defaults(handler=<function(args) -> int>)`` on each; common options come from
:func:`mmfp.cli.common.add_common`. A handler parses its arguments, calls one function, and prints.

Every user error is one line on stderr and exit code 2; nothing half-written is left behind. A SIGTERM (SIGINT) is
one line on stderr and exit code 143 (130), whatever the command was doing: :func:`main` installs a handler that
raises :class:`mmfp.pipeline.tracking.Terminated`, which closes the open MLflow run as KILLED on its way out (a
training keeps its resume file, so the same command continues it).
"""

from __future__ import annotations

import os
import signal
import sys
import threading

os.environ.setdefault("HF_HUB_OFFLINE", "1")
os.environ.setdefault("TRANSFORMERS_OFFLINE", "1")

from mmfp.cli import (classifier, data, evaluate, figures, methods, pipeline, report, repro, sample,  # noqa: E402
                      study, task, text, train)
from mmfp.cli.common import Parser  # noqa: E402
from mmfp.errors import MMFPError  # noqa: E402
from mmfp.pipeline.tracking import Terminated  # noqa: E402

EXIT_USER_ERROR = 2
EXIT_INTERRUPTED = 130  # 128 + SIGINT
EXIT_TERMINATED = 143  # 128 + SIGTERM
HANDLED_SIGNALS = (signal.SIGTERM, signal.SIGINT)

COMMAND_MODULES = (task, data, train, sample, evaluate, report, classifier, figures, study, pipeline, repro, methods,
                   text)


def build_parser() -> Parser:
    parser = Parser(prog="mmfp", description="Motion Manifold Flow Primitives")
    sub = parser.add_subparsers(dest="command", parser_class=Parser, required=True)
    for module in COMMAND_MODULES:
        module.add_parser(sub)
    return parser


def _install_signal_handlers() -> dict[int, object]:
    """Make SIGTERM and SIGINT raise :class:`Terminated` (once: a repeated signal while the run is being closed is
    ignored); the previous handlers, for :func:`_restore_signal_handlers`. Only the main thread can do this."""
    if threading.current_thread() is not threading.main_thread():
        return {}
    received: list[int] = []

    def handler(signum, frame):
        if received:
            return
        received.append(signum)
        raise Terminated(signum)

    previous = {}
    for signum in HANDLED_SIGNALS:
        previous[signum] = signal.getsignal(signum)
        signal.signal(signum, handler)
    return previous


def _restore_signal_handlers(previous: dict[int, object]) -> None:
    for signum, handler in previous.items():
        signal.signal(signum, handler if handler is not None else signal.SIG_DFL)


def interrupted_message(signal_name: str) -> str:
    verb = "interrupted" if signal_name == "SIGINT" else "terminated"
    return f"mmfp: {verb} ({signal_name}); the run is marked KILLED, rerun the same command to resume"


def main(argv: list[str] | None = None) -> int:
    server = os.environ.get("MMFP_FORKSERVER")
    if server:  # a pipeline stage under `mmfp repro`: a warm process forks and runs it (mmfp/cli/forkserver.py)
        from mmfp.cli.forkserver import run_remote

        code = run_remote(list(sys.argv[1:] if argv is None else argv), server)
        if code is not None:
            return code
    previous = _install_signal_handlers()
    try:
        try:
            args = build_parser().parse_args(argv)
            handler = getattr(args, "handler", None)
            if handler is None:
                raise MMFPError(f"unknown command {args.command!r}")
            return int(handler(args))
        except MMFPError as exc:
            print(f"mmfp: error: {exc}", file=sys.stderr)
            return EXIT_USER_ERROR
        except Terminated as exc:
            print(interrupted_message(exc.signal_name), file=sys.stderr)
            return exc.exit_code
        except KeyboardInterrupt:
            print(interrupted_message("SIGINT"), file=sys.stderr)
            return EXIT_INTERRUPTED
    except Terminated as exc:  # a signal while the first one's message was printed
        return exc.exit_code
    finally:
        _restore_signal_handlers(previous)


if __name__ == "__main__":
    sys.exit(main())
