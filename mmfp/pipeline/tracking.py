"""MLflow bookkeeping: one experiment per task, one run per (method, seed, stage), with tags
``task, method, seed, stage, git_commit, params_hash, dvc_stage``.

Runs also carry MLflow's own tags, so that ``mlflow ui`` fills its source and version columns:
Every run also records the process that opened it (tags ``pid``, ``host`` and, where ``/proc`` tells it,
``pid_start``): a run that is still RUNNING although that process is gone (killed with SIGKILL, a machine that lost
power) is marked KILLED, with tag ``mmfp.end_reason``, by the next command that opens the store on the same host
(:func:`reap_orphaned_runs`, called by :func:`run` and the ``find_runs*`` helpers). A run ended by a signal is KILLED,
one ended by an error FAILED (tag ``mmfp.end_reason`` says which signal or error).

``mlflow.runName`` (a name saying what the run is, e.g. ``mmfp · pouring · seed 0 · latent flow``),
``mlflow.source.name`` (the entry point, e.g. ``mmfp train``), ``mlflow.source.type`` (``LOCAL``),
``mlflow.source.git.commit``, ``mlflow.user`` and, for nested runs, ``mlflow.parentRunId``. Experiments
(``<experiment_prefix>-<task>``) carry ``mlflow.experimentKind: custom_model_development``, without which
MLflow 3's UI opens them in its GenAI view; it is set on creation and added to an experiment found without it.

Default store: ``sqlite:///<repo>/mlflow.db`` (what ``mlflow ui`` run from the repo root finds); the
artifact root of each experiment is fixed at creation to ``<repo>/mlartifacts/<task>``: a relative
``mlflow.artifact_root`` resolves beside a local sqlite store (so a process run from another folder, e.g. a git
worktree pointed at the repo's store through ``$MLFLOW_TRACKING_URI``, still puts its artifacts beside the
store), else against the params folder.
"""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
from contextlib import contextmanager
from pathlib import Path
from typing import Any, Iterator, Mapping, Sequence

from mmfp.config import params_root
from mmfp.errors import MMFPError

END_REASON_TAG = "mmfp.end_reason"
DETACHED_TAG = "mmfp.detached"  # runs made by create_run: not tied to the process that made them


class Terminated(BaseException):
    """Raised (by the ``mmfp`` command's signal handler, or by training when Lightning saw a SIGTERM) when the
    process is asked to stop by ``signum`` (SIGTERM, SIGINT). A ``BaseException`` so that ``except Exception``
    blocks (Optuna's ``catch``, cleanup code) let it through, and not a ``KeyboardInterrupt``, which Lightning
    turns into ``sys.exit(1)``."""

    def __init__(self, signum: int) -> None:
        self.signum = int(signum)
        super().__init__(self.signal_name)

    @property
    def signal_name(self) -> str:
        try:
            return signal.Signals(self.signum).name
        except ValueError:
            return f"signal {self.signum}"

    @property
    def exit_code(self) -> int:
        return 128 + self.signum


def _process_start(pid: int) -> str | None:
    """The start time of process ``pid`` in clock ticks since boot (``/proc/<pid>/stat`` field 22), or ``None``."""
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return None
    try:
        return stat.rsplit(")", 1)[1].split()[19]
    except IndexError:
        return None


def process_tags() -> dict[str, str]:
    """``pid``, ``host`` and ``pid_start`` of this process (what orphan detection compares)."""
    tags = {"pid": str(os.getpid()), "host": socket.gethostname()}
    start = _process_start(os.getpid())
    if start is not None:
        tags["pid_start"] = start
    return tags


def process_alive(pid: int, start: str | None = None) -> bool:
    """Whether process ``pid`` on this host still runs (and, given ``start``, is the same process, not a reuse)."""
    if pid <= 0:
        return False
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        pass
    except OSError:
        return False
    if start is not None:
        now = _process_start(pid)
        if now is not None and now != start:
            return False
    return True


def reap_orphaned_runs(params: dict[str, Any], experiment: str) -> list[str]:
    """Mark KILLED the RUNNING runs of ``experiment`` opened on this host by a process that no longer exists
    (tag ``mmfp.end_reason``); their ids. Runs without a ``pid`` tag, made by :func:`create_run` (a study's parent
    run) or on another host are left alone."""
    mlflow = setup(params)
    host = socket.gethostname()
    try:
        runs = mlflow.search_runs([experiment], filter_string=f"attributes.status = 'RUNNING' and tags.host = '{host}'",
                                  output_format="list")
    except Exception:  # never let bookkeeping of other runs break this command
        return []
    reaped = []
    for r in runs:
        tags = r.data.tags
        if tags.get(DETACHED_TAG) == "1" or not tags.get("pid", "").isdigit():
            continue
        pid = int(tags["pid"])
        if process_alive(pid, tags.get("pid_start")):
            continue
        try:
            client = mlflow.MlflowClient()
            client.set_tag(r.info.run_id, END_REASON_TAG,
                           f"orphaned: process {pid} on {host} ended without closing the run "
                           f"(found by process {os.getpid()})")
            client.set_terminated(r.info.run_id, status="KILLED")
            reaped.append(r.info.run_id)
        except Exception:
            continue
    return reaped


def tracking_uri(params: dict[str, Any]) -> str:
    """``mlflow.tracking_uri`` from params (relative sqlite paths resolve against the params folder);
    ``$MLFLOW_TRACKING_URI`` wins when set."""
    env = os.environ.get("MLFLOW_TRACKING_URI")
    if env:
        return env
    uri = params.get("mlflow", {}).get("tracking_uri", "sqlite:///mlflow.db")
    if uri.startswith("sqlite:///") and not uri.startswith("sqlite:////"):
        rel = uri[len("sqlite:///") :]
        uri = "sqlite:///" + str((params_root(params) / rel).resolve())
    return uri


def artifact_root(params: dict[str, Any]) -> Path:
    """Folder holding the experiments' artifact roots. A relative ``mlflow.artifact_root`` sits beside the
    sqlite file when the store is one (``sqlite:////abs/mlflow.db`` -> ``/abs/mlartifacts``), else in the params
    folder."""
    root = Path(params.get("mlflow", {}).get("artifact_root", "mlartifacts"))
    if root.is_absolute():
        return root
    uri = tracking_uri(params)
    if uri.startswith("sqlite:///"):
        return (Path(uri[len("sqlite:///") :]).parent / root).resolve()
    return (params_root(params) / root).resolve()


def setup(params: dict[str, Any]):
    """Point MLflow at the configured store and return the module."""
    import logging

    import mlflow

    logging.getLogger("mlflow").setLevel(logging.WARNING)
    logging.getLogger("alembic").setLevel(logging.WARNING)
    uri = tracking_uri(params)
    mlflow.set_tracking_uri(uri)
    if uri.startswith("sqlite:///") and uri not in _INITIALISED:
        _initialise_sqlite_store(mlflow, Path(uri[len("sqlite:///") :]))
        _INITIALISED.add(uri)
    return mlflow


_INITIALISED: set[str] = set()


def _initialise_sqlite_store(mlflow, db: Path) -> None:
    """Create (or migrate) the sqlite store's schema under an exclusive file lock beside it: two processes opening a
    new ``mlflow.db`` at once (two study workers, parallel DVC stages) otherwise race in MLflow's alembic migrations
    ("Online migration expected to match one row ... 0 found") and one of them fails."""
    import fcntl

    db.parent.mkdir(parents=True, exist_ok=True)
    with open(db.with_name(db.name + ".lock"), "a") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        try:
            mlflow.MlflowClient().search_experiments(max_results=1)  # opens the store: schema created or migrated
        finally:
            fcntl.flock(lock, fcntl.LOCK_UN)


EXPERIMENT_KIND_TAG = "mlflow.experimentKind"
EXPERIMENT_KIND = "custom_model_development"  # MLflow 3's UI: the classic runs view, not the GenAI one


def experiment_name(params: Mapping[str, Any], task: str) -> str:
    """``<mlflow.experiment_prefix>-<task>`` (default ``mmfp-<task>``)."""
    return f"{params.get('mlflow', {}).get('experiment_prefix', 'mmfp')}-{task}"


def experiment_id(params: dict[str, Any], task: str) -> str:
    """The task's experiment, created (with its artifact root and kind tag) when missing; an existing one
    without the kind tag gets it."""
    mlflow = setup(params)
    name = experiment_name(params, task)
    exp = mlflow.get_experiment_by_name(name)
    if exp is None:
        location = (artifact_root(params) / task).as_uri()
        try:
            return mlflow.create_experiment(name, artifact_location=location, tags={EXPERIMENT_KIND_TAG: EXPERIMENT_KIND})
        except Exception:  # created concurrently by another process
            exp = mlflow.get_experiment_by_name(name)
            if exp is None:
                raise
    if exp.tags.get(EXPERIMENT_KIND_TAG) != EXPERIMENT_KIND:
        mlflow.MlflowClient().set_experiment_tag(exp.experiment_id, EXPERIMENT_KIND_TAG, EXPERIMENT_KIND)
    return exp.experiment_id


def runs_url_fragment(experiment: str) -> str:
    """The ``mlflow ui`` address of an experiment's runs table, after the server's root:
    ``#/experiments/<id>/runs`` (e.g. ``http://127.0.0.1:5000/#/experiments/1/runs``)."""
    return f"#/experiments/{experiment}/runs"


def runs_page(params: dict[str, Any], task: str) -> str:
    """:func:`runs_url_fragment` of the task's experiment (created when missing)."""
    return runs_url_fragment(experiment_id(params, task))


def git_commit(cwd: str | Path | None = None) -> str:
    try:
        out = subprocess.run(["git", "rev-parse", "HEAD"], capture_output=True, text=True, cwd=cwd, timeout=5)
        commit = out.stdout.strip() or "unknown"
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"], capture_output=True,
                               text=True, cwd=cwd, timeout=5).stdout.strip()
        return commit + ("-dirty" if dirty else "")
    except (OSError, subprocess.TimeoutExpired):
        return "unknown"


def entry_point(argv: Sequence[str] | None = None) -> str | None:
    """The ``mmfp`` command this process runs, e.g. ``mmfp train`` or ``mmfp study launch`` (at most two
    command words, no options or values); ``None`` when the process is not the ``mmfp`` CLI (a test, a notebook)."""
    argv = list(sys.argv if argv is None else argv)
    if not argv or not argv[0]:
        return None
    prog = Path(argv[0])
    cli_files = ("mmfp/cli.py", "mmfp/cli/__main__.py", "mmfp/cli/__init__.py")
    if prog.name not in ("mmfp", "mmfp.exe") and not prog.as_posix().endswith(cli_files):
        return None
    words: list[str] = []
    for arg in argv[1:]:
        if arg.startswith("-") or len(words) == 2:
            break
        words.append(arg)
    return " ".join(["mmfp", *words])


def run_name(task: str, method: str, seed: int | str, stage: str, extra_tags: Mapping[str, str] | None = None,
             detail: str | None = None) -> str:
    """What a run is, in words: ``mmfp · pouring · seed 0 · latent flow``, ``manifold · waving · seed 1``,
    ``evaluate · ddpm · toy2d · seed 2``, ``study mmfp-pouring · trial 12``, ``study mmfp-pouring``."""
    extra = dict(extra_tags or {})
    if stage == "study-trial":
        name = f"study {extra.get('study', '?')} · trial {extra.get('trial', '?')}"
    elif stage == "study":
        name = f"study {extra.get('study', '?')}"
    elif stage == "model":
        name = f"{method} · {task} · seed {seed}"
    elif stage == "manifold":
        name = f"manifold · {task} · seed {seed}"
    else:
        name = f"{stage} · {method} · {task} · seed {seed}"
    return f"{name} · {detail}" if detail else name


def _mlflow_context_tags() -> dict[str, str]:
    """MLflow's own run-context tags (user, source name and type, git) as ``mlflow.start_run`` would set them."""
    try:
        from mlflow.tracking.context.registry import resolve_tags

        return {k: str(v) for k, v in resolve_tags().items()}
    except Exception:  # an internal API: fall back to the essentials
        import getpass

        try:
            user = getpass.getuser()
        except Exception:
            user = "unknown"
        return {"mlflow.user": user, "mlflow.source.name": sys.argv[0] if sys.argv else "<console>",
                "mlflow.source.type": "LOCAL"}


def run_tags(params: dict[str, Any], task: str, method: str, seed: int | str, stage: str, params_hash: str,
             name: str, extra_tags: Mapping[str, str] | None = None, parent_run_id: str | None = None) -> dict[str, str]:
    """Every tag of a run: ours (``task, method, seed, stage, git_commit, params_hash, dvc_stage`` and
    ``extra_tags``) and MLflow's (``mlflow.runName``, ``mlflow.source.*``, ``mlflow.user``, ``mlflow.parentRunId``).

    ``mlflow.source.git.commit`` is the commit of the params folder's repository (MLflow itself would look at the
    repository of the running script, which need not be the project: e.g. a DVC experiment's copy)."""
    commit = git_commit(str(params_root(params)))
    tags = _mlflow_context_tags()
    clean = commit.removesuffix("-dirty")
    if clean != "unknown":
        if tags.get("mlflow.source.git.commit") != clean:  # MLflow's git tags describe another checkout
            tags.pop("mlflow.source.git.branch", None)
            tags.pop("mlflow.source.git.repoURL", None)
        tags["mlflow.source.git.commit"] = clean
    source = entry_point()
    if source:
        tags["mlflow.source.name"] = source
    tags.setdefault("mlflow.source.type", "LOCAL")
    tags["mlflow.runName"] = name
    tags.update({
        "task": task,
        "method": method,
        "seed": str(seed),
        "stage": stage,
        "git_commit": commit,
        "params_hash": params_hash,
        "dvc_stage": os.environ.get("DVC_STAGE", ""),
        **{k: str(v) for k, v in (extra_tags or {}).items()},
    })
    tags.update(process_tags())
    if parent_run_id:
        tags["mlflow.parentRunId"] = parent_run_id
    return tags


@contextmanager
def run(params: dict[str, Any], task: str, method: str, seed: int, stage: str, params_hash: str,
        extra_tags: dict[str, str] | None = None, parent_run_id: str | None = None,
        detail: str | None = None) -> Iterator[Any]:
    """Open a tagged MLflow run named by :func:`run_name` (``detail`` appended, e.g. ``latent flow``). A signal
    (:class:`Terminated`, ``KeyboardInterrupt``) ends it KILLED, any other exception FAILED, with the reason in tag
    ``mmfp.end_reason``; orphaned runs of this host are reaped first (:func:`reap_orphaned_runs`)."""
    mlflow = setup(params)
    exp = experiment_id(params, task)
    reap_orphaned_runs(params, exp)
    name = run_name(task, method, seed, stage, extra_tags, detail)
    tags = run_tags(params, task, method, seed, stage, params_hash, name, extra_tags, parent_run_id)
    active = mlflow.start_run(experiment_id=exp, run_name=name, tags=tags)
    try:
        yield active
    except BaseException as exc:
        _end_active_run(mlflow, active.info.run_id, exc)
        raise
    else:
        mlflow.end_run(status="FINISHED")


def end_reason(exc: BaseException) -> tuple[str, str]:
    """(MLflow status, one-line reason) for a run ended by ``exc``."""
    if isinstance(exc, Terminated):
        return "KILLED", f"terminated by {exc.signal_name}"
    if isinstance(exc, KeyboardInterrupt):
        return "KILLED", "terminated by SIGINT"
    if isinstance(exc, SystemExit):
        return ("FINISHED", "exit 0") if exc.code in (0, None) else ("FAILED", f"exit {exc.code}")
    line = (str(exc).strip().splitlines() or [""])[0][:480]
    return "FAILED", f"{type(exc).__name__}: {line}" if line else type(exc).__name__


def _end_active_run(mlflow, run_id: str, exc: BaseException) -> None:
    """End the active run with :func:`end_reason`'s status; a failure to record it must not hide ``exc``."""
    status, reason = end_reason(exc)
    try:
        mlflow.set_tag(END_REASON_TAG, reason)
    except Exception:
        pass
    try:
        mlflow.end_run(status=status)
    except Exception:
        try:
            mlflow.MlflowClient().set_terminated(run_id, status=status)
        except Exception:
            pass


def create_run(params: dict[str, Any], task: str, method: str, seed: int | str, stage: str, params_hash: str = "",
               extra_tags: dict[str, str] | None = None, parent_run_id: str | None = None) -> str:
    """Create a tagged run without making it this process's active run (e.g. a study's parent run, which
    worker processes nest their trials under); returns its id."""
    mlflow = setup(params)
    exp = experiment_id(params, task)
    name = run_name(task, method, seed, stage, extra_tags)
    tags = run_tags(params, task, method, seed, stage, params_hash, name, extra_tags, parent_run_id)
    tags[DETACHED_TAG] = "1"
    return mlflow.MlflowClient().create_run(exp, run_name=name, tags=tags).info.run_id


def find_runs(params: dict[str, Any], task: str, filters: dict[str, str]) -> list[Any]:
    """Finished runs of a task whose tags equal ``filters``, newest first."""
    mlflow = setup(params)
    exp = experiment_id(params, task)
    reap_orphaned_runs(params, exp)
    query = " and ".join([f"tags.{k} = '{v}'" for k, v in filters.items()] + ["attributes.status = 'FINISHED'"])
    return mlflow.search_runs([exp], filter_string=query, order_by=["attributes.start_time DESC"], output_format="list")


def get_run(params: dict[str, Any], run_id: str) -> Any:
    mlflow = setup(params)
    try:
        return mlflow.get_run(run_id)
    except Exception:
        raise MMFPError(f"run {run_id!r} not found in {tracking_uri(params)}; list runs with `mlflow ui`") from None


def download_checkpoint(params: dict[str, Any], run_id: str) -> Path:
    """Local path of the checkpoint logged by a run (``model/model.pt``)."""
    mlflow = setup(params)
    try:
        return Path(mlflow.artifacts.download_artifacts(run_id=run_id, artifact_path="model/model.pt"))
    except Exception:
        raise MMFPError(f"run {run_id} has no model/model.pt artifact; was it a training run?") from None


def find_runs_any_status(params: dict[str, Any], task: str, filters: dict[str, str]) -> list[Any]:
    """Runs of a task whose tags equal ``filters`` (any status), newest first."""
    mlflow = setup(params)
    exp = experiment_id(params, task)
    reap_orphaned_runs(params, exp)
    query = " and ".join(f"tags.{k} = '{v}'" for k, v in filters.items())
    return mlflow.search_runs([exp], filter_string=query, order_by=["attributes.start_time DESC"], output_format="list")
