"""``mmfp pipeline``: the DVC pipeline's own commands.

* ``mmfp pipeline resolve --out DIR``: write what every stage reads (composed config, input-file hashes, code
  fingerprint) as one JSON per stage instance (:mod:`mmfp.pipeline.resolve`); the first stage of ``dvc.yaml``.
* ``mmfp pipeline check``: validate the pipeline lists of params.yaml (tasks exist, methods are registered, model
  their task's configuration space and sit in the right list: ``needs_manifold`` -> ``latent_models``).
"""

from __future__ import annotations

import argparse
import importlib
import json
from pathlib import Path
from types import ModuleType

from mmfp.cli.common import Parser, add_common, load
from mmfp.config import REPO_ROOT


def add_parser(sub: argparse._SubParsersAction) -> None:
    """Add ``pipeline resolve`` and ``pipeline check`` to the ``mmfp`` subcommands."""
    pipe = sub.add_parser("pipeline", help="the DVC pipeline: resolve what each stage reads, check the pipeline lists")
    psub = pipe.add_subparsers(dest="pipeline_command", parser_class=Parser, required=True)
    res = psub.add_parser("resolve", help="write one JSON per stage: its composed config, inputs and code fingerprint")
    res.add_argument("--out", default="artifacts/resolved", help="output folder (default: artifacts/resolved)")
    add_common(res)
    res.set_defaults(handler=resolve)
    chk = psub.add_parser("check", help="validate pipeline.tasks, pipeline.models and pipeline.latent_models")
    add_common(chk)
    chk.set_defaults(handler=check)


def _module(entry: object) -> ModuleType:
    if isinstance(entry, ModuleType):
        return entry
    name = str(entry)
    try:
        return importlib.import_module(name)
    except ModuleNotFoundError:
        return importlib.import_module(f"mmfp.cli.{name}")


def command_modules() -> dict[str, str]:
    """``{command: module defining it}`` from ``mmfp.cli.COMMAND_MODULES`` (each module's ``add_parser``)."""
    cli = importlib.import_module("mmfp.cli")
    out: dict[str, str] = {}
    for entry in getattr(cli, "COMMAND_MODULES", ()):
        module = _module(entry)
        sub = argparse.ArgumentParser(add_help=False).add_subparsers()
        module.add_parser(sub)
        for name in sub.choices:
            out.setdefault(name, module.__name__)
    return out


def source_root(params: dict) -> Path:
    """Where the fingerprinted sources live: the params file's folder when it holds the packages (the repository
    or DVC's copy of it: the stage runs there even where ``mmfp`` is installed from elsewhere), else the
    installed repository."""
    from mmfp.config import params_root

    here = params_root(params)
    return here if (here / "mmfp").is_dir() else REPO_ROOT


def cli_code(root: Path = REPO_ROOT):
    """How the CLI enters the stages' code fingerprints: its command modules when ``mmfp/cli/`` is a package
    listing them, else the single module ``mmfp/cli.py`` as one file."""
    from mmfp.pipeline.resolve import CliCode

    modules = command_modules()
    if modules:
        return CliCode(modules)
    single = Path(root) / "mmfp" / "cli.py"
    return CliCode({}, (single,) if single.is_file() else ())


def resolve(args: argparse.Namespace) -> int:
    from mmfp.pipeline.resolve import write_resolved

    params = load(args)
    out = Path(args.out)
    root = source_root(params)
    written = write_resolved(params, out, cli_code(root), root)
    total = len(list(out.glob("*/*.json")))
    print(f"resolved {total} stage files under {out} ({len(written)} changed)")
    return 0


def check(args: argparse.Namespace) -> int:
    from mmfp.errors import MMFPError
    from mmfp.pipeline.resolve import check_pipeline, dvc_mismatches, pipeline_models, pipeline_tasks

    params = load(args)
    problems = check_pipeline(params) + dvc_mismatches(params)
    if problems:
        raise MMFPError("the pipeline lists in params.yaml are invalid:\n  " + "\n  ".join(problems))
    models = pipeline_models(params)
    print(json.dumps({"tasks": pipeline_tasks(params), "models": sum(not m.latent for m in models),
                      "latent_models": sum(m.latent for m in models), "seeds": params.get("seeds", [])}))
    return 0
