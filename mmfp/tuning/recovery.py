"""Orphaned trials: a trial left RUNNING by a worker that died (SIGKILL, a lost machine, a power cut).

Two rules, on every storage, applied when ``launch`` or ``worker`` starts and while a process waits for other
workers' trials (:func:`recover_orphans`):

* a RUNNING trial whose worker (user attr ``worker``, ``host:pid``) ran on this host and whose process is
  gone is failed at once (user attr ``orphaned`` says why);
* a RUNNING trial whose heartbeat is older than ``study.grace_period`` is failed (any host: Optuna's
  heartbeats on RDB storages, ours on the journal, see :func:`mmfp.tuning.storage.storage_for`); Optuna also
  applies this rule before each trial. So is one that started more than ``grace_period`` ago and never
  recorded its worker (a trial copied from another storage, or written by older code: RDB storages keep no
  heartbeat for it).

A failed orphan is retried once (:func:`mmfp.tuning.storage.retry_stale_trial`: its params enqueued, user
attr ``retry_of``), and never counts toward the study's ``n_trials`` (:mod:`mmfp.tuning.orchestration`).
"""

from __future__ import annotations

import os
import socket
import warnings
from datetime import datetime
from typing import Any

from mmfp.tuning.objective import worker_id
from mmfp.tuning.storage import GRACE_PERIOD, retry_stale_trial


def process_gone(pid: int) -> bool:
    """Whether no live process has this pid on this host (a zombie, killed but not reaped, is gone)."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return True
    except PermissionError:
        return False  # alive, another user's
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().rsplit(")", 1)[1].split()[0] in ("Z", "X")
    except (OSError, IndexError):
        return False


def dead_local_worker(worker: str | None) -> bool:
    """Whether ``host:pid`` names a process of this host that is gone (this process itself is alive)."""
    if not worker or ":" not in worker:
        return False
    host, _, pid = worker.rpartition(":")
    if host != socket.gethostname() or not pid.isdigit() or int(pid) == os.getpid():
        return False
    return process_gone(int(pid))


def _fail(study: Any, trial: Any, reason: str | None) -> bool:
    """Fail one RUNNING trial; False when another process finished or failed it first."""
    import optuna
    from optuna.trial import TrialState

    storage = study._storage
    try:
        if reason:
            storage.set_trial_user_attr(trial._trial_id, "orphaned", reason)
        return bool(storage.set_trial_state_values(trial._trial_id, state=TrialState.FAIL))
    except optuna.exceptions.UpdateFinishedTrialError:
        return False


def _orphan_reason(trial: Any, grace_period: float) -> str | None:
    worker = trial.user_attrs.get("worker")
    if worker is not None:
        return f"worker {worker} is gone" if dead_local_worker(worker) else None
    started = trial.datetime_start
    if started is not None and (datetime.now() - started).total_seconds() > grace_period:
        return f"no worker recorded in {grace_period:g} s"
    return None


def recover_orphans(study: Any, grace_period: float = GRACE_PERIOD) -> list[int]:
    """Fail (and retry once) the study's orphaned trials (see the module docstring); their numbers."""
    import optuna
    from optuna.trial import TrialState

    def running() -> dict[int, Any]:
        return {t.number: t for t in study.get_trials(deepcopy=False, states=(TrialState.RUNNING,))}

    failed = []
    for number, trial in running().items():
        reason = _orphan_reason(trial, grace_period)
        if reason and _fail(study, trial, reason):
            retry_stale_trial(study, study._storage.get_trial(trial._trial_id))
            failed.append(number)
    before = running()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", optuna.exceptions.ExperimentalWarning)
        optuna.storages.fail_stale_trials(study)  # heartbeats; retries through the storage's callback
    after = running()
    failed += [n for n in before if n not in after and study.trials[n].state == TrialState.FAIL]
    return sorted(failed)


def fail_own_running(study: Any) -> list[int]:
    """Fail the RUNNING trials of this process (it is stopping: SIGTERM, an error outside the objective)."""
    from optuna.trial import TrialState

    me = worker_id()
    out = []
    for trial in study.get_trials(deepcopy=False, states=(TrialState.RUNNING,)):
        if trial.user_attrs.get("worker") == me and _fail(study, trial, f"worker {me} stopped"):
            retry_stale_trial(study, study._storage.get_trial(trial._trial_id))
            out.append(trial.number)
    return out
