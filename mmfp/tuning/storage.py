"""Where studies live: Optuna's journal file (default, kept in git), SQLite, or any RDB URL (PostgreSQL for
many workers and machines); opening, listing and copying studies."""

from __future__ import annotations

from pathlib import Path
from typing import Any, Mapping

from mmfp.errors import MMFPError
from mmfp.tuning.definitions import StudyDefinition

DEFAULT_STORAGE = "journal:studies/optuna.journal"


def resolve_storage(params: Mapping[str, Any], url: str | None = None) -> str:
    """``url`` if given, else params' ``study.storage`` with a relative file resolved against the params folder."""
    from mmfp.config import resolve_path

    if url:
        return url
    default = params.get("study", {}).get("storage", DEFAULT_STORAGE)
    if default.startswith("sqlite:///") and not default.startswith("sqlite:////"):
        default = "sqlite:///" + str(resolve_path(params, default[len("sqlite:///"):]).resolve())
    if default.startswith("journal:"):
        default = "journal:" + str(resolve_path(params, default[len("journal:"):]).resolve())
    return default


HEARTBEAT_INTERVAL = 30  # seconds between a running trial's heartbeats (params.yaml study.heartbeat_interval)
GRACE_PERIOD = 90  # seconds without one after which a RUNNING trial is stale (study.grace_period)


def heartbeat_settings(params: Mapping[str, Any]) -> dict[str, int]:
    """``{"heartbeat_interval": s, "grace_period": s}`` from params' ``study`` block (defaults 30 / 90)."""
    block = params.get("study", {}) or {}
    return {"heartbeat_interval": int(block.get("heartbeat_interval", HEARTBEAT_INTERVAL)),
            "grace_period": int(block.get("grace_period", GRACE_PERIOD))}


def retry_stale_trial(study: Any, trial: Any) -> None:
    """Stale-trial callback of every storage: enqueue the failed trial's params once more (user attr
    ``retry_of``: its number), so that the next trial of the study re-runs them. A retry is not retried again."""
    import warnings

    import optuna

    if "retry_of" in trial.user_attrs or not trial.params:
        return
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", optuna.exceptions.ExperimentalWarning)
        study.enqueue_trial(dict(trial.params), user_attrs={"retry_of": trial.number})


def _journal_storage_class():
    """Optuna's JournalStorage with heartbeats (Optuna 5 gives them to RDB storages only): a running trial's
    heartbeat is its system attr ``heartbeat`` (a Unix time, written every ``heartbeat_interval`` s by Optuna's
    heartbeat thread; ~100 bytes a line in the journal), and a RUNNING trial is stale when its last heartbeat
    (or, without one, its start) is older than ``grace_period`` s. The times are the workers' clocks: machines
    sharing a journal file need clocks within the grace period of each other."""
    import time

    import optuna
    from optuna.storages import JournalStorage
    from optuna.storages._heartbeat import BaseHeartbeat
    from optuna.trial import TrialState

    class HeartbeatJournalStorage(JournalStorage, BaseHeartbeat):
        def __init__(self, backend, heartbeat_interval: int, grace_period: int) -> None:
            super().__init__(backend)
            self._heartbeat_interval, self._grace_period = heartbeat_interval, grace_period

        def record_heartbeat(self, trial_id: int) -> None:
            try:
                self.set_trial_system_attr(trial_id, "heartbeat", time.time())
            except (optuna.exceptions.UpdateFinishedTrialError, KeyError):
                pass  # another process failed it as stale meanwhile; our tell will say so

        def _get_stale_trial_ids(self, study_id: int) -> list[int]:
            now = time.time()
            stale = []
            for t in self.get_all_trials(study_id, deepcopy=False, states=(TrialState.RUNNING,)):
                last = t.system_attrs.get("heartbeat")
                if last is None and t.datetime_start is not None:
                    last = t.datetime_start.timestamp()  # naive local time, as the journal replays it
                if last is None or now - float(last) > self._grace_period:
                    stale.append(t._trial_id)
            return stale

        def get_heartbeat_interval(self) -> int | None:
            return self._heartbeat_interval

        def get_heartbeat_stale_trial_callback(self):
            return retry_stale_trial

    return HeartbeatJournalStorage


def storage_for(url: str, heartbeat_interval: int = HEARTBEAT_INTERVAL, grace_period: int = GRACE_PERIOD):
    """An Optuna storage with heartbeats (RDB: Optuna's; journal: :func:`_journal_storage_class`): a trial
    whose worker stopped beating for ``grace_period`` s is failed, and retried once (:func:`retry_stale_trial`),
    before the next trial of the study starts. See also :mod:`mmfp.tuning.recovery`."""
    import optuna

    if url.startswith("journal:"):
        from optuna.storages.journal import JournalFileBackend

        Path(url[len("journal:"):]).parent.mkdir(parents=True, exist_ok=True)
        return _journal_storage_class()(JournalFileBackend(url[len("journal:"):]), heartbeat_interval, grace_period)
    if url.startswith("sqlite:///"):
        Path(url[len("sqlite:///"):]).parent.mkdir(parents=True, exist_ok=True)
    import warnings

    import sqlalchemy.exc

    hint = "use sqlite:///FILE.db, postgresql://USER@HOST:PORT/DB or journal:FILE"
    try:
        with warnings.catch_warnings():  # heartbeats are "experimental" in Optuna 5 (stable since 2.8 in practice)
            warnings.simplefilter("ignore", optuna.exceptions.ExperimentalWarning)
            return optuna.storages.RDBStorage(url, heartbeat_interval=heartbeat_interval, grace_period=grace_period,
                                              heartbeat_stale_trial_callback=retry_stale_trial)
    except sqlalchemy.exc.ArgumentError:
        raise MMFPError(f"storage URL {url!r} is not a database URL; {hint}") from None
    except sqlalchemy.exc.NoSuchModuleError:
        raise MMFPError(f"storage URL {url!r} names an unknown database dialect; {hint}") from None
    except ModuleNotFoundError as exc:
        raise MMFPError(f"storage URL {url!r} needs the Python package {exc.name!r}; pip install it") from None
    except (sqlalchemy.exc.OperationalError, ValueError) as exc:
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise MMFPError(f"cannot open storage {url!r}: {first}") from None


def storage_hash(url: str) -> str:
    """A short, stable id of a storage URL (the study's parent MLflow run is per storage, tag ``study_storage``)."""
    import hashlib

    return hashlib.sha256(url.encode()).hexdigest()[:12]


def study_summaries(url: str) -> list[tuple[str, int, float | None]]:
    """(name, number of trials, best value or None) of every study in a storage."""
    import optuna

    out = []
    for summary in optuna.get_all_study_summaries(storage=storage_for(url)):
        best = summary.best_trial.value if summary.best_trial is not None else None
        out.append((summary.study_name, summary.n_trials, best))
    return out


def copy_study(name: str, from_url: str, to_url: str) -> int:
    """Copy study ``name`` with all its trials from one storage to another; returns the number of trials.
    The target must not hold a study of that name (nothing is merged or overwritten)."""
    import optuna

    source, target = storage_for(from_url), storage_for(to_url)
    if name not in {s.study_name for s in optuna.get_all_study_summaries(storage=source)}:
        raise MMFPError(f"no study {name!r} in {from_url}; `mmfp study list --storage URL` shows what is there")
    if name in {s.study_name for s in optuna.get_all_study_summaries(storage=target)}:
        raise MMFPError(f"{to_url} already holds a study {name!r}; copy to another storage or delete it there first")
    optuna.copy_study(from_study_name=name, from_storage=source, to_storage=target)
    return len(optuna.load_study(study_name=name, storage=target).trials)


def sampler_seed(study_seed: int, n_trials_stored: int, worker_salt: str = "", study_name: str = "") -> int:
    """The sampler's seed for a process joining a study.

    A fresh study run by one process is seeded with the study's seed, mixed with the study's name when given,
    so that studies of one method family on different tasks do not draw the same random start-up trials
    (reproducible either way). A process that resumes a study, or one of several workers, gets a seed mixed
    with the number of trials already stored and its worker id: with one fixed seed, every resumed or parallel
    process would replay the same random start-up trials (observed: a resumed study re-ran an earlier
    trial's parameters exactly).
    """
    import zlib

    if n_trials_stored == 0 and not worker_salt:
        return zlib.crc32(f"{study_seed}:{study_name}".encode()) if study_name else int(study_seed)
    return zlib.crc32(f"{study_seed}:{n_trials_stored}:{worker_salt}{study_name}".encode())


def open_study(defn: StudyDefinition, storage_url: str, worker_salt: str = "", **heartbeat: int):
    """The study (created when absent) with a median pruner and a TPE sampler seeded by :func:`sampler_seed`;
    ``heartbeat``: :func:`heartbeat_settings` (default 30 / 90 s)."""
    import optuna

    kwargs = dict(study_name=defn.name, storage=storage_for(storage_url, **heartbeat), load_if_exists=True)
    if len(defn.directions) == 1:
        study = optuna.create_study(direction=defn.directions[0],
                                    pruner=optuna.pruners.MedianPruner(n_startup_trials=5, n_warmup_steps=5), **kwargs)
    else:
        study = optuna.create_study(directions=list(defn.directions), **kwargs)
    seed = sampler_seed(defn.seed, len(study.trials), worker_salt, defn.name)
    study.sampler = optuna.samplers.TPESampler(seed=seed, n_startup_trials=8)
    return study
