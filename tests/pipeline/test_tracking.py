"""MLflow conventions (mmfp/pipeline/tracking.py): experiment kind, run names, our tags and MLflow's own.

One temporary sqlite store for the module (a fresh store costs ~6 s of migrations)."""

from __future__ import annotations

import subprocess
import sys

import pytest

from mmfp.config import REPO_ROOT, Params
from mmfp.pipeline import tracking


@pytest.fixture(scope="module")
def store(tmp_path_factory):
    """Params pointing at a fresh sqlite store (root: the repository, so runs see its git commit)."""
    folder = tmp_path_factory.mktemp("mlflow")
    mp = pytest.MonkeyPatch()
    mp.setenv("MLFLOW_TRACKING_URI", f"sqlite:///{folder / 'mlflow.db'}")
    params = Params({"mlflow": {"artifact_root": "mlartifacts", "experiment_prefix": "mmfp"}}, root=REPO_ROOT)
    tracking.experiment_id(params, "toy2d")  # migrate the store once
    yield params
    mp.undo()


def test_run_names_say_what_the_run_is():
    assert tracking.run_name("pouring", "mmfp", 0, "model", detail="latent flow") == "mmfp · pouring · seed 0 · latent flow"
    assert tracking.run_name("toy2d", "ddpm", 1, "model") == "ddpm · toy2d · seed 1"
    assert tracking.run_name("waving", "manifold", 1, "manifold") == "manifold · waving · seed 1"
    assert tracking.run_name("toy2d", "ddpm", 2, "evaluate") == "evaluate · ddpm · toy2d · seed 2"
    trial = {"study": "mmfp-pouring", "trial": "12"}
    assert tracking.run_name("pouring", "mmfp", 0, "study-trial", trial) == "study mmfp-pouring · trial 12"
    assert tracking.run_name("pouring", "mmfp", 0, "study", {"study": "mmfp-pouring"}) == "study mmfp-pouring"


def test_entry_point_is_the_mmfp_command():
    assert tracking.entry_point(["/repo/.venv/bin/mmfp", "train", "--task", "toy2d"]) == "mmfp train"
    assert tracking.entry_point(["/repo/mmfp/cli/__main__.py", "study", "worker", "mmfp-pouring", "--storage", "x"]) \
        == "mmfp study worker"
    assert tracking.entry_point(["mmfp", "train-manifold", "--seed", "0"]) == "mmfp train-manifold"
    assert tracking.entry_point(["/usr/bin/pytest", "-q"]) is None
    assert tracking.entry_point([]) is None


def test_runs_page_fragment(store):
    exp = tracking.experiment_id(store, "toy2d")
    assert tracking.runs_url_fragment("7") == "#/experiments/7/runs"
    assert tracking.runs_page(store, "toy2d") == f"#/experiments/{exp}/runs"


def test_experiments_carry_their_kind(store):
    mlflow = tracking.setup(store)
    exp = mlflow.get_experiment(tracking.experiment_id(store, "pouring"))
    assert exp.name == "mmfp-pouring"
    assert exp.tags[tracking.EXPERIMENT_KIND_TAG] == "custom_model_development"
    # an experiment made elsewhere without the tag gets it when found
    client = mlflow.MlflowClient()
    old = client.create_experiment("mmfp-waving", artifact_location=(tracking.artifact_root(store) / "waving").as_uri())
    assert tracking.EXPERIMENT_KIND_TAG not in client.get_experiment(old).tags
    assert tracking.experiment_id(store, "waving") == old
    assert client.get_experiment(old).tags[tracking.EXPERIMENT_KIND_TAG] == "custom_model_development"


def test_runs_carry_our_tags_and_mlflows(store, monkeypatch):
    monkeypatch.setattr(sys, "argv", ["/somewhere/bin/mmfp", "train", "--task", "toy2d", "--method", "mmfp"])
    monkeypatch.setenv("DVC_STAGE", "train_latent@toy2d/mmfp-0")
    mlflow = tracking.setup(store)
    with tracking.run(store, "toy2d", "mmfp", 0, "model", "abc123", extra_tags={"manifold_run_id": "m1"},
                      detail="latent flow") as active:
        run_id = active.info.run_id
    run = mlflow.get_run(run_id)
    tags = run.data.tags
    assert run.info.run_name == "mmfp · toy2d · seed 0 · latent flow" == tags["mlflow.runName"]
    assert run.info.status == "FINISHED"
    head = subprocess.run(["git", "rev-parse", "HEAD"], cwd=REPO_ROOT, capture_output=True, text=True).stdout.strip()
    assert tags["mlflow.source.git.commit"] == head
    assert tags["git_commit"].removesuffix("-dirty") == head
    assert tags["mlflow.source.name"] == "mmfp train"
    assert tags["mlflow.source.type"] == "LOCAL"
    assert tags["mlflow.user"]
    assert {k: tags[k] for k in ("task", "method", "seed", "stage", "params_hash", "dvc_stage", "manifold_run_id")} == {
        "task": "toy2d", "method": "mmfp", "seed": "0", "stage": "model", "params_hash": "abc123",
        "dvc_stage": "train_latent@toy2d/mmfp-0", "manifold_run_id": "m1"}
    assert "mlflow.parentRunId" not in tags


def test_study_parent_and_nested_trial(store):
    mlflow = tracking.setup(store)
    parent = tracking.create_run(store, "pouring", "mmfp", 0, "study", extra_tags={"study": "mmfp-pouring"})
    assert mlflow.active_run() is None  # workers nest under it; this process does not hold it open
    p = mlflow.get_run(parent)
    assert p.info.run_name == "study mmfp-pouring"
    assert p.data.tags["stage"] == "study" and p.data.tags["study"] == "mmfp-pouring"
    assert p.data.tags["mlflow.source.type"] == "LOCAL" and p.data.tags["mlflow.user"]
    assert "mlflow.source.git.commit" in p.data.tags
    with tracking.run(store, "pouring", "mmfp", 0, "study-trial", "h", extra_tags={"study": "mmfp-pouring", "trial": "12"},
                      parent_run_id=parent) as active:
        child = active.info.run_id
    c = mlflow.get_run(child)
    assert c.info.run_name == "study mmfp-pouring · trial 12"
    assert c.data.tags["mlflow.parentRunId"] == parent


def test_failed_run_is_marked(store):
    mlflow = tracking.setup(store)
    with pytest.raises(RuntimeError):
        with tracking.run(store, "toy2d", "ddpm", 3, "model", "h") as active:
            run_id = active.info.run_id
            raise RuntimeError("boom")
    assert mlflow.get_run(run_id).info.status == "FAILED"


def test_evaluation_run_name(store):
    from mmfp.pipeline.evaluation_runs import log_evaluation

    mlflow = tracking.setup(store)
    run_id = log_evaluation(store, "toy2d", "ddpm", "model-run-1", {"seed": 2, "mmd": {"level 1": 0.5}, "jerk": 1.0})
    run = mlflow.get_run(run_id)
    assert run.info.run_name == "evaluate · ddpm · toy2d · seed 2"
    assert run.data.tags["stage"] == "evaluate" and run.data.tags["model_run_id"] == "model-run-1"
    assert run.data.metrics["mmd/level_1"] == 0.5


def test_processes_opening_a_new_store_at_once_all_succeed(tmp_path):
    """Several processes creating the same new sqlite store at once (parallel stages, study workers): the schema is
    created under a lock, so none fails in MLflow's migrations."""
    import subprocess
    import sys

    code = ("import sys; from mmfp.pipeline import tracking; "
            "p = {'mlflow': {'tracking_uri': 'sqlite:///' + sys.argv[1], 'artifact_root': sys.argv[2]}}; "
            "print(tracking.experiment_id(p, 'toy2d'))")
    db = tmp_path / "mlflow.db"
    procs = [subprocess.Popen([sys.executable, "-c", code, str(db), str(tmp_path / "art")], stdout=subprocess.PIPE,
                              stderr=subprocess.PIPE, text=True, env={**__import__("os").environ,
                                                                      "MLFLOW_TRACKING_URI": ""})
             for _ in range(4)]
    results = [p.communicate(timeout=180) for p in procs]
    assert all(p.returncode == 0 for p in procs), [err[-300:] for _, err in results]
    assert len({out.strip() for out, _ in results}) == 1  # one experiment, the same id for all
