"""A warm ``mmfp`` for pipeline stages: imports once, forks per command.

A stage command spends about 6 s importing torch, Lightning (which imports torchmetrics, transformers and
scipy), MLflow (and its SQL store, another 2.5 s) and sentence-transformers before it does any work; the pipeline
has ~145 stages. ``mmfp repro`` starts one server per worker (``python -m mmfp.cli.forkserver SOCKET``,
:mod:`mmfp.pipeline.parallel`); it imports all of that once, and every ``mmfp`` command that finds
``$MMFP_FORKSERVER`` set sends its request there and the server forks a child that runs it (milliseconds).

The same server runs each stage's ``dvc repro`` (:func:`mmfp.pipeline.forkclient.run_dvc_repro`, used by
``mmfp repro``): DVC and the modules its ``repro`` loads are imported here too (about 0.6 s a stage otherwise,
before DVC does any work), and the stage command that DVC then starts is itself forked from this server.

Protocol (a Unix socket): the client sends its stdin, stdout and stderr file descriptors (SCM_RIGHTS) with one
length-prefixed JSON message ``{argv, cwd, env, entry}``; the server forks; the child takes over the descriptors,
the folder and the environment, sends its pid, runs ``entry`` on ``argv`` (``mmfp``: ``mmfp.cli``; ``dvc-repro``:
:mod:`mmfp.pipeline.dvc_repro`), sends its exit status and exits. The ``mmfp`` client passes SIGTERM / SIGINT on
to the child. When no server answers, the client runs the command itself.

Fork safety: the server only imports (it runs no tensor operation, so no OpenMP pool exists to be copied, and no
MLflow store or thread is open); each child sets its thread count and seeds as a fresh process does. Stage
outputs are the same as from fresh processes (``tests/pipeline/test_parallel.py`` compares ``dvc.lock``).
"""

from __future__ import annotations

import gc
import json
import os
import signal
import socket
import sys

from mmfp.pipeline.forkclient import HEADER, request, send_message

ENV = "MMFP_FORKSERVER"
PRELOAD = ("torch", "lightning.pytorch", "mlflow", "mlflow.store.tracking.sqlalchemy_store",
           "mlflow.store.model_registry.sqlalchemy_store", "sentence_transformers", "matplotlib.pyplot", "pinocchio",
           "mmfp.cli", "mmfp.pipeline.runner", "mmfp.pipeline.inference", "mmfp.pipeline.tracking",
           "mmfp.methods.registry", "mmfp.evaluation.protocol", "mmfp.evaluation.classifiers", "mmfp.tasks",
           "mmfp.text.encoder", "mmfp.reporting.tables", "mmfp.cli.figures")
# what a stage's `dvc repro` imports (DVC's command line imports every command's module; the rest load lazily)
PRELOAD_DVC = ("dvc.cli", "dvc.cli.parser", "dvc.repo", "dvc.repo.reproduce", "dvc.repo.index", "dvc.repo.graph",
               "dvc.repo.stage", "dvc.repo.plots", "dvc.repo.metrics", "dvc.repo.params", "dvc.repo.artifacts",
               "dvc.repo.datasets", "dvc.repo.open_repo", "dvc.repo.trie", "dvc.stage.cache", "dvc.dvcfile",
               "dvc.cachemgr", "dvc.data_cloud", "dvc.lock", "dvc.rwlock", "dvc.analytics", "dvc.utils.strictyaml",
               "dvc_data.index", "scmrepo.git", "scmrepo.git.backend.dulwich", "scmrepo.noscm", "dulwich.ignore",
               "dulwich.worktree", "configobj", "ruamel.yaml", "networkx", "pathspec", "platformdirs", "dvc_render",
               "sqltrie", "diskcache", "flufl.lock", "zc.lockfile", "mmfp.pipeline.dvc_repro")
ENTRIES = ("mmfp", "dvc-repro")
# ---- client ---------------------------------------------------------------------------------------------------

def run_remote(argv: list[str], path: str) -> int | None:
    """Run ``mmfp argv`` in the server at ``path``; its exit status, or None when no server answers."""

    def forward_signals(child: int) -> None:
        def forward(signum, frame):
            try:
                os.kill(child, signum)
            except ProcessLookupError:
                pass

        for sig in (signal.SIGTERM, signal.SIGINT):
            signal.signal(sig, forward)

    return request(path, argv, os.getcwd(), dict(os.environ), [0, 1, 2], on_start=forward_signals)


# ---- server ---------------------------------------------------------------------------------------------------

def preload() -> None:
    import importlib
    import logging

    os.environ.setdefault("MPLBACKEND", "Agg")
    for name in (*PRELOAD, *PRELOAD_DVC):
        try:
            importlib.import_module(name)
        except Exception:  # noqa: BLE001 - an optional module missing only costs its import in the child
            continue
    try:  # MLflow's ORM classes, configured once here (0.7 s a process): pure Python, no database is opened
        import sqlalchemy.orm

        sqlalchemy.orm.configure_mappers()
    except Exception:  # noqa: BLE001 - the child configures them itself
        pass
    logging.shutdown()


def serve(path: str) -> None:
    """Import, then accept requests at ``path`` until the parent process goes away."""
    parent = os.getppid()
    gc.disable()  # no collection while importing: it leaves holes in pages that the children share
    preload()
    # the imported objects (about 770,000) move to a generation no collection visits: a child's full collection
    # otherwise walked them all (0.4-0.5 s, once or more a stage) and wrote to each one's header, copying the
    # pages it shares with this process (Python's gc docs: gc.freeze before fork for pre-fork servers)
    gc.freeze()
    sys.stdout.flush()
    sys.stderr.flush()
    signal.signal(signal.SIGCHLD, signal.SIG_IGN)  # children are reaped by the kernel
    srv = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    tmp = path + ".tmp"
    if os.path.exists(tmp):
        os.unlink(tmp)
    srv.bind(tmp)
    srv.listen(64)
    os.replace(tmp, path)  # the socket appears once it accepts
    srv.settimeout(2.0)
    while os.getppid() == parent:
        try:
            conn, _ = srv.accept()
        except socket.timeout:
            continue
        conn.settimeout(None)
        try:
            data, fds, _, _ = socket.recv_fds(conn, 1 << 22, 3)
        except OSError:
            conn.close()
            continue
        pid = os.fork()
        if pid == 0:
            srv.close()
            _child(conn, data, fds)  # never returns
        for fd in fds:
            os.close(fd)
        conn.close()
    srv.close()
    try:
        os.unlink(path)
    except FileNotFoundError:
        pass


def _child(conn: socket.socket, data: bytes, fds: list[int]) -> None:
    gc.enable()
    code = 1
    try:
        size = HEADER.unpack(data[: HEADER.size])[0]
        body = data[HEADER.size :]
        while len(body) < size:
            more = conn.recv(size - len(body))
            if not more:
                raise OSError("truncated request")
            body += more
        req = json.loads(body)
        for target, fd in enumerate(fds):
            os.dup2(fd, target)
            os.close(fd)
        os.chdir(req["cwd"])
        os.environ.clear()
        os.environ.update(req["env"])
        entry = req.get("entry", "mmfp")
        if entry not in ENTRIES:
            raise ValueError(f"unknown entry {entry!r}")
        if entry == "mmfp":
            os.environ.pop(ENV, None)  # a `dvc repro` child keeps it: the stage command it starts forks from here
        for sig in (signal.SIGCHLD, signal.SIGTERM, signal.SIGINT):
            signal.signal(sig, signal.SIG_DFL)
        _terminate_with_parent()
        send_message(conn, {"pid": os.getpid()})
        if entry == "mmfp":
            from mmfp.cli import main
        else:
            from mmfp.pipeline.dvc_repro import main

        sys.argv = [entry, *req["argv"]]
        try:
            code = int(main(req["argv"]) or 0)
        except SystemExit as exc:
            code = exc.code if isinstance(exc.code, int) else (0 if exc.code is None else 1)
    except BaseException as exc:  # noqa: BLE001 - reported to the client as a failure
        print(f"mmfp: forked command failed: {type(exc).__name__}: {exc}", file=sys.stderr)
        code = 1
    finally:
        try:
            sys.stdout.flush()
            sys.stderr.flush()
        except Exception:  # noqa: BLE001
            pass
        _log_cpu()
        try:
            send_message(conn, {"exit": code})
        except OSError:
            pass
        os._exit(code)


def _terminate_with_parent() -> None:
    """SIGTERM this child when the server exits (Linux ``PR_SET_PDEATHSIG``): a stopped ``mmfp repro`` stops its
    running stages too (each closes its MLflow run as KILLED and keeps its resume file)."""
    try:
        import ctypes

        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(1, signal.SIGTERM, 0, 0, 0)  # PR_SET_PDEATHSIG = 1
    except (OSError, AttributeError):
        pass


CPU_LOG_ENV = "MMFP_CPU_LOG"


def _log_cpu() -> None:
    """Append this child's CPU seconds (its own and its children's) to ``$MMFP_CPU_LOG``: it is not a child of
    the process that started the command, whose ``RUSAGE_CHILDREN`` therefore misses it."""
    path = os.environ.get(CPU_LOG_ENV)
    if not path:
        return
    import resource

    total = 0.0
    for who in (resource.RUSAGE_SELF, resource.RUSAGE_CHILDREN):
        u = resource.getrusage(who)
        total += u.ru_utime + u.ru_stime
    try:
        with open(path, "a") as fh:
            fh.write(f"{total:.3f}\n")
    except OSError:
        pass


if __name__ == "__main__":
    serve(sys.argv[1])
