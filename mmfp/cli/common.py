"""What every command module shares: the one-line-error parser, ``--params``/``--set``, loading params,
threads, and checks of output file names."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from mmfp.errors import MMFPError


class Parser(argparse.ArgumentParser):
    """An argparse parser whose errors are one line (an :class:`MMFPError`, exit code 2)."""

    def error(self, message: str) -> None:  # type: ignore[override]
        raise MMFPError(f"{self.prog}: {message} (see --help)")


def add_common(p: argparse.ArgumentParser) -> None:
    """``--params FILE`` and repeatable ``--set KEY=VALUE`` (the last layer over params.yaml)."""
    p.add_argument("--params", default=None, help="params file (default: ./params.yaml)")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                   help="override a params value, e.g. --set tasks.toy2d.seed=3 or --set 'methods.*.*.steps=300' "
                        "(repeatable; --set profile=NAME picks configs/profiles/NAME.yaml)")


def load(args: argparse.Namespace, with_overrides: bool = True) -> Any:
    """The composed params of ``--params`` with ``--set`` (unless ``with_overrides`` is false)."""
    from mmfp.config import load_params

    return load_params(args.params, args.overrides if with_overrides else None)


def sampling_set(args: argparse.Namespace, params: Any, task: str, method: str) -> dict[str, Any]:
    """The settings of ``method`` on ``task`` that the command's ``--set methods....`` overrides change (to set
    on a trained model: :func:`mmfp.pipeline.runner.apply_sampling_changes`); empty without such overrides."""
    method_sets = [o for o in args.overrides if o.split("=", 1)[0].strip().startswith("methods.")]
    if not method_sets:
        return {}
    from mmfp.config import load_params
    from mmfp.pipeline.runner import sampling_changes

    without = load_params(args.params, [o for o in args.overrides if o not in method_sets])
    return sampling_changes(params, without, method, task)


def threads(params: Any) -> None:
    """``torch.set_num_threads(params.threads)``: explicit in every process."""
    import torch

    torch.set_num_threads(int(params.get("threads", 1)))


def check_out(path: str | None, suffix: str, flag: str, create_parent: bool = False) -> Path | None:
    """``path`` as an output file with ``suffix``; its folder must exist (or is created)."""
    if path is None:
        return None
    p = Path(path)
    if p.suffix.lower() != suffix:
        raise MMFPError(f"{flag} {p}: give a {suffix} file name")
    if create_parent:
        p.parent.mkdir(parents=True, exist_ok=True)
    elif not p.parent.exists():
        raise MMFPError(f"{flag} {p}: folder {p.parent} does not exist")
    return p
