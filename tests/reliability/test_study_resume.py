"""A study whose process is SIGKILLed mid-trial resumes to exactly the requested number of trials.

``mmfp study launch`` runs in a subprocess on tiny budgets; it is killed while a trial is RUNNING (the test
polls the storage), then relaunched. The orphan must end FAIL and be retried once with its params, the study
must end with exactly N trials that count (COMPLETE + PRUNED, see mmfp.tuning.orchestration.optimize), none
RUNNING, and the study's parent MLflow run (one per storage) FINISHED.

Journal, orphan on this host (its pid is gone): fast tier. A "remote" orphan (its worker renamed to another
host: only its heartbeat tells) on the journal and SQLite, and a local one on PostgreSQL: slow tier.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import optuna
import pytest
import yaml

from mmfp.config import REPO_ROOT, load_params

STUDY = "mmfp-toy2d"
BUDGET = ["--set", "manifold.toy2d.steps=30", "--set", "methods.mmfp.toy2d.steps=30", "--set", "evaluation.n_samples=4"]


def _params(tiny_params: Path, **study) -> Path:
    """The tiny params.yaml with its ``study`` block overridden (heartbeats in seconds, for the tests)."""
    raw = yaml.safe_load(tiny_params.read_text())
    raw["study"].update(study)
    tiny_params.write_text(yaml.safe_dump(raw, sort_keys=False))
    return tiny_params


def _storage(url: str, params: Path):
    from mmfp.tuning.storage import heartbeat_settings, storage_for

    return storage_for(url, **heartbeat_settings(load_params(params)))


def _kill_mid_trial(cmd: list[str], env: dict, url: str, params: Path) -> optuna.trial.FrozenTrial:
    """Start ``cmd``, SIGKILL it once a trial is RUNNING with its worker and params recorded; that trial."""
    log = params.parent / "killed-launch.log"
    with open(log, "w") as out:
        proc = subprocess.Popen(cmd, env=env, cwd=REPO_ROOT, stdout=out, stderr=subprocess.STDOUT)
    storage = _storage(url, params)
    try:
        deadline = time.monotonic() + 240
        while time.monotonic() < deadline:
            assert proc.poll() is None, f"the launch ended before a trial ran: {log.read_text()[-3000:]}"
            try:
                running = optuna.load_study(study_name=STUDY, storage=storage).get_trials(
                    states=(optuna.trial.TrialState.RUNNING,))
            except KeyError:  # no study yet
                running = []
            if running and "worker" in running[0].user_attrs and running[0].params:  # drawn: it can be retried
                proc.send_signal(signal.SIGKILL)
                proc.wait(timeout=30)
                return running[0]
            time.sleep(0.05)
        pytest.fail("no trial was RUNNING within 240 s")
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()


def _resume_case(tiny_params: Path, tmp_path: Path, url: str, n_trials: int = 2, remote: bool = False, **study):
    params = _params(tiny_params, **study)
    tracking_uri = f"sqlite:///{tmp_path / 'mlflow.db'}"
    env = {**os.environ, "HF_HUB_OFFLINE": "1", "MLFLOW_TRACKING_URI": tracking_uri}
    cmd = [sys.executable, "-m", "mmfp.cli", "study", "launch", STUDY, "--n-trials", str(n_trials),
           "--storage", url, "--params", str(params), *BUDGET]
    orphan = _kill_mid_trial(cmd, env, url, params)
    storage = _storage(url, params)
    if remote:  # as if its worker ran on another machine: only its heartbeat can tell that it died
        storage.set_trial_user_attr(orphan._trial_id, "worker", "elsewhere.example:1")
    t0 = time.monotonic()
    r = subprocess.run(cmd, env=env, cwd=REPO_ROOT, capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr[-3000:]
    trials = optuna.load_study(study_name=STUDY, storage=_storage(url, params)).trials
    states = [t.state.name for t in trials]
    assert sum(s in ("COMPLETE", "PRUNED") for s in states) == n_trials, states  # exactly N that count
    assert "RUNNING" not in states and "WAITING" not in states, states
    assert trials[orphan.number].state.name == "FAIL", states  # the orphan, failed (not left RUNNING)
    if not remote:
        assert "is gone" in trials[orphan.number].user_attrs["orphaned"]
    retries = [t for t in trials if t.user_attrs.get("retry_of") == orphan.number]
    assert len(retries) == 1, states  # retried once, with its params (those it had drawn before it was killed)
    assert trials[orphan.number].params and trials[orphan.number].params.items() <= retries[0].params.items()
    import mlflow

    from mmfp.pipeline import tracking
    from mmfp.tuning.storage import storage_hash

    client = mlflow.MlflowClient(tracking_uri=tracking_uri)
    exp = client.get_experiment_by_name(tracking.experiment_name(load_params(params), "toy2d"))
    parents = client.search_runs([exp.experiment_id], "tags.stage = 'study'")
    assert [p.data.tags["study_storage"] for p in parents] == [storage_hash(url)]  # one per storage, reused
    assert parents[0].info.status == "FINISHED"
    return time.monotonic() - t0


def test_killed_study_resumes_to_exactly_n_trials_on_the_journal(tiny_params, tmp_path):
    _resume_case(tiny_params, tmp_path, f"journal:{tmp_path / 'optuna.journal'}", n_trials=1)  # fast: the retry only


@pytest.mark.filterwarnings("ignore:Heartbeat of storage is supposed to be used with Study.optimize")
def test_stale_trials_of_other_hosts_fail_by_heartbeat_and_are_retried(tiny_params, tmp_path):
    """No training: a RUNNING trial of another host is left alone within the grace period, then failed and
    retried (journal: our heartbeats; SQLite: Optuna's); one of this host whose pid is gone is failed at once."""
    from mmfp.tuning.definitions import get_study
    from mmfp.tuning.recovery import recover_orphans
    from mmfp.tuning.storage import open_study

    defn = get_study(STUDY)
    for url in (f"journal:{tmp_path / 'o.journal'}", f"sqlite:///{tmp_path / 'o.db'}"):
        study = open_study(defn, url, heartbeat_interval=1, grace_period=2)
        remote, local = study.ask(), study.ask()
        remote.suggest_float("gamma", 0.1, 1.0)
        remote.set_user_attr("worker", "elsewhere.example:1")
        dead = subprocess.Popen(["true"])
        dead.wait()
        local.set_user_attr("worker", f"{__import__('socket').gethostname()}:{dead.pid}")
        study._storage.record_heartbeat(remote._trial_id)
        assert recover_orphans(study) == [local.number], url
        time.sleep(3.5)  # > grace_period + 1: SQLite's clock has whole seconds
        assert recover_orphans(study) == [remote.number], url
        trials = study.trials
        assert [t.state.name for t in trials] == ["FAIL", "FAIL", "WAITING"], url
        assert trials[2].user_attrs == {"retry_of": remote.number}, url
        assert trials[2].system_attrs["fixed_params"] == remote.params, url  # what its run will suggest


def test_max_failed_trials_stops_the_study_and_fails_its_run(tiny_params, tmp_path):
    from mmfp.errors import MMFPError
    from mmfp.tuning.definitions import StudyDefinition
    from mmfp.tuning.orchestration import optimize

    def bad(trial):
        trial.suggest_float("gamma", 0.1, 1.0)
        return {"methods.mmfp.toy2d.lr": "not-a-number"}  # the config rejects it: every trial fails

    params = load_params(_params(tiny_params, max_failed_trials=2))
    defn = StudyDefinition(name="test-all-fail", task="toy2d", method="mmfp", suggest=bad, n_trials=3, n_samples=4)
    url = f"journal:{tmp_path / 'o.journal'}"
    with pytest.raises(MMFPError, match="2 trials failed"):
        optimize(defn, params, url, n_trials=3, timeout=None)
    assert [t.state.name for t in optuna.load_study(study_name=defn.name, storage=_storage(url, tiny_params)).trials] \
        == ["FAIL", "FAIL"]
    from mmfp.pipeline import tracking

    (parent,) = tracking.find_runs_any_status(params, "toy2d", {"stage": "study", "study": defn.name})
    assert parent.info.status == "FAILED"


@pytest.mark.slow
def test_killed_study_resumes_by_heartbeat_on_the_journal(tiny_params, tmp_path):
    took = _resume_case(tiny_params, tmp_path, f"journal:{tmp_path / 'optuna.journal'}", remote=True,
                        heartbeat_interval=1, grace_period=3)
    assert took < 300


@pytest.mark.slow
def test_killed_study_resumes_by_heartbeat_on_sqlite(tiny_params, tmp_path):
    _resume_case(tiny_params, tmp_path, f"sqlite:///{tmp_path / 'optuna.db'}", remote=True,
                 heartbeat_interval=1, grace_period=3)


@pytest.mark.slow
def test_killed_study_resumes_to_exactly_n_trials_on_sqlite(tiny_params, tmp_path):
    _resume_case(tiny_params, tmp_path, f"sqlite:///{tmp_path / 'optuna.db'}")


@pytest.mark.slow
@pytest.mark.postgres
def test_killed_study_resumes_to_exactly_n_trials_on_postgresql(tiny_params, tmp_path, postgres_url):
    _resume_case(tiny_params, tmp_path, postgres_url)


def test_a_stopped_study_fails_its_running_trial_retries_it_and_kills_its_run(tiny_params, tmp_path, monkeypatch):
    """SIGTERM inside a trial (the ``mmfp`` handler raises tracking.Terminated, a BaseException that Optuna
    lets through with the trial still RUNNING): the trial is failed and enqueued again, the parent run KILLED."""
    from mmfp.pipeline import tracking
    from mmfp.tuning import orchestration
    from mmfp.tuning.objective import worker_id

    def stopped(defn, params, trial, parent, overrides):
        trial.set_user_attr("worker", worker_id())
        trial.suggest_float("gamma", 0.1, 1.0)
        raise tracking.Terminated(signal.SIGTERM)

    monkeypatch.setattr(orchestration, "run_trial", stopped)
    params = load_params(tiny_params)
    defn = orchestration.StudyDefinition(name="test-stopped", task="toy2d", method="mmfp", suggest=lambda t: {},
                                         n_trials=2)
    url = f"journal:{tmp_path / 'o.journal'}"
    with pytest.raises(tracking.Terminated):
        orchestration.optimize(defn, params, url, n_trials=2, timeout=None)
    trials = optuna.load_study(study_name=defn.name, storage=_storage(url, tiny_params)).trials
    assert [t.state.name for t in trials] == ["FAIL", "WAITING"] and trials[1].user_attrs == {"retry_of": 0}
    assert "stopped" in trials[0].user_attrs["orphaned"]
    (parent,) = tracking.find_runs_any_status(params, "toy2d", {"stage": "study", "study": defn.name})
    assert parent.info.status == "KILLED" and parent.data.tags[tracking.END_REASON_TAG] == "terminated by SIGTERM"
