"""`mmfp train | sample | evaluate` end to end on tiny budgets, and their one-line errors."""

from __future__ import annotations

import json

import numpy as np
import pytest

from mmfp.cli import main


def _run(capsys, *argv):
    rc = main(list(argv))
    out = capsys.readouterr()
    return rc, out.out, out.err


@pytest.fixture()
def trained(tiny_params, capsys):
    rc, out, err = _run(capsys, "train", "--task", "toy2d", "--method", "mmfp", "--params", str(tiny_params), "--no-progress")
    assert rc == 0, err
    return tiny_params, out.strip().splitlines()[-1]


def test_train_sample_evaluate(trained, capsys, tmp_path):
    params, run_id = trained
    assert len(run_id) == 32
    # the second training reuses the manifold of the same task, seed and params
    rc, out, err = _run(capsys, "train", "--task", "toy2d", "--method", "mmfp_noreg", "--params", str(params), "--no-progress")
    assert rc == 0, err
    import mlflow

    from mmfp.pipeline import tracking
    from mmfp.config import load_params

    p = load_params(params)
    tracking.setup(p)
    runs = tracking.find_runs(p, "toy2d", {"stage": "manifold"})
    assert len(runs) == 1
    model_runs = tracking.find_runs(p, "toy2d", {"stage": "model"})
    assert {r.data.tags["method"] for r in model_runs} == {"mmfp", "mmfp_noreg"}
    for r in model_runs:
        for tag in ("task", "method", "seed", "stage", "git_commit", "params_hash", "dvc_stage"):
            assert tag in r.data.tags
    art = [a.path for a in mlflow.MlflowClient().list_artifacts(run_id, "figures")]
    assert "figures/samples.png" in art and "figures/flow_evolution.png" in art

    npz, png = tmp_path / "s.npz", tmp_path / "s.png"
    rc, out, err = _run(capsys, "sample", "--task", "toy2d", "--method", "mmfp", "--run", run_id, "--params", str(params),
                        "--text", "Go to the origin via the left passage.", "-n", "7", "--out", str(npz), "--plot", str(png))
    assert rc == 0, err
    assert np.load(npz)["trajectories"].shape == (7, 201, 2)
    assert png.read_bytes()[:4] == b"\x89PNG"

    res = tmp_path / "eval.json"
    rc, out, err = _run(capsys, "evaluate", "--task", "toy2d", "--method", "mmfp", "--params", str(params),
                        "--no-progress", "--out", str(res))
    assert rc == 0, err
    blob = json.loads(res.read_text())
    assert set(blob["mmd"]) == {"level 1", "level 2"} and set(blob["robust_mmd"]) == {"level 1", "level 2"}
    # the sample-unbiased MMD beside the protocol's: the same levels, below the biased value text by text
    assert set(blob["mmd_unbiased"]) == set(blob["mmd"]) and set(blob["robust_mmd_unbiased"]) == set(blob["robust_mmd"])
    assert all(r["mmd_unbiased"] < r["mmd"] for r in blob["per_text"])
    assert set(blob["accuracy"]) == {"path", "passage"}
    assert all(0 <= v <= 1 for v in blob["accuracy"].values())
    assert blob["jerk"] >= 0
    # robust accuracy: the same columns, scored on the samples of the 20 held-out paraphrases
    assert set(blob["robust_accuracy"]) == {"path", "passage"}
    robust = [r for r in blob["per_text"] if r["group"] == "robust"]
    assert len(robust) == 20 and all("acc_path" in r and "ood_score" in r for r in robust)
    passage = [r["acc_passage"] for r in robust if "acc_passage" in r]
    assert blob["robust_accuracy"]["passage"] == pytest.approx(sum(passage) / len(passage))
    assert set(blob["text_ood"]) == {"seen_share", "seen_median", "robust_share", "robust_median"}

    texts = tmp_path / "texts.json"
    texts.write_text(json.dumps([{"text": "Head to the origin using the upper gap", "passage": "upper"},
                                 {"text": "reach the middle point"}]))
    rc, out, err = _run(capsys, "evaluate", "--task", "toy2d", "--method", "mmfp", "--params", str(params),
                        "--texts", str(texts), "--no-progress", "--out", str(res), "--no-mlflow")
    assert rc == 0, err
    blob = json.loads(res.read_text())
    assert set(blob["mmd"]) == {"level 1", "level 2"} and "passage" in blob["accuracy"]


@pytest.mark.parametrize(
    "argv,needle",
    [
        (["train", "--task", "nope", "--method", "mmfp"], "unknown task 'nope'"),
        (["train", "--task", "toy2d", "--method", "nope"], "unknown method 'nope'"),
        (["sample", "--task", "toy2d", "--method", "mmfp", "--text", "   "], "empty text"),
        (["sample", "--task", "toy2d", "--method", "mmfp", "--run", "0" * 32, "--text", "hi"], "not found"),
        (["sample", "--task", "toy2d", "--method", "mmfp", "--text", "hi"], "no finished mmfp run"),
        (["evaluate", "--task", "toy2d", "--method", "mmfp", "--run", "abc"], "not found"),
    ],
)
def test_errors_are_one_line_exit_2(tiny_params, capsys, argv, needle):
    rc, out, err = _run(capsys, *argv, "--params", str(tiny_params))
    assert rc == 2
    lines = err.strip().splitlines()
    assert len(lines) == 1 and needle in lines[0], err


def test_texts_file_unknown_attribute_value(trained, capsys, tmp_path):
    params, run_id = trained
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps([{"text": "go", "passage": "diagonal"}]))
    out = tmp_path / "never.json"
    rc, _, err = _run(capsys, "evaluate", "--task", "toy2d", "--method", "mmfp", "--params", str(params),
                      "--texts", str(bad), "--out", str(out))
    assert rc == 2 and "passage='diagonal'" in err and len(err.strip().splitlines()) == 1
    assert not out.exists()
    bad.write_text(json.dumps([{"text": "go", "colour": "red"}]))
    rc, _, err = _run(capsys, "evaluate", "--task", "toy2d", "--method", "mmfp", "--params", str(params), "--texts", str(bad))
    assert rc == 2 and "unknown attribute 'colour'" in err


def test_set_changes_a_sampling_setting_and_refuses_a_training_one(trained, capsys, tmp_path):
    """`--set methods.mmfp.toy2d.ode_steps=N` samples the trained model with N steps (the checkpoint's own number
    otherwise); `--set` of a setting the weights were trained with is a one-line error, and nothing is written."""
    params, run_id = trained
    common = ["--task", "toy2d", "--method", "mmfp", "--run", run_id, "--params", str(params)]
    text = ["--text", "Go to the origin via the left passage.", "-n", "5"]
    files = {name: tmp_path / f"{name}.npz" for name in ("own", "two", "two_again")}
    for name, extra in (("own", []), ("two", ["--set", "methods.mmfp.toy2d.ode_steps=2"]),
                        ("two_again", ["--set", "methods.*.*.ode_steps=2"])):
        rc, _, err = _run(capsys, "sample", *common, *text, "--out", str(files[name]), *extra)
        assert rc == 0, err
    own, two, again = (np.load(files[k])["trajectories"] for k in ("own", "two", "two_again"))
    assert not np.array_equal(own, two) and np.array_equal(two, again)

    from mmfp.config import load_params
    from mmfp.pipeline.runner import load_model

    model, _ = load_model(load_params(params), "toy2d", "mmfp", run_id, sampling={"ode_steps": 2})
    assert model.config.ode_steps == 2 and model.flow.cfg.ode_steps == 2

    never = tmp_path / "never.npz"
    rc, _, err = _run(capsys, "sample", *common, *text, "--out", str(never), "--set", "methods.mmfp.toy2d.lr=0.5")
    errors = [line for line in err.strip().splitlines() if "error" in line]  # (MLflow's download bars aside)
    assert rc == 2 and len(errors) == 1 and "lr is a training setting" in errors[0] and "ode_steps" in errors[0], err
    assert not never.exists()
    rc, _, err = _run(capsys, "sample", *common, *text, "--set", "methods.mmfp.toy2d.solver=nope")
    assert rc == 2 and "solver 'nope' unknown" in err

    res = tmp_path / "eval.json"
    rc, _, err = _run(capsys, "evaluate", *common, "--no-progress", "--no-mlflow", "--out", str(res),
                      "--set", "methods.mmfp.toy2d.ode_steps=2")
    assert rc == 0, err
    assert json.loads(res.read_text())["sampling"] == {"ode_steps": 2}


def test_artifacts_sit_beside_the_sqlite_store(tmp_path, monkeypatch):
    """A process whose params folder differs from the store's (a git worktree sharing the repo's mlflow.db
    through $MLFLOW_TRACKING_URI) must not create experiments whose artifacts live in its own folder."""
    from mmfp.config import Params
    from mmfp.pipeline import tracking

    store = tmp_path / "repo" / "mlflow.db"
    params = Params({"mlflow": {"artifact_root": "mlartifacts"}}, root=tmp_path / "worktree")
    monkeypatch.setenv("MLFLOW_TRACKING_URI", f"sqlite:///{store}")
    assert tracking.artifact_root(params) == tmp_path / "repo" / "mlartifacts"
    monkeypatch.delenv("MLFLOW_TRACKING_URI")
    params["mlflow"]["tracking_uri"] = "sqlite:///mlflow.db"  # relative: resolved against the params folder
    assert tracking.artifact_root(params) == tmp_path / "worktree" / "mlartifacts"
    params["mlflow"]["artifact_root"] = str(tmp_path / "elsewhere")
    assert tracking.artifact_root(params) == tmp_path / "elsewhere"
