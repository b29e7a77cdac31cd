"""benchmarks/training_convergence.py: the summary of a loss history and the read of a real MLflow store."""

from __future__ import annotations

import pytest

from _scripts import load_script


def test_summary_of_a_loss_that_settles_early():
    tc = load_script("training_convergence")
    steps = [100 * k for k in range(1, 11)]              # 100 .. 1000
    values = [10.0, 4.0, 2.0, 1.2, 1.05, 1.02, 1.01, 1.0, 1.0, 1.0]  # drop 9 from 10 to 1
    s95, s99, excess = tc.summarise(steps, values)
    assert s95 == 400                                    # 1.2 <= 1 + 0.05 * 9 = 1.45, 2.0 is not
    assert s99 == 500                                    # 1.05 <= 1 + 0.01 * 9 = 1.09 from there on, 1.2 is not
    assert excess == pytest.approx(100 * 0.05 / 9)       # at half the budget (step 500) the loss is 1.05


def test_a_dip_that_rises_again_does_not_count_as_settled():
    tc = load_script("training_convergence")
    s95, _, _ = tc.summarise([1, 2, 3, 4, 5], [10.0, 1.0, 5.0, 1.2, 1.0])
    assert s95 == 4


def test_a_loss_that_does_not_fall_reports_its_first_step():
    tc = load_script("training_convergence")
    assert tc.summarise([10, 20, 30], [1.0, 1.5, 2.0]) == (10, 10, 0.0)


def test_reads_training_runs_from_an_mlflow_store(tmp_path):
    from mlflow.tracking import MlflowClient

    tc = load_script("training_convergence")
    uri = f"sqlite:///{tmp_path / 'mlflow.db'}"
    client = MlflowClient(tracking_uri=uri)
    exp = client.create_experiment("mmfp-toy2d", artifact_location=str(tmp_path / "art"))
    for seed, tail in ((0, 1.0), (1, 1.1)):
        run = client.create_run(exp, tags={"task": "toy2d", "method": "fm", "seed": str(seed), "stage": "model"})
        client.log_param(run.info.run_id, "steps", 400)
        for k, v in enumerate([5.0, 2.0, tail, tail]):
            client.log_metric(run.info.run_id, "val/loss", v, step=100 * (k + 1) - 1)
        client.set_terminated(run.info.run_id)
    other = client.create_run(exp, tags={"task": "toy2d", "method": "fm", "seed": "0", "stage": "evaluate"})
    client.log_metric(other.info.run_id, "val/loss", 1.0, step=0)
    client.set_terminated(other.info.run_id)
    runs = tc.collect(uri, "val/loss")
    assert sorted(r.seed for r in runs) == ["0", "1"]
    assert all(r.steps == 400 and r.step_95 == 299 for r in runs)
    table = tc.table(runs)
    assert "| toy2d | fm | 2 | 400 |" in table
