"""A change of sampling settings alone does not retrain: the weights trained under the same training settings,
data and code are reused, and the checkpoint written is byte for byte the one a new training would write."""

from __future__ import annotations

import torch

from mmfp.config import load_params
from mmfp.pipeline import runner, tracking


def _train(params_file, out, *overrides):
    params = load_params(params_file, overrides=list(overrides))
    tracking.setup(params)
    run_id = runner.train_method(params, "toy2d", "fm", 0, progress=False, out=out)
    return params, run_id, tracking.get_run(params, run_id).data.tags


def test_sampling_change_reuses_the_weights_a_training_change_does_not(tiny_params, tmp_path, monkeypatch):
    monkeypatch.setenv("MLFLOW_TRACKING_URI", f"sqlite:///{tmp_path}/mlflow.db")
    _, first, tags = _train(tiny_params, tmp_path / "a.pt")
    assert "reused_from" not in tags and tags["training_key"]

    params, second, tags = _train(tiny_params, tmp_path / "b.pt", "methods.fm.toy2d.ode_steps=7")
    assert tags["reused_from"] == first and second != first
    a = torch.load(tmp_path / "a.pt", weights_only=True)
    b = torch.load(tmp_path / "b.pt", weights_only=True)
    assert b["config"]["ode_steps"] == 7 and a["config"]["ode_steps"] != 7
    assert all(torch.equal(a["state_dict"][k], b["state_dict"][k]) for k in a["state_dict"])

    # trained afresh in a store of its own under the same settings: the same bytes as the reused checkpoint
    with monkeypatch.context() as mp:
        mp.setenv("MLFLOW_TRACKING_URI", f"sqlite:///{tmp_path}/fresh/mlflow.db")
        _, _, fresh_tags = _train(tiny_params, tmp_path / "fresh.pt", "methods.fm.toy2d.ode_steps=7")
    assert "reused_from" not in fresh_tags
    assert (tmp_path / "fresh.pt").read_bytes() == (tmp_path / "b.pt").read_bytes()

    _, third, tags = _train(tiny_params, tmp_path / "c.pt", "methods.fm.toy2d.ode_steps=7", "methods.fm.toy2d.lr=0.002")
    assert "reused_from" not in tags  # a training setting changed: trained
    assert tags["training_key"] != tracking.get_run(params, first).data.tags["training_key"]
