"""Running studies: trials in this process or in worker processes, the study's parent MLflow run, and the
best trial's record (``studies/best/NAME.yaml``) and its application (``configs/tuned/NAME.yaml``, a layer
over params.yaml: see :mod:`mmfp.config.compose`). ``params.yaml`` itself is never written."""

from __future__ import annotations

import subprocess
import sys
import time
from pathlib import Path
from typing import Any, Iterable

import yaml

from mmfp.config import TUNED_DIR, Params
from mmfp.errors import MMFPError
from mmfp.tuning.definitions import StudyDefinition
from mmfp.tuning.objective import run_trial, trial_params, worker_id
from mmfp.tuning.storage import open_study

BEST_DIR = Path("studies") / "best"


DONE_STATES = ("COMPLETE", "PRUNED")  # the trials that count toward a study's n_trials
MAX_FAILED_TRIALS = 10  # params.yaml study.max_failed_trials


def parent_run(params: Params, defn: StudyDefinition, storage_url: str) -> str:
    """The study's parent MLflow run, one per study and storage (tags ``study``, ``study_storage``: a hash of
    the storage URL); a resumed study reuses it and marks it RUNNING again."""
    from mmfp.pipeline import tracking
    from mmfp.tuning.storage import storage_hash

    tags = {"study": defn.name, "study_storage": storage_hash(storage_url)}
    runs = tracking.find_runs_any_status(params, defn.task, {"stage": "study", **tags})
    if runs:
        if runs[0].info.status != "RUNNING":
            tracking.setup(params).MlflowClient().update_run(runs[0].info.run_id, status="RUNNING")
        return runs[0].info.run_id
    # named "study <name>", with our tags and MLflow's (source, commit, user), like every run
    return tracking.create_run(params, defn.task, defn.method, defn.seed, "study", extra_tags=tags)


def close_parent_run(params: Params, run_id: str, status: str, reason: str | None = None) -> None:
    """End the study's parent run: FINISHED (the study ended or paused), KILLED (stopped) or FAILED."""
    from mmfp.pipeline import tracking

    try:
        client = tracking.setup(params).MlflowClient()
        if reason:
            client.set_tag(run_id, getattr(tracking, "END_REASON_TAG", "mmfp.end_reason"), reason)
        client.set_terminated(run_id, status=status)
    except Exception as exc:  # never hide the study's own outcome behind a tracking error
        print(f"mmfp: warning: could not mark the study's MLflow run {run_id} {status}: {exc}", file=sys.stderr)


def _stopped(params: Params, run_id: str, exc: BaseException) -> None:
    """Close the parent run for a study stopped by ``exc`` (KILLED by a signal or Ctrl-C, else FAILED)."""
    from mmfp.pipeline import tracking

    if hasattr(tracking, "end_reason"):
        status, reason = tracking.end_reason(exc)
    else:
        status, reason = ("KILLED" if isinstance(exc, (KeyboardInterrupt, SystemExit)) else "FAILED"), repr(exc)
    close_parent_run(params, run_id, status, reason)


def _counts(study: Any) -> tuple[int, int]:
    """(trials that count, trials RUNNING)."""
    states = [t.state.name for t in study.get_trials(deepcopy=False)]
    return sum(s in DONE_STATES for s in states), states.count("RUNNING")


class _Budget:
    """Stops ``study.optimize`` when the study has ``target`` trials done or running (other workers' count
    too), or when this process has had ``max_failed`` failed trials."""

    def __init__(self, target: int, max_failed: int) -> None:
        self.target, self.max_failed, self.failed = target, max_failed, 0

    def __call__(self, study: Any, trial: Any) -> None:
        self.failed += trial.state.name == "FAIL"
        done, running = _counts(study)
        if done + running >= self.target or self.failed >= self.max_failed:
            study.stop()


def optimize(defn: StudyDefinition, params: Params, storage_url: str, n_trials: int | None,
             timeout: float | None, parent_run_id: str | None = None, worker_salt: str = "",
             overrides: Iterable[str] = ()) -> Any:
    """Run trials in this process until the study has ``n_trials`` trials that count: COMPLETE or PRUNED (a
    pruned trial is a normal outcome of a pruned study). FAIL never counts: neither a trial that raised (this
    process gives up after ``study.max_failed_trials`` of them: an MMFPError) nor an orphan, failed by
    :func:`mmfp.tuning.recovery.recover_orphans` here and retried once. Trials RUNNING in other workers count
    as they run; when they alone stand between the study and its target, this process waits for them (an
    orphan among them is failed once stale, and its retry run here). Resumable; ``timeout`` (s) pauses it.

    ``worker_salt`` (a worker's id) decorrelates the samplers of parallel workers; ``overrides`` (``--set``
    strings) apply over the study's budget in every trial. Without ``parent_run_id`` this process owns the
    study's parent MLflow run and closes it: FINISHED when it returns with no trial running elsewhere, KILLED
    when stopped (SIGTERM, Ctrl-C), FAILED on an error."""
    from mmfp.tuning.recovery import fail_own_running, recover_orphans
    from mmfp.tuning.storage import heartbeat_settings

    overrides = list(overrides)
    heartbeat = heartbeat_settings(params)
    study = open_study(defn, storage_url, worker_salt, **heartbeat)
    recover_orphans(study, heartbeat["grace_period"])
    parent = parent_run_id or parent_run(params, defn, storage_url)
    owner = parent_run_id is None
    target = n_trials if n_trials is not None else defn.n_trials
    timeout = timeout if timeout is not None else defn.timeout
    max_failed = int((params.get("study", {}) or {}).get("max_failed_trials", MAX_FAILED_TRIALS))
    deadline = time.monotonic() + timeout if timeout is not None else None
    failed = 0
    try:
        while True:
            done, running = _counts(study)
            left = deadline - time.monotonic() if deadline is not None else None
            if done >= target or (left is not None and left <= 0):
                break
            if failed >= max_failed:
                raise MMFPError(f"study {defn.name}: {failed} trials failed in this process (study.max_failed_trials); "
                                f"{done} of {target} done. See the FAIL trials' logs, fix the cause and relaunch")
            if done + running >= target:  # the rest runs in other workers: wait, and fail it if orphaned
                time.sleep(min(heartbeat["heartbeat_interval"], 5, left if left is not None else 5))
                recover_orphans(study, heartbeat["grace_period"])
                continue
            budget = _Budget(target, max_failed - failed)
            study.optimize(lambda t: run_trial(defn, params, t, parent, overrides), n_trials=target - done - running,
                           timeout=left, catch=(Exception,), callbacks=[budget])
            failed += budget.failed
    except BaseException as exc:
        fail_own_running(study)  # e.g. SIGTERM inside a trial: Optuna leaves it RUNNING
        if owner:
            _stopped(params, parent, exc)
        raise
    done, running = _counts(study)
    if owner and running == 0:
        close_parent_run(params, parent, "FINISHED", f"{done} of {target} trials done")
    return study


def run_study(defn: StudyDefinition, params: Params, storage_url: str, *, n_trials: int | None = None,
              timeout: float | None = None, workers: int = 1, overrides: Iterable[str] = (),
              params_file: str | None = None, parent_run_id: str | None = None, as_worker: bool = False) -> Any:
    """``mmfp study launch`` (``workers`` processes on this machine) or ``mmfp study worker`` (this process,
    ``as_worker``: one per machine on a shared storage). ``params`` are composed without ``overrides``."""
    from mmfp.tuning.recovery import recover_orphans
    from mmfp.tuning.storage import heartbeat_settings

    overrides = list(overrides)
    trial_params(defn, params, {}, overrides)  # a bad --set key fails here, before any trial
    if as_worker or workers <= 1:
        return optimize(defn, params, storage_url, n_trials, timeout, parent_run_id,
                        worker_salt=worker_id() if as_worker else "", overrides=overrides)
    if storage_url.startswith("sqlite"):
        raise MMFPError("SQLite is not for parallel workers: pass --storage postgresql://... or journal:FILE")
    heartbeat = heartbeat_settings(params)
    recover_orphans(open_study(defn, storage_url, **heartbeat), heartbeat["grace_period"])  # before the workers race
    parent = parent_run(params, defn, storage_url)
    cmd = [sys.executable, "-m", "mmfp.cli", "study", "worker", defn.name, "--storage", storage_url,
           "--parent-run", parent] + (["--params", params_file] if params_file else [])
    for o in overrides:
        cmd += ["--set", o]
    if n_trials is not None:
        cmd += ["--n-trials", str(n_trials)]
    if timeout is not None:
        cmd += ["--timeout", str(timeout)]
    procs: list[subprocess.Popen] = []
    try:
        procs = [subprocess.Popen(cmd) for _ in range(workers)]
        codes = [p.wait() for p in procs]
    except BaseException as exc:
        for p in procs:
            if p.poll() is None:
                p.terminate()  # each worker fails its running trial and exits
        for p in procs:
            try:
                p.wait(timeout=60)
            except subprocess.TimeoutExpired:
                p.kill()
        _stopped(params, parent, exc)
        raise
    if any(codes):
        close_parent_run(params, parent, "FAILED", f"worker exit codes {codes}")
        raise MMFPError(f"a study worker failed (exit codes {codes})")
    study = open_study(defn, storage_url, **heartbeat_settings(params))
    done, running = _counts(study)
    if running == 0:
        close_parent_run(params, parent, "FINISHED", f"{done} trials done")
    return study


def state_counts(study: Any) -> dict[str, Any]:
    """``{"study": name, "trials": n, "COMPLETE": k, ...}`` (what launch and worker print)."""
    states = [t.state.name for t in study.trials]
    return {"study": study.study_name, "trials": len(states), **{s: states.count(s) for s in sorted(set(states))}}


def completed_study(defn: StudyDefinition, storage_url: str) -> Any:
    """The study, which must have a completed trial."""
    study = open_study(defn, storage_url)
    if not any(t.state.name == "COMPLETE" for t in study.trials):
        raise MMFPError(f"study {defn.name} has no completed trial yet; run `mmfp study launch {defn.name}`")
    return study


def best_trial(defn: StudyDefinition, storage_url: str) -> Any:
    study = completed_study(defn, storage_url)
    return study.best_trials[0] if len(defn.directions) > 1 else study.best_trial


def best_record(defn: StudyDefinition, trial: Any) -> dict[str, Any]:
    """What ``studies/best/NAME.yaml`` holds: the study, the trial, its objective values, its params overrides."""
    return {"study": defn.name, "trial": trial.number, "values": list(trial.values),
            "overrides": defn.replay(trial.params)}


def write_best(defn: StudyDefinition, storage_url: str, root: Path) -> tuple[Any, Path]:
    """Write the best trial's record to ``<root>/studies/best/NAME.yaml``; (the trial, the file)."""
    trial = best_trial(defn, storage_url)
    out = Path(root) / BEST_DIR / f"{defn.name}.yaml"
    _write_text(out, yaml.safe_dump(best_record(defn, trial), sort_keys=False))
    return trial, out


def apply_best(name: str, root: Path) -> Path:
    """Copy ``studies/best/NAME.yaml`` to ``configs/tuned/NAME.yaml``: from then on a layer over params.yaml."""
    src = Path(root) / BEST_DIR / f"{name}.yaml"
    if not src.is_file():
        raise MMFPError(f"no {BEST_DIR / (name + '.yaml')}; run `mmfp study best {name}` first")
    dst = Path(root) / TUNED_DIR / f"{name}.yaml"
    _write_text(dst, src.read_text())
    return dst


def plot(defn: StudyDefinition, storage_url: str, out: Path) -> list[Path]:
    """History, importances, parallel coordinates, ``trials.csv`` and ``importances.json`` under ``out/NAME``."""
    from mmfp.tuning.plots import plot_study

    return plot_study(completed_study(defn, storage_url), Path(out) / defn.name)


def _write_text(path: Path, text: str) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(path.suffix + ".tmp")
    tmp.write_text(text)
    tmp.replace(path)

