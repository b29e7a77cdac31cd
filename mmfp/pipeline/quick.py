"""``mmfp quick-check``: the whole pipeline on the ``quick`` profile, in a workspace of its own.

The workspace (default ``.cache/quick-check``, ignored by git and DVC) is a copy of the current one with
``profile: quick`` and the profile's seeds written into its ``params.yaml``, its own DVC cache and its own MLflow
store. Nothing of the main workspace is written: not its metrics, tables, ``dvc.lock``, DVC cache or MLflow runs.
Run again, it refreshes the copy and DVC reruns only what changed.
"""

from __future__ import annotations

import os
import shutil
import subprocess
from pathlib import Path
from typing import Any

import yaml

from mmfp.errors import MMFPError
from mmfp.pipeline import parallel

QUICK_PROFILE = "quick"
DEFAULT_WORKSPACE = Path(".cache") / "quick-check"
KEPT = (".dvc/cache", ".dvc/tmp", "mlflow.db", "mlartifacts", ".cache")  # survive a refresh: DVC reruns only what changed
REBUILT = ("metrics", "reports/tables", "reports/figures")  # copied results removed: the quick run writes its own


def quick_params(raw: dict[str, Any], flags: list[str]) -> dict[str, Any]:
    """``raw`` (params.yaml as read) with the quick profile's ``key=value`` flags (``profile=quick``, ``seeds``)."""
    from mmfp.config import apply_overrides

    import copy

    out = copy.deepcopy(raw)
    apply_overrides(out, flags, "mmfp quick-check")
    return out


def prepare(root: Path, params: Any, workspace: Path) -> Path:
    """Refresh ``workspace`` from ``root`` (what git sees), keep its DVC cache and MLflow store, write the quick
    params and point its DVC cache at its own folder."""
    from mmfp.config import profile_flags

    root, workspace = root.resolve(), workspace.resolve()
    if workspace == root or root in workspace.parents and not _ignored(root, workspace):
        raise MMFPError(f"quick-check workspace {workspace} must be outside the repository or in a folder git "
                        "ignores (default .cache/quick-check)")
    keep = workspace.parent / (workspace.name + ".keep")
    if keep.exists():
        shutil.rmtree(keep)
    if workspace.exists():
        keep.mkdir(parents=True)
        for rel in KEPT:
            if (workspace / rel).exists():
                (keep / rel).parent.mkdir(parents=True, exist_ok=True)
                shutil.move(str(workspace / rel), str(keep / rel))
        shutil.rmtree(workspace)
    parallel.copy_workspace(root, workspace)
    for rel in REBUILT:  # the workspace's committed results: the quick tables must hold the quick run's seeds only
        shutil.rmtree(workspace / rel, ignore_errors=True)
    if keep.exists():
        for rel in KEPT:
            if (keep / rel).exists():
                (workspace / rel).parent.mkdir(parents=True, exist_ok=True)
                shutil.move(str(keep / rel), str(workspace / rel))
        shutil.rmtree(keep)
    raw = yaml.safe_load((root / "params.yaml").read_text(encoding="utf-8"))
    text = yaml.safe_dump(quick_params(raw, profile_flags(params, QUICK_PROFILE)), sort_keys=False)
    (workspace / "params.yaml").write_text("# written by mmfp quick-check: the quick profile\n" + text)
    subprocess.run(["dvc", "config", "--local", "cache.dir", str(workspace / ".dvc" / "cache")], cwd=workspace,
                   check=True, capture_output=True)
    return workspace


def _ignored(root: Path, path: Path) -> bool:
    out = subprocess.run(["git", "check-ignore", "-q", str(path)], cwd=root)
    return out.returncode == 0


def quick_check(root: Path, params: Any, workspace: Path, jobs: int, progress: bool = True) -> parallel.ReproResult:
    """Prepare the quick workspace and run ``mmfp repro`` in it, with its own MLflow store."""
    from mmfp.config import load_params

    ws = prepare(root, params, workspace)
    os.environ["MLFLOW_TRACKING_URI"] = "sqlite:///" + str(ws / "mlflow.db")
    os.environ.setdefault("MMFP_POURING_DIR", str(_pouring_dir(params)))
    return parallel.repro(ws, load_params(ws / "params.yaml"), jobs, progress=progress)


def _pouring_dir(params: Any) -> Path:
    from mmfp.config import resolve_path

    return resolve_path(params, params["tasks"]["pouring"]["data_dir"]).resolve()
