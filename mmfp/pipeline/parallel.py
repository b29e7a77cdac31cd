"""``mmfp repro``: the DVC pipeline on every core, or on a Dask cluster, leaving what a serial ``dvc repro`` leaves.

DVC holds one lock per workspace, so stages that run at the same time need workspaces of their own. Each Dask
worker process makes one copy of the workspace (the files git sees, ``.git`` and DVC's config) whose DVC cache
is the main workspace's, and runs ``dvc repro <stage>`` there: the stage's upstream stages come back from DVC's
run-cache (their outputs are in the shared cache), the stage runs and DVC saves its run-cache entry. Dask starts
a stage once its upstream stages are done (their futures are its arguments); of the ready stages, a free
worker takes the one with the longest expected chain of work behind it (:mod:`mmfp.pipeline.priorities`). When
all have run, one ``dvc repro`` in the main workspace restores every stage from the run-cache: DVC itself writes
the outputs and ``dvc.lock``, as after a serial run (the stages are deterministic; ``tests/pipeline/test_parallel.py``).
Both kinds of ``dvc repro`` write ``dvc.lock`` once at their end, not after every stage
(:mod:`mmfp.pipeline.dvc_repro`).

Machines: workers started with ``dask worker tcp://HOST:8786`` on machines that see the workspace at the same
path (a shared filesystem) run stages just like local ones (``mmfp repro --scheduler tcp://HOST:8786``).
"""

from __future__ import annotations

import json
import os
import re
import resource
import shutil
import socket
import subprocess
import sys
import time
import uuid
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Iterable, Sequence

from mmfp.errors import MMFPError
from mmfp.pipeline.priorities import priorities

RUNS_DIR = Path(".dvc") / "tmp" / "mmfp-repro"  # per run: worker workspaces and stage logs (ignored by git and DVC)
RECORD = Path("artifacts") / "pipeline" / "stages.json"  # what the last `mmfp repro` ran: per stage wall and CPU
PASSED_ENV = ("HF_HUB_OFFLINE", "TRANSFORMERS_OFFLINE", "MMFP_POURING_DIR", "MMFP_PANDA_URDF", "MMFP_MODEL_CACHE",
              "MMFP_TEXT_CACHE", "MMFP_PROFILE", "MLFLOW_TRACKING_URI")


@dataclass
class RunContext:
    """What a worker needs to run stages of one ``mmfp repro``: the main workspace, its DVC cache, the run's
    folder and the environment every stage gets."""

    root: str
    cache_dir: str
    run_dir: str
    env: dict[str, str]
    forkserver: bool = True  # stage commands fork from a warm process per worker (mmfp/cli/forkserver.py)
    # {stage: the stages it depends on}: a worker keeps only a stage's upstream entries in its dvc.lock
    # (:func:`trim_lock`); empty: the worker's lock is left whole
    graph: dict[str, list[str]] = field(default_factory=dict)


@dataclass
class StageRecord:
    stage: str
    host: str
    pid: int
    wall_s: float
    cpu_s: float
    returncode: int
    log: str
    started: float = 0.0
    log_tail: str = ""


@dataclass
class ReproResult:
    stages: list[StageRecord] = field(default_factory=list)
    wall_s: float = 0.0
    final_wall_s: float = 0.0
    workers: int = 0
    failed: list[str] = field(default_factory=list)


# ---- the stage graph ------------------------------------------------------------------------------------------

def stage_graph(root: Path) -> tuple[dict[str, list[str]], set[str]]:
    """``{stage: [the stages it depends on]}`` of the workspace's ``dvc.yaml`` (matrix and foreach expanded), and
    the stages DVC keeps out of its run-cache: those with an uncached output that is neither a metric nor a plot
    (here the tables), so they are run by the closing ``dvc repro`` itself."""
    from dvc.repo import Repo

    with Repo(str(root)) as repo:
        graph = repo.index.graph
        name = {stage: getattr(stage, "name", None) or stage.addressing for stage in graph.nodes}
        local = {name[s] for s in graph.nodes
                 if any(not o.use_cache and not (o.is_metric or o.is_plot) for o in getattr(s, "outs", []))}
        return {name[s]: sorted(name[d] for d in graph.successors(s)) for s in graph.nodes}, local


def changed_stages(root: Path) -> set[str]:
    """Stages ``dvc status`` reports as changed (deps, outs or command)."""
    out = subprocess.run(["dvc", "status", "--json"], cwd=root, capture_output=True, text=True)
    if out.returncode != 0:
        raise MMFPError(f"dvc status failed in {root}: {_last_line(out.stderr)}")
    text = out.stdout.strip() or "{}"
    try:
        status = json.loads(text)
    except json.JSONDecodeError:
        raise MMFPError(f"dvc status printed no JSON in {root}: {_last_line(text)}") from None
    return {name.split(":")[-1] for name in status}


def stages_to_run(graph: dict[str, list[str]], changed: Iterable[str], targets: Sequence[str] = ()) -> list[str]:
    """The changed stages and everything downstream of them (within the targets' upstream closure when targets
    are given), in an order where every stage follows its upstream stages."""
    down: dict[str, set[str]] = {s: set() for s in graph}
    for s, ups in graph.items():
        for u in ups:
            down[u].add(s)
    todo: set[str] = set()
    stack = [s for s in changed if s in graph]
    while stack:
        s = stack.pop()
        if s not in todo:
            todo.add(s)
            stack.extend(down[s])
    if targets:
        unknown = [t for t in targets if t not in graph]
        if unknown:
            raise MMFPError(f"unknown stage {unknown[0]!r}; `dvc stage list` shows the stages")
        keep: set[str] = set()
        for t in targets:
            keep |= upstream_closure(graph, t)
        todo &= keep
    order: list[str] = []
    seen: set[str] = set()

    def visit(s: str) -> None:
        if s in seen:
            return
        seen.add(s)
        for u in graph[s]:
            visit(u)
        if s in todo:
            order.append(s)

    for s in sorted(graph):
        visit(s)
    return order


# ---- workspaces -----------------------------------------------------------------------------------------------

def copy_workspace(src: Path, dst: Path) -> None:
    """``dst``: the files git sees in ``src`` (tracked and untracked, not ignored), ``src``'s ``.git``, and DVC's
    config without its cache or temporary files."""
    listed = subprocess.run(["git", "ls-files", "-z", "--cached", "--others", "--exclude-standard"], cwd=src,
                            capture_output=True, check=True).stdout.decode().split("\0")
    dst.mkdir(parents=True, exist_ok=True)
    for rel in filter(None, listed):
        s = src / rel
        if not s.is_file():  # deleted in the working tree
            continue
        d = dst / rel
        d.parent.mkdir(parents=True, exist_ok=True)
        shutil.copy2(s, d)
    shutil.copytree(src / ".git", dst / ".git", symlinks=True, dirs_exist_ok=True)
    (dst / ".dvc").mkdir(exist_ok=True)
    for name in ("config", "config.local", ".gitignore"):
        if (src / ".dvc" / name).is_file():
            shutil.copy2(src / ".dvc" / name, dst / ".dvc" / name)


def dvc_cache_dir(root: Path) -> Path:
    out = subprocess.run(["dvc", "cache", "dir"], cwd=root, capture_output=True, text=True)
    if out.returncode != 0:
        raise MMFPError(f"`dvc cache dir` failed in {root}: {_last_line(out.stderr)}")
    return Path(out.stdout.strip()).resolve()


def _set_cache(workspace: Path, cache_dir: str) -> None:
    subprocess.run(["dvc", "config", "--local", "cache.dir", cache_dir], cwd=workspace, check=True,
                   capture_output=True)


_WORKSPACES: dict[str, Path] = {}  # run folder -> this worker process's workspace
_SERVERS: dict[str, str] = {}  # run folder -> this worker process's fork server socket


def worker_workspace(ctx: RunContext) -> Path:
    """This worker process's copy of the main workspace for the run (made on its first stage): the outputs that
    ``dvc.lock`` records are checked out from the shared cache, so unchanged stages stay unchanged."""
    if ctx.run_dir in _WORKSPACES:
        return _WORKSPACES[ctx.run_dir]
    ws = Path(ctx.run_dir) / f"ws-{_safe(socket.gethostname())}-{os.getpid()}"
    if ws.exists():
        shutil.rmtree(ws)
    copy_workspace(Path(ctx.root), ws)
    _set_cache(ws, ctx.cache_dir)
    subprocess.run(["dvc", "checkout", "-q"], cwd=ws, capture_output=True, env=_env(ctx))  # missing ones: rerun
    _WORKSPACES[ctx.run_dir] = ws
    if ctx.forkserver:
        import tempfile

        sock = str(Path(tempfile.mkdtemp(prefix="mmfp-fs-")) / "server.sock")  # short: AF_UNIX paths <= 107 bytes
        env = {k: v for k, v in _env(ctx).items() if k != FORKSERVER_ENV}
        if start_forkserver(sock, env, str(ws)) is not None:
            _SERVERS[ctx.run_dir] = sock
    return ws


# `dvc repro` with one dvc.lock write per run instead of one per stage (mmfp/pipeline/dvc_repro.py)
DVC_REPRO = (sys.executable, "-m", "mmfp.pipeline.dvc_repro")
FORKSERVER_ENV = "MMFP_FORKSERVER"  # read by the `mmfp` entry point (mmfp/cli/__init__.py)


def start_forkserver(path: str, env: dict[str, str], cwd: str, timeout: float = 120.0):
    """Start ``python -m mmfp.cli.forkserver path`` (a child of this process; it exits with it) and wait until
    it accepts; the Popen, or None (the stages then start fresh processes)."""
    proc = subprocess.Popen([sys.executable, "-m", "mmfp.cli.forkserver", path], env=env, cwd=cwd,
                            stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if Path(path).exists():
            return proc
        if proc.poll() is not None:
            return None
        time.sleep(0.1)
    proc.kill()
    return None


# Dask's nanny starts every worker with MALLOC_TRIM_THRESHOLD_=65536 (``distributed.nanny.pre-spawn-environ``), to
# hand freed memory back to the system. Setting it turns off glibc's adaptive mmap threshold: every buffer over
# 128 kB (most of a stage's tensors) is then a fresh mmap whose pages fault one by one on first touch. Pouring RFM's
# sampling took 8.0-9.6 s a text that way instead of 1.7-2.0 s, 59 of its 100 CPU seconds in the kernel. The stages
# (and the warm process they fork from) get glibc's own allocator settings back; their numbers do not change.
NANNY_ALLOCATOR_ENV = ("MALLOC_TRIM_THRESHOLD_",)

# Even glibc's defaults page-fault a lot here: its adaptive threshold sends a buffer to mmap until one of that size
# has been freed, and it hands the top of the heap back to the system whenever 128 kB or more is free there, so the
# sampler's and the optimiser's large temporaries keep faulting fresh pages in. The stages instead keep buffers up
# to 64 MB on the heap, grow it 64 MB at a time and give memory back only above 512 MB free (mallopt(3)): fewer
# page faults and less kernel time, the same numbers (tensor memory stays 64-byte aligned, PyTorch's own
# alignment). Measured in docs/benchmarks.md ("Allocator settings of the stages").
STAGE_ALLOCATOR_ENV = {
    "MALLOC_MMAP_THRESHOLD_": str(64 << 20),
    "MALLOC_TOP_PAD_": str(64 << 20),
    "MALLOC_TRIM_THRESHOLD_": str(512 << 20),
}


def _env(ctx: RunContext) -> dict[str, str]:
    """The environment of a worker's stage commands: this process's, with the stages' allocator settings
    (:data:`STAGE_ALLOCATOR_ENV`) in place of the nanny's (:data:`NANNY_ALLOCATOR_ENV`), plus the run's
    (:attr:`RunContext.env`)."""
    env = {k: v for k, v in os.environ.items() if k not in NANNY_ALLOCATOR_ENV}
    env.update(STAGE_ALLOCATOR_ENV)
    env.update(ctx.env)
    if ctx.run_dir in _SERVERS:
        env[FORKSERVER_ENV] = _SERVERS[ctx.run_dir]
    return env


def _safe(name: str) -> str:
    return re.sub(r"[^A-Za-z0-9_.-]+", "_", name)


def _last_line(text: str) -> str:
    lines = [ln for ln in (text or "").strip().splitlines() if ln.strip()]
    return lines[-1] if lines else "(no output)"


# ---- one stage, on a worker ------------------------------------------------------------------------------------

def upstream_closure(graph: dict[str, list[str]], stage: str) -> set[str]:
    """``stage`` and every stage it depends on, directly or not."""
    keep: set[str] = set()
    stack = [stage]
    while stack:
        s = stack.pop()
        if s not in keep:
            keep.add(s)
            stack.extend(graph.get(s, ()))
    return keep


_LOCK_ENTRY = re.compile(r"(?m)^(?=  \S)")  # an entry of ``stages:`` starts on a line indented by two spaces


def trim_lock(lock: Path, keep: set[str]) -> bool:
    """Drop the entries of stages outside ``keep`` from a worker workspace's ``dvc.lock``, as text (the kept
    entries stay byte for byte); whether it was rewritten.

    Why: a worker's lock file gathers an entry for every stage it ran or restored, and each ``dvc repro`` parses
    it three times and rewrites it once with ruamel's YAML loaders: with the full pipeline's 143 kB that was about
    2.5 s of DVC's own time per stage, against 0.3 s for the few entries of one stage's upstream chain. ``dvc repro
    <stage>`` reads only the entries of that chain (an entry it misses is restored from the run-cache and written
    again), and the worker's lock file is not kept: the closing ``dvc repro`` writes the workspace's own. A file of
    another shape is left as it is."""
    if not lock.is_file():
        return False
    text = lock.read_text(encoding="utf-8")
    head, sep, body = text.partition("\nstages:\n")
    if not sep:
        return False
    kept, dropped = [], 0
    for entry in _LOCK_ENTRY.split(body):
        if not entry:
            continue
        first = entry.split("\n", 1)[0].strip()
        if not first.endswith(":"):
            return False  # not a block mapping of stage names: leave the file to DVC
        if first[:-1].strip("'\"") in keep:
            kept.append(entry)
        else:
            dropped += 1
    if not dropped:
        return False
    tmp = lock.with_name(lock.name + ".trim")
    tmp.write_text(head + sep + "".join(kept), encoding="utf-8")
    tmp.replace(lock)
    return True


def run_stage(stage: str, ctx: RunContext, *upstream: StageRecord) -> StageRecord:
    """``dvc repro <stage>`` in this worker's workspace (its upstream stages are restored from the run-cache).
    Raises when an upstream stage failed or this one fails, so that Dask skips what depends on it."""
    failed = [u.stage for u in upstream if u.returncode != 0]
    if failed:
        raise MMFPError(f"{stage}: upstream stage {failed[0]} failed")
    ws = worker_workspace(ctx)
    if ctx.graph:
        trim_lock(ws / "dvc.lock", upstream_closure(ctx.graph, stage))
    log = Path(ctx.run_dir) / "logs" / f"{_safe(stage)}.log"
    log.parent.mkdir(parents=True, exist_ok=True)
    cpu_log = log.with_suffix(".cpu")
    cpu_log.unlink(missing_ok=True)
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    started = time.time()
    t0 = time.perf_counter()
    env = {**_env(ctx), "MMFP_CPU_LOG": str(cpu_log)}
    with open(log, "w") as fh:
        returncode = _dvc_repro(stage, ws, env, fh)
    wall = time.perf_counter() - t0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    if cpu_log.is_file():  # processes forked by the fork server: their CPU is not this process's children's
        cpu += sum(float(x) for x in cpu_log.read_text().split() if x.strip())
    tail = "\n".join(log.read_text(errors="replace").splitlines()[-20:])
    record = StageRecord(stage, socket.gethostname(), os.getpid(), wall, cpu, returncode, str(log), started, tail)
    if returncode != 0:
        raise StageFailed(record)
    return record


def _dvc_repro(stage: str, ws: Path, env: dict[str, str], log) -> int:
    """``dvc repro <stage>`` in workspace ``ws`` with output to the open file ``log``: forked from the worker's warm
    process when it has one (DVC's imports done once per worker, not once per stage), else a fresh process. Its
    exit status."""
    server = env.get(FORKSERVER_ENV)
    if server:
        from mmfp.pipeline.forkclient import run_dvc_repro

        log.flush()
        code = run_dvc_repro(server, [stage], str(ws), env, log.fileno())
        if code is not None:
            return code
    return subprocess.run([*DVC_REPRO, stage], cwd=ws, stdout=log, stderr=subprocess.STDOUT, env=env).returncode


def prepare_worker(ctx: RunContext) -> str:
    """Make this worker's workspace and warm process now (a task of its own at the start of a run), not inside
    its first stage: the workers get ready together, while the first stage runs."""
    worker_workspace(ctx)
    return f"{socket.gethostname()}:{os.getpid()}"


def warm_up(client, ctx: RunContext, priority: float) -> list:
    """One :func:`prepare_worker` task pinned to each worker, ahead of every stage (not waited for: a worker whose
    preparation fails prepares again in its first stage, which then reports the error). The caller keeps the
    futures until the run ends: Dask may cancel a task whose futures are all released."""
    workers = list(client.scheduler_info(n_workers=-1)["workers"])
    return [client.submit(prepare_worker, ctx, workers=[w], allow_other_workers=False, pure=False,
                          priority=priority, key=f"prepare-{_safe(w)}-{uuid.uuid4().hex[:6]}") for w in workers]


def closing_repro(root: str, targets: list[str], ctx: RunContext) -> tuple[int, str, str, float]:
    """The closing ``dvc repro`` in the main workspace ``root`` (every stage restored from the run-cache, the
    uncached ones run): its exit status, stdout, stderr and wall seconds. On a worker, its stage commands fork
    from the worker's warm process."""
    t0 = time.perf_counter()
    proc = subprocess.run([*DVC_REPRO, *targets], cwd=root, capture_output=True, text=True, env=_env(ctx))
    return proc.returncode, proc.stdout, proc.stderr, time.perf_counter() - t0


def _closing_on_a_worker(client, root: Path, targets: Sequence[str], ctx: RunContext):
    """:func:`closing_repro` run by a local worker; ``None`` when that fails (it is then run here)."""
    try:
        return client.submit(closing_repro, str(root), list(targets), ctx, pure=False,
                             key=f"closing-repro-{uuid.uuid4().hex[:6]}").result()
    except Exception:  # noqa: BLE001 - a lost worker: the closing repro runs in this process instead
        return None


class StageFailed(MMFPError):
    def __init__(self, record: StageRecord) -> None:
        super().__init__(f"stage {record.stage} failed (exit {record.returncode}); its log: {record.log}")
        self.record = record


# ---- the whole run, on the client --------------------------------------------------------------------------------

# The local cluster's own bookkeeping, turned down. Dask's defaults sample each worker's stack every 10 ms (for a
# dashboard this cluster does not serve), read system metrics every 0.5 s and tick every 20 ms: idle, two workers
# and this process took 3.0 + 2.9 + 3.7 % of a core, and about 5 % each during a run; with these settings
# 0.3 + 0.3 + 0.75 %. A cluster given by address keeps its own settings.
QUIET_CLUSTER = {
    "distributed.worker.profile.enabled": False,
    "distributed.admin.system-monitor.interval": "10s",
    "distributed.admin.tick.interval": "500ms",
}


def _client(jobs: int, scheduler: str | None):
    import dask
    from dask.distributed import Client, LocalCluster

    if scheduler:
        return Client(scheduler, timeout=30), None
    dask.config.set(QUIET_CLUSTER)  # before the cluster starts: its nannies hand the config to their workers
    cluster = LocalCluster(n_workers=jobs, threads_per_worker=1, processes=True, dashboard_address=None,
                           memory_limit=0, silence_logs=40)
    return Client(cluster), cluster


def run_context(root: Path, params: dict[str, Any]) -> RunContext:
    """The shared cache, a fresh run folder, and the environment that points every worker's stages at the main
    workspace's MLflow store, pouring data and text-embedding cache."""
    from mmfp.config import resolve_path
    from mmfp.pipeline.tracking import tracking_uri

    env = {k: os.environ[k] for k in PASSED_ENV if k in os.environ}
    env.setdefault("HF_HUB_OFFLINE", "1")
    env.setdefault("MLFLOW_TRACKING_URI", tracking_uri(params))
    env.setdefault("MMFP_POURING_DIR", str(resolve_path(params, params["tasks"]["pouring"]["data_dir"]).resolve()))
    cache = params.get("text", {}).get("cache_dir")
    if cache:
        env.setdefault("MMFP_TEXT_CACHE", str(resolve_path(params, cache).resolve()))
    run_dir = (root / RUNS_DIR / time.strftime("%Y%m%d-%H%M%S-")).as_posix() + uuid.uuid4().hex[:6]
    return RunContext(str(root), str(dvc_cache_dir(root)), run_dir, env)


def stage_time_records(root: Path, params: dict[str, Any]) -> list[Path]:
    """The stage records whose wall times rank the stages (:mod:`mmfp.pipeline.priorities`): the committed one
    named by ``pipeline.stage_times`` (relative to the workspace), then this workspace's last run, which wins."""
    named = params.get("pipeline", {}).get("stage_times")
    if named and not (root / named).is_file():
        print(f"mmfp: warning: pipeline.stage_times {named} not found; stages are ordered by what earlier runs of "
              "this workspace recorded, else by chain length", file=sys.stderr)
    return ([root / named] if named else []) + [root / RECORD]


def repro(root: Path, params: dict[str, Any], jobs: int, scheduler: str | None = None,
          targets: Sequence[str] = (), keep_workspaces: bool = False, progress: bool = True,
          forkserver: bool = True) -> ReproResult:
    """Run the stale stages of ``root``'s pipeline on ``jobs`` local worker processes (or the Dask cluster at
    ``scheduler``), then ``dvc repro`` in ``root`` (everything restored from the run-cache)."""
    from dask.distributed import as_completed

    root = root.resolve()
    t_start = time.perf_counter()
    graph, local = stage_graph(root)
    order = [s for s in stages_to_run(graph, changed_stages(root), targets) if s not in local]
    result = ReproResult()
    final: tuple[int, str, str, float] | None = None
    ctx = run_context(root, params)
    ctx.forkserver = forkserver
    ctx.graph = graph
    Path(ctx.run_dir).mkdir(parents=True, exist_ok=True)
    if order:
        client, cluster = _client(jobs, scheduler)
        try:
            result.workers = len(client.scheduler_info(n_workers=-1)["workers"])
            futures = {}
            rank = priorities(graph, order, stage_time_records(root, params))
            warming = warm_up(client, ctx, priority=max(rank.values()) + 1)  # held: Dask drops a released task
            for stage in order:  # a free worker takes the ready stage with the longest expected chain behind it
                ups = [futures[u] for u in graph[stage] if u in futures]
                futures[stage] = client.submit(run_stage, stage, ctx, *ups, key=f"stage-{_safe(stage)}-{uuid.uuid4().hex[:6]}",
                                               pure=False, retries=0, priority=rank[stage])
            names = {f.key: s for s, f in futures.items()}
            done = 0
            for fut in as_completed(list(futures.values())):
                done += 1
                stage = names[fut.key]
                if fut.status == "finished":
                    rec = fut.result()
                    result.stages.append(rec)
                    line = f"[{done}/{len(order)}] {stage}  {rec.wall_s:.1f} s on {rec.host}:{rec.pid}"
                else:
                    exc = fut.exception()
                    result.failed.append(stage)
                    if isinstance(exc, StageFailed):
                        result.stages.append(exc.record)
                    line = f"[{done}/{len(order)}] {stage}  FAILED: {exc}"
                if progress:
                    print(line, flush=True)
                if result.stages and result.stages[-1].stage == stage:  # kept as it goes: a stopped run still tells
                    with open(Path(ctx.run_dir) / "stages.jsonl", "a") as fh:
                        fh.write(json.dumps(asdict(result.stages[-1])) + "\n")
            if not result.failed and cluster is not None:  # on a local worker: the tables fork from its warm process
                final = _closing_on_a_worker(client, root, targets, ctx)
            del warming
        finally:
            client.close()
            if cluster is not None:
                cluster.close()
    if not result.failed:
        if final is None:
            final = closing_repro(str(root), list(targets), ctx)
        returncode, stdout, stderr, result.final_wall_s = final
        if returncode != 0:
            raise MMFPError(f"the final `dvc repro` in {root} failed: {_last_line(stderr or stdout)}")
        reran = [s for s in re.findall(r"Running stage '([^']+)'", stdout) if s in set(order)]
        if reran and progress:
            print(f"mmfp: warning: the final dvc repro ran {len(reran)} stage(s) itself ({', '.join(reran[:3])}"
                  f"{', ...' if len(reran) > 3 else ''}): their run-cache entries were missing", file=sys.stderr)
    result.wall_s = time.perf_counter() - t_start
    write_record(root, result, jobs, scheduler)
    if not keep_workspaces:
        for ws in Path(ctx.run_dir).glob("ws-*"):
            shutil.rmtree(ws, ignore_errors=True)
    return result


def write_record(root: Path, result: ReproResult, jobs: int, scheduler: str | None) -> Path:
    """``artifacts/pipeline/stages.json``: every stage this run executed, with host, wall and CPU seconds."""
    path = root / RECORD
    path.parent.mkdir(parents=True, exist_ok=True)
    blob = {"wall_s": result.wall_s, "final_dvc_repro_s": result.final_wall_s, "workers": result.workers,
            "jobs": jobs, "scheduler": scheduler or "local", "cpu_count": os.cpu_count(), "failed": result.failed,
            "stages": [asdict(r) for r in sorted(result.stages, key=lambda r: r.started)]}
    tmp = path.with_suffix(".tmp")
    tmp.write_text(json.dumps(blob, indent=1))
    tmp.replace(path)
    return path
