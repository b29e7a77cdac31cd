"""``mmfp repro`` on every core and on a Dask cluster, the quick check's isolation, and a DVC remote round trip: each
in throw-away copies of the repository on the tiny profile, compared with a serial ``dvc repro`` (slow tier)."""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest
import yaml

from mmfp.config import REPO_ROOT
from mmfp.pipeline import parallel
from mmfp.pipeline.parallel import stages_to_run

BIN = Path(sys.executable).parent
# a small pipeline that still has every kind of stage: data, embed, classifier, manifold, one- and two-stage
# training and evaluation, report, figures, on an R^n task and on SE(3)
PIPELINE = {"tasks": ["toy2d", "pouring"], "models": ["toy2d/ddpm", "pouring/tcvae"],
            "latent_models": ["toy2d/mmfp", "pouring/mmfp"]}
GIT = ["git", "-c", "user.email=t@t", "-c", "user.name=t"]


# ---- fast: the stage order ----------------------------------------------------------------------------------
def test_stages_to_run_follow_their_upstream_stages():
    graph = {"a": [], "b": ["a"], "c": ["b"], "d": ["a"], "e": []}
    assert stages_to_run(graph, ["a"]) == ["a", "b", "c", "d"]
    assert stages_to_run(graph, ["b"]) == ["b", "c"]
    assert stages_to_run(graph, ["a"], targets=["c"]) == ["a", "b", "c"]
    assert stages_to_run(graph, []) == []
    with pytest.raises(Exception, match="unknown stage 'zz'"):
        stages_to_run(graph, ["a"], targets=["zz"])


def test_upstream_closure_holds_the_stage_and_everything_it_depends_on():
    graph = {"a": [], "b": ["a"], "c": ["b", "e"], "d": ["a"], "e": []}
    assert parallel.upstream_closure(graph, "c") == {"a", "b", "c", "e"}
    assert parallel.upstream_closure(graph, "a") == {"a"}


def test_trim_lock_keeps_exactly_the_named_entries_of_a_dvc_written_lock(tmp_path):
    """The committed dvc.lock (written by DVC): the trimmed file parses to the same entries for the kept stages,
    byte for byte, and holds no other; a second trim has nothing to drop."""
    lock = tmp_path / "dvc.lock"
    shutil.copy(REPO_ROOT / "dvc.lock", lock)
    full = yaml.safe_load(lock.read_text())
    graph, _ = parallel.stage_graph(REPO_ROOT)
    keep = parallel.upstream_closure(graph, "evaluate@toy2d/mmp-1")
    assert {"data@toy2d", "train@toy2d/mmp-1", "evaluate@toy2d/mmp-1"} <= keep < set(full["stages"])
    assert parallel.trim_lock(lock, keep)
    trimmed = yaml.safe_load(lock.read_text())
    assert trimmed["schema"] == full["schema"]
    assert trimmed["stages"] == {k: v for k, v in full["stages"].items() if k in keep}
    assert list(trimmed["stages"]) == [k for k in full["stages"] if k in keep]  # DVC's order kept
    assert not parallel.trim_lock(lock, keep)


@pytest.mark.parametrize("text", ["schema: '2.0'\nstages: {}\n", "not: a lock\n",
                                  "schema: '2.0'\nstages:\n  - a\n  - b\n"])
def test_trim_lock_leaves_a_file_of_another_shape_alone(tmp_path, text):
    lock = tmp_path / "dvc.lock"
    lock.write_text(text)
    assert not parallel.trim_lock(lock, {"a"})
    assert lock.read_text() == text
    assert not parallel.trim_lock(tmp_path / "missing.lock", {"a"})


def test_stage_commands_run_with_the_stage_allocator_settings_not_the_nannys(monkeypatch, tmp_path):
    """Dask's nanny sets MALLOC_TRIM_THRESHOLD_=65536 in its workers, which turns off glibc's adaptive mmap
    threshold (every large tensor a fresh mmap, its pages faulted one by one: 4-5x slower sampling). The stage
    environment replaces it with the stages' own settings and keeps the run's variables."""
    ctx = parallel.RunContext(str(tmp_path), str(tmp_path / "cache"), str(tmp_path / "run"), {"MMFP_PROFILE": "quick"})
    monkeypatch.setenv("MALLOC_TRIM_THRESHOLD_", "65536")
    env = parallel._env(ctx)
    assert env["MALLOC_TRIM_THRESHOLD_"] == str(512 << 20)
    assert {k: env[k] for k in parallel.STAGE_ALLOCATOR_ENV} == parallel.STAGE_ALLOCATOR_ENV
    assert env["MMFP_PROFILE"] == "quick" and env["PATH"] == os.environ["PATH"]


def test_a_local_cluster_worker_starts_stage_commands_with_the_stage_allocator_settings(tmp_path):
    from dask.distributed import Client, LocalCluster

    ctx = parallel.RunContext(str(tmp_path), str(tmp_path / "cache"), str(tmp_path / "run"), {})
    probe = "import os; print(os.environ.get('MALLOC_TRIM_THRESHOLD_', 'unset'))"

    def on_worker() -> tuple[str | None, str]:
        child = subprocess.run([sys.executable, "-c", probe], env=parallel._env(ctx), capture_output=True,
                               text=True, check=True)
        return os.environ.get("MALLOC_TRIM_THRESHOLD_"), child.stdout.strip()

    with LocalCluster(n_workers=1, threads_per_worker=1, processes=True, dashboard_address=None,
                      memory_limit=0, silence_logs=40) as cluster, Client(cluster) as client:
        worker_value, stage_value = client.submit(on_worker, pure=False).result(timeout=60)
    assert worker_value is not None and worker_value != stage_value  # the nanny's setting, not inherited
    assert stage_value == parallel.STAGE_ALLOCATOR_ENV["MALLOC_TRIM_THRESHOLD_"]


def test_the_stage_allocator_settings_change_no_number(tmp_path):
    """The same seeded computation gives bit-identical tensors under glibc's defaults and the stage settings."""
    probe = ("import torch, hashlib; torch.manual_seed(0); torch.set_num_threads(1); "
             "net = torch.nn.Sequential(torch.nn.Linear(2000, 512), torch.nn.ELU(), torch.nn.Linear(512, 2000)); "
             "x = torch.randn(300, 2000); opt = torch.optim.Adam(net.parameters())\n"
             "for _ in range(5):\n"
             "    opt.zero_grad(); loss = ((net(x) - x) ** 2).mean(); loss.backward(); opt.step()\n"
             "print(hashlib.sha256(net(x).detach().numpy().tobytes()).hexdigest())")
    plain = {k: v for k, v in os.environ.items() if not k.startswith("MALLOC_")}
    outs = [subprocess.run([sys.executable, "-c", probe], env=env, capture_output=True, text=True, check=True).stdout
            for env in (plain, {**plain, **parallel.STAGE_ALLOCATOR_ENV})]
    assert outs[0] == outs[1] and len(outs[0].strip()) == 64


def test_the_local_cluster_runs_without_its_stack_profiler():
    import dask

    def settings() -> tuple:
        return (dask.config.get("distributed.worker.profile.enabled"),
                dask.config.get("distributed.admin.system-monitor.interval"))

    client, cluster = parallel._client(1, None)
    try:
        assert list(client.run(settings).values()) == [(False, "10s")]
    finally:
        client.close()
        cluster.close()


def test_repro_rejects_zero_jobs(capsys):
    from mmfp.cli import main

    assert main(["repro", "--jobs", "0"]) == 2
    assert "--jobs 0: give at least 1" in capsys.readouterr().err


# ---- slow: whole runs ---------------------------------------------------------------------------------------
def _env(repo: Path) -> dict[str, str]:
    env = {**os.environ, "HF_HUB_OFFLINE": "1", "MLFLOW_TRACKING_URI": f"sqlite:///{repo / 'mlflow.db'}",
           "PATH": f"{BIN}{os.pathsep}{os.environ['PATH']}",
           "MMFP_TEXT_CACHE": str(REPO_ROOT / ".cache" / "text_embeddings")}
    env.pop("MMFP_PROFILE", None)
    return env


def _make_repo(dst: Path, tmp: Path, profile: str = "tiny") -> Path:
    """A git repository holding a copy of the working tree with the ``profile`` budgets, one seed and the small
    pipeline, its own DVC cache and MLflow store."""
    from conftest import tiny_params_file

    parallel.copy_workspace(REPO_ROOT, dst)
    shutil.rmtree(dst / ".git")
    params = yaml.safe_load(tiny_params_file(tmp).read_text())
    params["profile"] = profile
    params["seeds"] = [0]
    params["pipeline"] = dict(PIPELINE)
    (dst / "params.yaml").write_text(yaml.safe_dump(params, sort_keys=False))
    shutil.copytree(tmp / "configs", dst / "configs", dirs_exist_ok=True)
    for cmd in (["git", "init", "-q"], ["git", "add", "-A"], [*GIT, "commit", "-qm", "copy"]):
        subprocess.run(cmd, cwd=dst, check=True, capture_output=True)
    return dst


def _run(cmd: list[str], repo: Path, timeout: int = 1800) -> subprocess.CompletedProcess:
    r = subprocess.run(cmd, cwd=repo, env=_env(repo), capture_output=True, text=True, timeout=timeout)
    assert r.returncode == 0, f"{cmd}: {r.stdout[-3000:]}\n{r.stderr[-3000:]}"
    return r


def _outputs(repo: Path) -> dict[str, str]:
    """sha256 of every metrics file and of the models and manifolds."""
    out = {}
    for folder in ("metrics", "artifacts/models", "artifacts/manifolds", "artifacts/classifiers"):
        for f in sorted((repo / folder).rglob("*")):
            if f.is_file():
                out[str(f.relative_to(repo))] = hashlib.sha256(f.read_bytes()).hexdigest()
    return out


@pytest.fixture(scope="module")
def serial(tmp_path_factory):
    """The small pipeline reproduced by a plain serial ``dvc repro``."""
    tmp = tmp_path_factory.mktemp("serial")
    repo = _make_repo(tmp / "repo", tmp)
    _run(["dvc", "repro"], repo)
    return repo


def _same_as_serial(repo: Path, serial: Path) -> None:
    assert (repo / "dvc.lock").read_text() == (serial / "dvc.lock").read_text()
    theirs, ours = _outputs(serial), _outputs(repo)
    assert ours.keys() == theirs.keys() and ours == theirs
    status = _run(["dvc", "status"], repo)
    assert "up to date" in status.stdout, status.stdout


@pytest.mark.slow
def test_repro_on_two_cores_equals_serial_repro(serial, tmp_path):
    repo = _make_repo(tmp_path / "repo", tmp_path)
    r = _run([str(BIN / "mmfp"), "repro", "--jobs", "2"], repo)
    assert "[1/" in r.stdout
    _same_as_serial(repo, serial)
    record = json.loads((repo / "artifacts" / "pipeline" / "stages.json").read_text())
    assert record["workers"] == 2 and not record["failed"]
    assert len({s["pid"] for s in record["stages"]}) == 2  # both workers ran stages
    assert all(s["wall_s"] > 0 and s["cpu_s"] > 0 for s in record["stages"])
    # up to date: nothing runs again
    again = _run([str(BIN / "mmfp"), "repro", "--jobs", "2"], repo)
    assert "ran 0 stage(s)" in again.stdout


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.mark.slow
def test_repro_on_a_dask_cluster_of_two_workers_equals_serial_repro(serial, tmp_path):
    """A real Dask cluster on loopback: a scheduler and two worker processes started as a lab would start them."""
    repo = _make_repo(tmp_path / "repo", tmp_path)
    port = _free_port()
    address = f"tcp://127.0.0.1:{port}"
    env = _env(repo)
    procs = [subprocess.Popen([str(BIN / "dask"), "scheduler", "--host", "127.0.0.1", "--port", str(port),
                               "--no-dashboard"], env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)]
    try:
        time.sleep(2)
        for k in range(2):
            procs.append(subprocess.Popen([str(BIN / "dask"), "worker", address, "--nthreads", "1", "--nworkers", "1",
                                           "--no-dashboard", "--name", f"w{k}", "--memory-limit", "0"], env=env,
                                          stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL))
        from dask.distributed import Client

        with Client(address, timeout=60) as client:
            client.wait_for_workers(2, timeout=120)
        r = _run([str(BIN / "mmfp"), "repro", "--scheduler", address], repo)
        assert "[1/" in r.stdout
    finally:
        for p in reversed(procs):
            p.terminate()
        for p in procs:
            p.wait(timeout=30)
    _same_as_serial(repo, serial)
    record = json.loads((repo / "artifacts" / "pipeline" / "stages.json").read_text())
    assert record["scheduler"] == address and record["workers"] == 2
    assert len({s["pid"] for s in record["stages"]}) == 2  # stages ran on both workers


@pytest.mark.slow
def test_dvc_remote_round_trip(serial, tmp_path):
    """Push the serial run's outputs to a local remote; a fresh clone pulls them and is up to date."""
    remote = tmp_path / "remote"
    src = tmp_path / "src"
    shutil.copytree(serial, src, symlinks=True)
    _run(["dvc", "remote", "add", "-f", "--local", "-d", "test", str(remote)], src)
    _run([*GIT, "add", "-A"], src)
    _run([*GIT, "commit", "-qm", "outputs"], src)
    _run(["dvc", "push"], src)
    clone = tmp_path / "clone"
    subprocess.run(["git", "clone", "-q", str(src), str(clone)], check=True)
    _run(["dvc", "remote", "add", "-f", "--local", "-d", "test", str(remote)], clone)
    _run(["dvc", "pull"], clone)
    status = _run(["dvc", "status"], clone)
    assert "up to date" in status.stdout, status.stdout
    assert _outputs(clone) == _outputs(serial)


@pytest.mark.slow
def test_quick_check_leaves_the_workspace_alone(tmp_path):
    """``mmfp quick-check`` in a repository: its own workspace, DVC cache and MLflow store; the repository's
    metrics, dvc.lock and MLflow store are not written."""
    repo = _make_repo(tmp_path / "repo", tmp_path, profile="none")
    committed_lock = (repo / "dvc.lock").is_file()
    before = {p: hashlib.sha256((repo / p).read_bytes()).hexdigest()
              for p in ("params.yaml", *(["dvc.lock"] if committed_lock else []),
                        *[str(f.relative_to(repo)) for f in (repo / "metrics").rglob("*.json")])}
    r = _run([str(BIN / "mmfp"), "quick-check", "--jobs", "2"], repo)
    assert "quick-check tables" in r.stdout
    ws = repo / ".cache" / "quick-check"
    assert (ws / "dvc.lock").is_file() and (ws / "mlflow.db").is_file()
    assert yaml.safe_load((ws / "params.yaml").read_text())["profile"] == "quick"
    seeds = {f.name for f in (ws / "metrics").rglob("*.json")}
    assert seeds == {"seed0.json"}, seeds  # the quick run's seed only, not the repository's committed seeds
    after = {p: hashlib.sha256((repo / p).read_bytes()).hexdigest() for p in before}
    assert after == before
    assert (repo / "dvc.lock").exists() == committed_lock  # a committed lock stays as it was (hashed above)
    assert not (repo / "mlflow.db").exists()
    assert not (repo / ".dvc" / "cache").exists()
    assert subprocess.run(["git", "status", "--porcelain"], cwd=repo, capture_output=True, text=True).stdout == ""
