"""The DVC pipeline: its structure (fast), and the quick profile end to end in a temporary copy (slow)."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import pandas as pd
import pytest
import yaml

from mmfp.config import REPO_ROOT
from mmfp.reporting.tables import CSV_HEADER


def _dvc_yaml() -> dict:
    return yaml.safe_load((REPO_ROOT / "dvc.yaml").read_text())


def test_stages_call_only_the_cli_and_declare_params():
    for name, stage in _dvc_yaml()["stages"].items():
        body = stage.get("do", stage)
        assert body["cmd"].strip().startswith("mmfp "), name
        assert body.get("deps"), name
        assert body.get("outs") or body.get("metrics"), name


def test_pipeline_runs_are_registered_methods_supporting_their_task(params):
    from mmfp.methods.base import get_method

    runs = {(task, m) for task, methods in params["pipeline"]["methods"].items() for m in methods}
    for task, method in runs:
        assert task in get_method(method).tasks, (task, method)
    paper_rows = {("toy2d", m) for m in ("mmp_diffusion_ve", "mmp_diffusion_vp1", "mmp_diffusion_vp2", "mmfp")}
    paper_rows |= {(t, m) for t in ("pouring", "waving") for m in ("ddpm", "tcvae", "mmp", "mmfp_noreg", "mmfp")}
    assert paper_rows | {("pouring", "rfm"), ("waving", "fm")} <= runs


def test_every_trained_model_is_evaluated(params):
    stages = _dvc_yaml()["stages"]
    trained = set()
    for name, stage in stages.items():
        if name.startswith("train_"):
            for method in stage["matrix"].get("method", [name.removeprefix("train_")]):
                for task in stage["matrix"].get("task", [stage["cmd"].split("--task ")[1].split()[0]]):
                    trained.add((task, method))
    evaluated = set()
    for name, stage in stages.items():
        if name.startswith("evaluate_"):
            task = name.removeprefix("evaluate_")
            assert stage["matrix"]["method"] == f"${{pipeline.methods.{task}}}", name
            evaluated |= {(task, m) for m in params["pipeline"]["methods"][task]}
    assert trained == evaluated


def _copy_repo(dst: Path) -> None:
    files = subprocess.run(["git", "ls-files", "--cached", "--others", "--exclude-standard"], cwd=REPO_ROOT,
                           capture_output=True, text=True, check=True).stdout.split("\n")
    for f in filter(None, files):
        src = REPO_ROOT / f
        if src.is_file():
            (dst / f).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(src, dst / f)


@pytest.mark.slow
def test_quick_profile_end_to_end(tmp_path):
    from conftest import tiny_params_file

    repo = tmp_path / "repo"
    repo.mkdir()
    _copy_repo(repo)
    tiny = yaml.safe_load(tiny_params_file(tmp_path).read_text())
    tiny["seeds"] = [0]
    tiny["text"]["cache_dir"] = str(REPO_ROOT / ".cache" / "text_embeddings")
    (repo / "params.yaml").write_text(yaml.safe_dump(tiny, sort_keys=False))
    env = {**os.environ, "HF_HUB_OFFLINE": "1", "MLFLOW_TRACKING_URI": f"sqlite:///{repo / 'mlflow.db'}",
           "PATH": f"{Path(sys.executable).parent}{os.pathsep}{os.environ['PATH']}"}
    for cmd in (["git", "init", "-q"], ["git", "add", "-A"], ["git", "-c", "user.email=t@t", "-c", "user.name=t", "commit", "-qm", "x"]):
        subprocess.run(cmd, cwd=repo, check=True, env=env)
    r = subprocess.run(["dvc", "repro"], cwd=repo, env=env, capture_output=True, text=True, timeout=3600)
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-3000:]
    for task in ("toy2d", "pouring", "waving"):
        csv = pd.read_csv(repo / "reports" / "tables" / f"{task}.csv")
        assert list(csv.columns) == CSV_HEADER and not csv["carried"].any()
        assert "mmfp" in set(csv["method"])
        assert (repo / "reports" / "tables" / f"{task}.md").read_text().startswith("Mean")
    # nothing changed: a second repro runs nothing
    r2 = subprocess.run(["dvc", "repro"], cwd=repo, env=env, capture_output=True, text=True, timeout=600)
    assert r2.returncode == 0 and "Running stage" not in r2.stdout, r2.stdout[-2000:]
    # tables from MLflow alone agree with the metrics-file tables
    out = tmp_path / "from_mlflow"
    r3 = subprocess.run(["mmfp", "report", "--task", "pouring", "--from-mlflow", "--out", str(out)], cwd=repo, env=env,
                        capture_output=True, text=True)
    assert r3.returncode == 0, r3.stderr
    pd.testing.assert_frame_equal(pd.read_csv(out / "pouring.csv"), pd.read_csv(repo / "reports/tables/pouring.csv"))
