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


def storage_for(url: str):
    """An Optuna storage; RDB URLs get heartbeats so that a killed worker's trial is retried."""
    import optuna
    from optuna.storages import RetryHeartbeatStaleTrialCallback

    if url.startswith("journal:"):
        from optuna.storages.journal import JournalFileBackend

        Path(url[len("journal:"):]).parent.mkdir(parents=True, exist_ok=True)
        return optuna.storages.JournalStorage(JournalFileBackend(url[len("journal:"):]))
    if url.startswith("sqlite:///"):
        Path(url[len("sqlite:///"):]).parent.mkdir(parents=True, exist_ok=True)
    import warnings

    import sqlalchemy.exc

    hint = "use sqlite:///FILE.db, postgresql://USER@HOST:PORT/DB or journal:FILE"
    try:
        with warnings.catch_warnings():  # heartbeats are "experimental" in Optuna 5 (stable since 2.8 in practice)
            warnings.simplefilter("ignore", optuna.exceptions.ExperimentalWarning)
            return optuna.storages.RDBStorage(
                url, heartbeat_interval=30, grace_period=90,
                heartbeat_stale_trial_callback=RetryHeartbeatStaleTrialCallback(max_retry=1))
    except sqlalchemy.exc.ArgumentError:
        raise MMFPError(f"storage URL {url!r} is not a database URL; {hint}") from None
    except sqlalchemy.exc.NoSuchModuleError:
        raise MMFPError(f"storage URL {url!r} names an unknown database dialect; {hint}") from None
    except ModuleNotFoundError as exc:
        raise MMFPError(f"storage URL {url!r} needs the Python package {exc.name!r}; pip install it") from None
    except (sqlalchemy.exc.OperationalError, ValueError) as exc:
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise MMFPError(f"cannot open storage {url!r}: {first}") from None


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


def open_study(defn: StudyDefinition, storage_url: str, worker_salt: str = ""):
    """The study (created when absent) with a median pruner and a TPE sampler seeded by :func:`sampler_seed`."""
    import optuna

    kwargs = dict(study_name=defn.name, storage=storage_for(storage_url), load_if_exists=True)
    if len(defn.directions) == 1:
        study = optuna.create_study(direction=defn.directions[0],
                                    pruner=optuna.pruners.MedianPruner(n_startup_trials=5, n_warmup_steps=5), **kwargs)
    else:
        study = optuna.create_study(directions=list(defn.directions), **kwargs)
    seed = sampler_seed(defn.seed, len(study.trials), worker_salt, defn.name)
    study.sampler = optuna.samplers.TPESampler(seed=seed, n_startup_trials=8)
    return study
