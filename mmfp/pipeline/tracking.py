"""MLflow bookkeeping: one experiment per task, one run per (method, seed, stage), with tags
``task, method, seed, stage, git_commit, params_hash, dvc_stage``.

Runs also carry MLflow's own tags, so that ``mlflow ui`` fills its source and version columns:
``mlflow.runName`` (a name saying what the run is, e.g. ``mmfp · pouring · seed 0 · latent flow``),
``mlflow.source.name`` (the entry point, e.g. ``mmfp train``), ``mlflow.source.type`` (``LOCAL``),
``mlflow.source.git.commit``, ``mlflow.user`` and, for nested runs, ``mlflow.parentRunId``. Experiments
(``<experiment_prefix>-<task>``) carry ``mlflow.experimentKind: custom_model_development``, without which
MLflow 3's UI opens them in its GenAI view; it is set on creation and added to an experiment found without it.

Default store: ``sqlite:///<repo>/mlflow.db`` (what ``mlflow ui`` run from the repo root finds); the
artifact root of each experiment is fixed at creation to ``<repo>/mlartifacts/<task>``: a relative
``mlflow.artifact_root`` resolves beside a local sqlite store (so a process run from another folder, e.g. a git
worktree pointed at the repo's store through ``$MLFLOW_TRACKING_URI``, still puts its artifacts beside the
store), else against the params folder.
"""

from __future__ import annotations

import os
import subprocess
import sys
from contextlib import contextmanager
from pathlib import Path
from typing import Any, Iterator, Mapping, Sequence

from mmfp.config import params_root
from mmfp.errors import MMFPError


def tracking_uri(params: dict[str, Any]) -> str:
    """``mlflow.tracking_uri`` from params (relative sqlite paths resolve against the params folder);
    ``$MLFLOW_TRACKING_URI`` wins when set."""
    env = os.environ.get("MLFLOW_TRACKING_URI")
    if env:
        return env
    uri = params.get("mlflow", {}).get("tracking_uri", "sqlite:///mlflow.db")
    if uri.startswith("sqlite:///") and not uri.startswith("sqlite:////"):
        rel = uri[len("sqlite:///") :]
        uri = "sqlite:///" + str((params_root(params) / rel).resolve())
    return uri


def artifact_root(params: dict[str, Any]) -> Path:
    """Folder holding the experiments' artifact roots. A relative ``mlflow.artifact_root`` sits beside the
    sqlite file when the store is one (``sqlite:////abs/mlflow.db`` -> ``/abs/mlartifacts``), else in the params
    folder."""
    root = Path(params.get("mlflow", {}).get("artifact_root", "mlartifacts"))
    if root.is_absolute():
        return root
    uri = tracking_uri(params)
    if uri.startswith("sqlite:///"):
        return (Path(uri[len("sqlite:///") :]).parent / root).resolve()
    return (params_root(params) / root).resolve()


def setup(params: dict[str, Any]):
    """Point MLflow at the configured store and return the module."""
    import logging

    import mlflow

    logging.getLogger("mlflow").setLevel(logging.WARNING)
    logging.getLogger("alembic").setLevel(logging.WARNING)
    mlflow.set_tracking_uri(tracking_uri(params))
    return mlflow


EXPERIMENT_KIND_TAG = "mlflow.experimentKind"
EXPERIMENT_KIND = "custom_model_development"  # MLflow 3's UI: the classic runs view, not the GenAI one


def experiment_name(params: Mapping[str, Any], task: str) -> str:
    """``<mlflow.experiment_prefix>-<task>`` (default ``mmfp-<task>``)."""
    return f"{params.get('mlflow', {}).get('experiment_prefix', 'mmfp')}-{task}"


def experiment_id(params: dict[str, Any], task: str) -> str:
    """The task's experiment, created (with its artifact root and kind tag) when missing; an existing one
    without the kind tag gets it."""
    mlflow = setup(params)
    name = experiment_name(params, task)
    exp = mlflow.get_experiment_by_name(name)
    if exp is None:
        location = (artifact_root(params) / task).as_uri()
        try:
            return mlflow.create_experiment(name, artifact_location=location, tags={EXPERIMENT_KIND_TAG: EXPERIMENT_KIND})
        except Exception:  # created concurrently by another process
            exp = mlflow.get_experiment_by_name(name)
            if exp is None:
                raise
    if exp.tags.get(EXPERIMENT_KIND_TAG) != EXPERIMENT_KIND:
        mlflow.MlflowClient().set_experiment_tag(exp.experiment_id, EXPERIMENT_KIND_TAG, EXPERIMENT_KIND)
    return exp.experiment_id


def runs_url_fragment(experiment: str) -> str:
    """The ``mlflow ui`` address of an experiment's runs table, after the server's root:
    ``#/experiments/<id>/runs`` (e.g. ``http://127.0.0.1:5000/#/experiments/1/runs``)."""
    return f"#/experiments/{experiment}/runs"


def runs_page(params: dict[str, Any], task: str) -> str:
    """:func:`runs_url_fragment` of the task's experiment (created when missing)."""
    return runs_url_fragment(experiment_id(params, task))


def git_commit(cwd: str | Path | None = None) -> str:
    try:
        out = subprocess.run(["git", "rev-parse", "HEAD"], capture_output=True, text=True, cwd=cwd, timeout=5)
        commit = out.stdout.strip() or "unknown"
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"], capture_output=True,
                               text=True, cwd=cwd, timeout=5).stdout.strip()
        return commit + ("-dirty" if dirty else "")
    except (OSError, subprocess.TimeoutExpired):
        return "unknown"


def entry_point(argv: Sequence[str] | None = None) -> str | None:
    """The ``mmfp`` command this process runs, e.g. ``mmfp train`` or ``mmfp study launch`` (at most two
    command words, no options or values); ``None`` when the process is not the ``mmfp`` CLI (a test, a notebook)."""
    argv = list(sys.argv if argv is None else argv)
    if not argv or not argv[0]:
        return None
    prog = Path(argv[0])
    cli_files = ("mmfp/cli.py", "mmfp/cli/__main__.py", "mmfp/cli/__init__.py")
    if prog.name not in ("mmfp", "mmfp.exe") and not prog.as_posix().endswith(cli_files):
        return None
    words: list[str] = []
    for arg in argv[1:]:
        if arg.startswith("-") or len(words) == 2:
            break
        words.append(arg)
    return " ".join(["mmfp", *words])


def run_name(task: str, method: str, seed: int | str, stage: str, extra_tags: Mapping[str, str] | None = None,
             detail: str | None = None) -> str:
    """What a run is, in words: ``mmfp · pouring · seed 0 · latent flow``, ``manifold · waving · seed 1``,
    ``evaluate · ddpm · toy2d · seed 2``, ``study mmfp-pouring · trial 12``, ``study mmfp-pouring``."""
    extra = dict(extra_tags or {})
    if stage == "study-trial":
        name = f"study {extra.get('study', '?')} · trial {extra.get('trial', '?')}"
    elif stage == "study":
        name = f"study {extra.get('study', '?')}"
    elif stage == "model":
        name = f"{method} · {task} · seed {seed}"
    elif stage == "manifold":
        name = f"manifold · {task} · seed {seed}"
    else:
        name = f"{stage} · {method} · {task} · seed {seed}"
    return f"{name} · {detail}" if detail else name


def _mlflow_context_tags() -> dict[str, str]:
    """MLflow's own run-context tags (user, source name and type, git) as ``mlflow.start_run`` would set them."""
    try:
        from mlflow.tracking.context.registry import resolve_tags

        return {k: str(v) for k, v in resolve_tags().items()}
    except Exception:  # an internal API: fall back to the essentials
        import getpass

        try:
            user = getpass.getuser()
        except Exception:
            user = "unknown"
        return {"mlflow.user": user, "mlflow.source.name": sys.argv[0] if sys.argv else "<console>",
                "mlflow.source.type": "LOCAL"}


def run_tags(params: dict[str, Any], task: str, method: str, seed: int | str, stage: str, params_hash: str,
             name: str, extra_tags: Mapping[str, str] | None = None, parent_run_id: str | None = None) -> dict[str, str]:
    """Every tag of a run: ours (``task, method, seed, stage, git_commit, params_hash, dvc_stage`` and
    ``extra_tags``) and MLflow's (``mlflow.runName``, ``mlflow.source.*``, ``mlflow.user``, ``mlflow.parentRunId``).

    ``mlflow.source.git.commit`` is the commit of the params folder's repository (MLflow itself would look at the
    repository of the running script, which need not be the project: e.g. a DVC experiment's copy)."""
    commit = git_commit(str(params_root(params)))
    tags = _mlflow_context_tags()
    clean = commit.removesuffix("-dirty")
    if clean != "unknown":
        if tags.get("mlflow.source.git.commit") != clean:  # MLflow's git tags describe another checkout
            tags.pop("mlflow.source.git.branch", None)
            tags.pop("mlflow.source.git.repoURL", None)
        tags["mlflow.source.git.commit"] = clean
    source = entry_point()
    if source:
        tags["mlflow.source.name"] = source
    tags.setdefault("mlflow.source.type", "LOCAL")
    tags["mlflow.runName"] = name
    tags.update({
        "task": task,
        "method": method,
        "seed": str(seed),
        "stage": stage,
        "git_commit": commit,
        "params_hash": params_hash,
        "dvc_stage": os.environ.get("DVC_STAGE", ""),
        **{k: str(v) for k, v in (extra_tags or {}).items()},
    })
    if parent_run_id:
        tags["mlflow.parentRunId"] = parent_run_id
    return tags


@contextmanager
def run(params: dict[str, Any], task: str, method: str, seed: int, stage: str, params_hash: str,
        extra_tags: dict[str, str] | None = None, parent_run_id: str | None = None,
        detail: str | None = None) -> Iterator[Any]:
    """Open a tagged MLflow run named by :func:`run_name` (``detail`` appended, e.g. ``latent flow``);
    on an exception the run is marked FAILED."""
    mlflow = setup(params)
    exp = experiment_id(params, task)
    name = run_name(task, method, seed, stage, extra_tags, detail)
    tags = run_tags(params, task, method, seed, stage, params_hash, name, extra_tags, parent_run_id)
    active = mlflow.start_run(experiment_id=exp, run_name=name, tags=tags)
    try:
        yield active
    except BaseException:
        mlflow.end_run(status="FAILED")
        raise
    else:
        mlflow.end_run(status="FINISHED")


def create_run(params: dict[str, Any], task: str, method: str, seed: int | str, stage: str, params_hash: str = "",
               extra_tags: dict[str, str] | None = None, parent_run_id: str | None = None) -> str:
    """Create a tagged run without making it this process's active run (e.g. a study's parent run, which
    worker processes nest their trials under); returns its id."""
    mlflow = setup(params)
    exp = experiment_id(params, task)
    name = run_name(task, method, seed, stage, extra_tags)
    tags = run_tags(params, task, method, seed, stage, params_hash, name, extra_tags, parent_run_id)
    return mlflow.MlflowClient().create_run(exp, run_name=name, tags=tags).info.run_id


def find_runs(params: dict[str, Any], task: str, filters: dict[str, str]) -> list[Any]:
    """Finished runs of a task whose tags equal ``filters``, newest first."""
    mlflow = setup(params)
    exp = experiment_id(params, task)
    query = " and ".join([f"tags.{k} = '{v}'" for k, v in filters.items()] + ["attributes.status = 'FINISHED'"])
    return mlflow.search_runs([exp], filter_string=query, order_by=["attributes.start_time DESC"], output_format="list")


def get_run(params: dict[str, Any], run_id: str) -> Any:
    mlflow = setup(params)
    try:
        return mlflow.get_run(run_id)
    except Exception:
        raise MMFPError(f"run {run_id!r} not found in {tracking_uri(params)}; list runs with `mlflow ui`") from None


def download_checkpoint(params: dict[str, Any], run_id: str) -> Path:
    """Local path of the checkpoint logged by a run (``model/model.pt``)."""
    mlflow = setup(params)
    try:
        return Path(mlflow.artifacts.download_artifacts(run_id=run_id, artifact_path="model/model.pt"))
    except Exception:
        raise MMFPError(f"run {run_id} has no model/model.pt artifact; was it a training run?") from None


def find_runs_any_status(params: dict[str, Any], task: str, filters: dict[str, str]) -> list[Any]:
    """Runs of a task whose tags equal ``filters`` (any status), newest first."""
    mlflow = setup(params)
    exp = experiment_id(params, task)
    query = " and ".join(f"tags.{k} = '{v}'" for k, v in filters.items())
    return mlflow.search_runs([exp], filter_string=query, order_by=["attributes.start_time DESC"], output_format="list")
