"""Optuna studies on tiny budgets: trials land as nested MLflow runs, failures are FAIL, studies resume."""

from __future__ import annotations

import json

import optuna
import pytest

from mmfp.config import REPO_ROOT, load_params
from mmfp.tuning.definitions import StudyDefinition, get_study, register_study, study_names
from mmfp.tuning.objective import trial_params, validation_split
from mmfp.tuning.orchestration import best_record, optimize
from mmfp.tuning.storage import sampler_seed


def _suggest(trial):
    return {"methods.mmfp.toy2d.gamma": trial.suggest_float("gamma", 0.1, 1.0, log=True)}


def _failing(trial):
    g = trial.suggest_float("gamma", 0.1, 1.0)
    if trial.number == 0:
        return {"methods.mmfp.toy2d.lr": "not-a-number"}  # the config rejects it: the trial fails
    return {"methods.mmfp.toy2d.gamma": g}


def test_definitions_cover_every_task_for_mmfp_and_each_family():
    names = set(study_names())
    assert {"mmfp-toy2d", "mmfp-pouring", "mmfp-waving"} <= names
    assert {"tcvae-pouring", "mmp-waving", "ddpm-waving", "fm-toy2d", "rfm-pouring"} <= names
    trial = optuna.trial.FixedTrial({"latent_dim": 3, "eta": 1e-4, "delta": 1e-2, "manifold_lr": 1e-3, "text_dim": 3,
                                     "gamma": 1.0, "flow_lr": 1e-3, "velocity_width": 256})
    values = get_study("mmfp-pouring").suggest(trial)
    assert values["manifold.pouring.latent_dim"] == 3 and values["methods.mmfp.pouring.velocity_hidden"] == [256] * 3
    assert get_study("mmfp-pouring").replay(trial.params) == values  # search spaces are data: replay needs no trial
    ddpm = get_study("ddpm-waving").replay({"width": 512, "depth": 4, "lr": 2e-3, "diffusion_steps": 100})
    assert ddpm == {"methods.ddpm.waving.hidden": [512] * 4, "methods.ddpm.waving.lr": 2e-3,
                    "methods.ddpm.waving.diffusion_steps": 100}


def test_recorded_best_trials_replay_to_their_records(tmp_path):
    """Each studies/best/NAME.yaml is what its study's best trial (in the journal kept in git) gives today."""
    import shutil

    import yaml

    from mmfp.tuning.storage import storage_for

    journal = tmp_path / "optuna.journal"
    shutil.copy(REPO_ROOT / "studies" / "optuna.journal", journal)
    storage = storage_for(f"journal:{journal}")
    records = sorted((REPO_ROOT / "studies" / "best").glob("*.yaml"))
    assert len(records) >= 15
    for f in records:
        record = yaml.safe_load(f.read_text())
        defn = get_study(record["study"])
        trial = next(t for t in optuna.load_study(study_name=defn.name, storage=storage).trials
                     if t.number == record["trial"])
        assert best_record(defn, trial) == record, f.name


def test_trial_params_layer_budget_then_set_then_trial_values(params):
    defn = StudyDefinition(name="test-layers", task="toy2d", method="mmfp", suggest=_suggest,
                           budget={"methods.mmfp.toy2d.steps": 3000, "manifold.toy2d.steps": 1200})
    p = trial_params(defn, params, {"methods.mmfp.toy2d.gamma": 0.5}, ["manifold.toy2d.steps=30"])
    assert p["methods"]["mmfp"]["toy2d"]["steps"] == 3000 and p["manifold"]["toy2d"]["steps"] == 30
    assert p["methods"]["mmfp"]["toy2d"]["gamma"] == 0.5 and p.root == params.root
    assert "gamma" not in params["methods"]["mmfp"]["toy2d"]  # the base is not touched
    with pytest.raises(Exception, match="unknown params key 'manifold.toy2d.stepz'"):
        trial_params(defn, params, {}, ["manifold.toy2d.stepz=30"])


def test_sampler_seed_is_the_studys_when_fresh_and_differs_per_resume_and_worker():
    assert sampler_seed(7, 0) == 7
    assert sampler_seed(7, 0, study_name="ddpm-toy2d") != sampler_seed(7, 0, study_name="ddpm-waving")
    assert sampler_seed(7, 0, study_name="ddpm-toy2d") == sampler_seed(7, 0, study_name="ddpm-toy2d")
    seeds = {sampler_seed(7, 0, "a:1"), sampler_seed(7, 0, "a:2"), sampler_seed(7, 3), sampler_seed(7, 4)}
    assert len(seeds) == 4 and sampler_seed(7, 3, "a:1") == sampler_seed(7, 3, "a:1")


def test_validation_texts_come_from_training_paraphrases(toy2d):
    train, val = validation_split(toy2d, 0.34)
    held = {p for ps in toy2d.paraphrases_heldout.values() for p in ps}
    kept = {p for ps in train.paraphrases_train.values() for p in ps}
    assert val and not ({v.text for v in val} & held) and not ({v.text for v in val} & kept)
    assert all(len(ps) >= 1 for ps in train.paraphrases_train.values())


def test_study_runs_logs_and_resumes(tiny_params, tmp_path):
    params = load_params(tiny_params)
    storage = f"sqlite:///{tmp_path / 'optuna.db'}"
    defn = register_study(StudyDefinition(name="test-toy2d", task="toy2d", method="mmfp", suggest=_suggest,
                                          n_trials=2, n_samples=4))
    study = optimize(defn, params, storage, n_trials=1, timeout=None)
    assert [t.state.name for t in study.trials] == ["COMPLETE"]
    study = optimize(defn, params, storage, n_trials=2, timeout=None)  # resumes: one more trial
    assert [t.state.name for t in study.trials] == ["COMPLETE", "COMPLETE"]
    assert study.trials[0].params != study.trials[1].params  # the resumed sampler does not replay trial 0
    from mmfp.pipeline import tracking

    trials = tracking.find_runs(params, "toy2d", {"stage": "study-trial", "study": "test-toy2d"})
    parents = tracking.find_runs_any_status(params, "toy2d", {"stage": "study", "study": "test-toy2d"})
    assert len(trials) == 2 and len(parents) == 1 and parents[0].info.status == "FINISHED"
    assert all(r.data.tags["mlflow.parentRunId"] == parents[0].info.run_id for r in trials)
    assert all("objective" in r.data.metrics for r in trials)
    from mmfp.tuning.plots import write_study_tables

    written = write_study_tables(study, tmp_path / "tables")
    csv = __import__("pandas").read_csv(tmp_path / "tables" / "trials.csv")
    assert list(csv["number"]) == [0, 1] and list(csv["state"]) == ["COMPLETE", "COMPLETE"]
    assert {c for c in csv.columns if c.startswith("params_")} == {f"params_{k}" for k in study.trials[0].params}
    imp = json.loads((tmp_path / "tables" / "importances.json").read_text())
    assert len(written) == 2 and imp["complete_trials"] == 2 and set(imp["importances"]) <= set(study.trials[0].params)


def test_failing_trial_is_recorded_and_study_goes_on(tiny_params, tmp_path):
    params = load_params(tiny_params)
    defn = register_study(StudyDefinition(name="test-fail", task="toy2d", method="mmfp", suggest=_failing,
                                          n_trials=2, n_samples=4))
    study = optimize(defn, params, f"sqlite:///{tmp_path / 'o.db'}", n_trials=2, timeout=None)
    assert [t.state.name for t in study.trials] == ["FAIL", "COMPLETE", "COMPLETE"]  # a FAIL does not count


def test_copy_study_to_journal_keeps_trials_and_refuses_to_overwrite(tiny_params, tmp_path, capsys):
    from mmfp.cli import main

    params = load_params(tiny_params)
    defn = register_study(StudyDefinition(name="test-copy", task="toy2d", method="mmfp", suggest=_suggest,
                                          n_trials=1, n_samples=4))
    src = f"sqlite:///{tmp_path / 'o.db'}"
    study = optimize(defn, params, src, n_trials=1, timeout=None)
    dst = f"journal:{tmp_path / 'j' / 'optuna.journal'}"
    assert main(["study", "copy", "test-copy", "--storage", src, "--to", dst, "--params", str(tiny_params)]) == 0
    copied = optuna.load_study(study_name="test-copy", storage=optuna.storages.JournalStorage(
        optuna.storages.journal.JournalFileBackend(dst[len("journal:"):])))
    assert [(t.params, t.value) for t in copied.trials] == [(t.params, t.value) for t in study.trials]
    assert main(["study", "copy", "test-copy", "--storage", src, "--to", dst, "--params", str(tiny_params)]) == 2
    assert "already holds" in capsys.readouterr().err
    assert main(["study", "list", "--storage", dst, "--params", str(tiny_params)]) == 0  # a journal URL lists too
    assert "test-copy" in capsys.readouterr().out


def test_pruning_reports_the_monitored_metric_per_latent_dim_and_prunes():
    from types import SimpleNamespace

    import torch

    from mmfp.config import get_value
    from mmfp.tuning.objective import pruning_callback

    params = {"manifold": {"default": {"latent_dim": 3}, "waving": {"latent_dim": 6}, "pouring": {}}}
    assert get_value(params, "manifold.waving.latent_dim") == 6 and get_value(params, "manifold.pouring.latent_dim") == 3
    assert get_value(params, "manifold.toy2d.latent_dim") == 3  # no block at all: the default's, as merged_section
    with pytest.raises(Exception, match="no key"):
        get_value(params, "methods.mmfp.waving.gamma")
    reported = []
    trial = SimpleNamespace(report=lambda v, step: reported.append((v, step)), should_prune=lambda: len(reported) > 1)
    cb = pruning_callback(trial, "val/flow_matching", divide_by=6.0)
    trainer = SimpleNamespace(sanity_checking=False, callback_metrics={"val/flow_matching": torch.tensor(3.0)})
    cb.on_validation_end(trainer, SimpleNamespace(current_epoch=0))
    assert reported == [(0.5, 0)]
    with pytest.raises(optuna.TrialPruned):
        cb.on_validation_end(trainer, SimpleNamespace(current_epoch=1))
    cb.on_validation_end(SimpleNamespace(sanity_checking=True, callback_metrics={}), SimpleNamespace(current_epoch=2))
    assert len(reported) == 2  # the sanity check is not reported


def test_every_study_prunes_on_a_metric_its_method_logs():
    logged = {"mmfp": {"val/flow_matching"}, "tcvae": {"val/recon"}, "mmp": {"val/recon"}, "ddpm": {"val/x0_mse"},
              "fm": {"val/flow_matching"}, "rfm": {"val/flow_matching"}}
    for name in study_names():
        defn = get_study(name)
        if name.startswith("test-"):
            continue
        assert defn.prune_monitor in logged[defn.method], name


@pytest.mark.parametrize("url,message", [("foo", "is not a database URL"),
                                         ("postgresql://u@127.0.0.1:1/db", "cannot open storage")])
def test_bad_storage_url_is_one_line_error(tiny_params, url, message, capsys):
    from mmfp.cli import main

    assert main(["study", "list", "--storage", url, "--params", str(tiny_params)]) == 2
    err = capsys.readouterr().err.strip()
    assert message in err and len(err.splitlines()) == 1 and "Traceback" not in err
