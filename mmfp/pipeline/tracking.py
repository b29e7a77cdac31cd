"""MLflow bookkeeping: one experiment per task, one run per (method, seed, stage), with tags
``task, method, seed, stage, git_commit, params_hash, dvc_stage``.

Default store: ``sqlite:///<repo>/mlflow.db`` (what ``mlflow ui`` run from the repo root finds); the
artifact root of each experiment is fixed at creation to ``<repo>/mlartifacts/<task>``: a relative
``mlflow.artifact_root`` resolves beside a local sqlite store (so a process run from another folder, e.g. a git
worktree pointed at the repo's store through ``$MLFLOW_TRACKING_URI``, still puts its artifacts beside the
store), else against the params folder.
"""

from __future__ import annotations

import os
import subprocess
from contextlib import contextmanager
from pathlib import Path
from typing import Any, Iterator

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
        uri = "sqlite:///" + str((Path(params.get("_params_dir", ".")) / rel).resolve())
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
    return (Path(params.get("_params_dir", ".")) / root).resolve()


def setup(params: dict[str, Any]):
    """Point MLflow at the configured store and return the module."""
    import logging

    import mlflow

    logging.getLogger("mlflow").setLevel(logging.WARNING)
    logging.getLogger("alembic").setLevel(logging.WARNING)
    mlflow.set_tracking_uri(tracking_uri(params))
    return mlflow


def experiment_id(params: dict[str, Any], task: str) -> str:
    mlflow = setup(params)
    name = f"{params.get('mlflow', {}).get('experiment_prefix', 'mmfp')}-{task}"
    exp = mlflow.get_experiment_by_name(name)
    if exp is not None:
        return exp.experiment_id
    location = (artifact_root(params) / task).as_uri()
    try:
        return mlflow.create_experiment(name, artifact_location=location)
    except Exception:  # created concurrently by another process
        exp = mlflow.get_experiment_by_name(name)
        if exp is None:
            raise
        return exp.experiment_id


def git_commit(cwd: str | Path | None = None) -> str:
    try:
        out = subprocess.run(["git", "rev-parse", "HEAD"], capture_output=True, text=True, cwd=cwd, timeout=5)
        commit = out.stdout.strip() or "unknown"
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"], capture_output=True,
                               text=True, cwd=cwd, timeout=5).stdout.strip()
        return commit + ("-dirty" if dirty else "")
    except (OSError, subprocess.TimeoutExpired):
        return "unknown"


@contextmanager
def run(params: dict[str, Any], task: str, method: str, seed: int, stage: str, params_hash: str,
        extra_tags: dict[str, str] | None = None, parent_run_id: str | None = None) -> Iterator[Any]:
    """Open a tagged MLflow run; on an exception the run is marked FAILED."""
    mlflow = setup(params)
    exp = experiment_id(params, task)
    tags = {
        "task": task,
        "method": method,
        "seed": str(seed),
        "stage": stage,
        "git_commit": git_commit(params.get("_params_dir")),
        "params_hash": params_hash,
        "dvc_stage": os.environ.get("DVC_STAGE", ""),
        **(extra_tags or {}),
    }
    if parent_run_id:
        tags["mlflow.parentRunId"] = parent_run_id
    active = mlflow.start_run(experiment_id=exp, run_name=f"{method}-{stage}-seed{seed}", tags=tags)
    try:
        yield active
    except BaseException:
        mlflow.end_run(status="FAILED")
        raise
    else:
        mlflow.end_run(status="FINISHED")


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
