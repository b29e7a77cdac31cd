"""Running studies: trials in this process or in worker processes, the study's parent MLflow run, and the
best trial's record (``studies/best/NAME.yaml``) and its application (``configs/tuned/NAME.yaml``, a layer
over params.yaml: see :mod:`mmfp.config.compose`). ``params.yaml`` itself is never written."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path
from typing import Any, Iterable

import yaml

from mmfp.config import TUNED_DIR, Params
from mmfp.errors import MMFPError
from mmfp.tuning.definitions import StudyDefinition
from mmfp.tuning.objective import run_trial, trial_params, worker_id
from mmfp.tuning.storage import open_study

BEST_DIR = Path("studies") / "best"


def parent_run(params: Params, defn: StudyDefinition) -> str:
    """The study's parent MLflow run (reused when the study resumes)."""
    from mmfp.pipeline import tracking

    runs = tracking.find_runs_any_status(params, defn.task, {"stage": "study", "study": defn.name})
    if runs:
        return runs[0].info.run_id
    # named "study <name>", with our tags and MLflow's (source, commit, user), like every run
    return tracking.create_run(params, defn.task, defn.method, defn.seed, "study", extra_tags={"study": defn.name})


def optimize(defn: StudyDefinition, params: Params, storage_url: str, n_trials: int | None,
             timeout: float | None, parent_run_id: str | None = None, worker_salt: str = "",
             overrides: Iterable[str] = ()) -> Any:
    """Run trials in this process until the study has ``n_trials`` finished trials (resumable).
    ``worker_salt`` (a worker's id) decorrelates the samplers of parallel workers; ``overrides`` (``--set``
    strings) apply over the study's budget in every trial."""
    import optuna

    overrides = list(overrides)
    study = open_study(defn, storage_url, worker_salt)
    parent = parent_run_id or parent_run(params, defn)
    target = n_trials if n_trials is not None else defn.n_trials
    done = sum(t.state.is_finished() for t in study.trials)
    remaining = max(0, target - done)
    if remaining:
        study.optimize(lambda t: run_trial(defn, params, t, parent, overrides), n_trials=remaining,
                       timeout=timeout if timeout is not None else defn.timeout, catch=(Exception,),
                       callbacks=[optuna.study.MaxTrialsCallback(target, states=None)])
    return study


def run_study(defn: StudyDefinition, params: Params, storage_url: str, *, n_trials: int | None = None,
              timeout: float | None = None, workers: int = 1, overrides: Iterable[str] = (),
              params_file: str | None = None, parent_run_id: str | None = None, as_worker: bool = False) -> Any:
    """``mmfp study launch`` (``workers`` processes on this machine) or ``mmfp study worker`` (this process,
    ``as_worker``: one per machine on a shared storage). ``params`` are composed without ``overrides``."""
    overrides = list(overrides)
    trial_params(defn, params, {}, overrides)  # a bad --set key fails here, before any trial
    if as_worker or workers <= 1:
        return optimize(defn, params, storage_url, n_trials, timeout, parent_run_id,
                        worker_salt=worker_id() if as_worker else "", overrides=overrides)
    if storage_url.startswith("sqlite"):
        raise MMFPError("SQLite is not for parallel workers: pass --storage postgresql://... or journal:FILE")
    parent = parent_run(params, defn)
    open_study(defn, storage_url)  # create it once before the workers race
    cmd = [sys.executable, "-m", "mmfp.cli", "study", "worker", defn.name, "--storage", storage_url,
           "--parent-run", parent] + (["--params", params_file] if params_file else [])
    for o in overrides:
        cmd += ["--set", o]
    if n_trials is not None:
        cmd += ["--n-trials", str(n_trials)]
    if timeout is not None:
        cmd += ["--timeout", str(timeout)]
    procs = [subprocess.Popen(cmd) for _ in range(workers)]
    codes = [p.wait() for p in procs]
    if any(codes):
        raise MMFPError(f"a study worker failed (exit codes {codes})")
    return open_study(defn, storage_url)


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

