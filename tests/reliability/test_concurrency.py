"""Four processes training at once into one MLflow store: every run lands, finished and intact."""

from __future__ import annotations

import os
import subprocess
import sys

import pytest

METHODS = ("ddpm", "fm", "tcvae", "mmp")


@pytest.mark.slow
def test_four_trainings_write_one_store(tiny_params, tmp_path):
    from mmfp.config import load_params
    from mmfp.pipeline import tracking

    params = load_params(tiny_params)
    tracking.experiment_id(params, "toy2d")  # the store exists (migrated) before the processes race
    env = {**os.environ, "HF_HUB_OFFLINE": "1"}
    procs = [subprocess.Popen([sys.executable, "-m", "mmfp.cli", "train", "--task", "toy2d", "--method", m,
                               "--params", str(tiny_params), "--no-progress", "--out", str(tmp_path / f"{m}.pt")],
                              env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True) for m in METHODS]
    results = [p.communicate(timeout=600) for p in procs]
    for p, (out, err) in zip(procs, results):
        assert p.returncode == 0, err[-2000:]
    runs = tracking.find_runs(params, "toy2d", {"stage": "model"})
    assert sorted(r.data.tags["method"] for r in runs) == sorted(METHODS)
    assert all(r.info.status == "FINISHED" for r in runs)
    import mlflow

    client = mlflow.MlflowClient()
    for r in runs:
        assert [a.path for a in client.list_artifacts(r.info.run_id, "model")] == ["model/model.pt"]
        assert (tmp_path / f"{r.data.tags['method']}.pt").stat().st_size > 0
    ids = {out.strip().splitlines()[-1] for out, _ in results}
    assert ids == {r.info.run_id for r in runs}
