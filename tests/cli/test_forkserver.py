"""The warm stage process of ``mmfp repro``: a command forked from it behaves as the same command started fresh."""

from __future__ import annotations

import os
import subprocess
import sys
import tempfile
from pathlib import Path

import pytest

from mmfp.config import REPO_ROOT
from mmfp.pipeline.parallel import FORKSERVER_ENV, start_forkserver

MMFP = str(Path(sys.executable).parent / "mmfp")


@pytest.fixture(scope="module")
def server():
    sock = str(Path(tempfile.mkdtemp(prefix="mmfp-fs-test-")) / "s.sock")
    env = {**os.environ, "HF_HUB_OFFLINE": "1"}
    env.pop(FORKSERVER_ENV, None)
    proc = start_forkserver(sock, env, str(REPO_ROOT))
    assert proc is not None, "the fork server did not start"
    yield sock
    proc.terminate()
    proc.wait(timeout=30)


def _run(args, sock=None):
    env = {**os.environ, "HF_HUB_OFFLINE": "1"}
    env.pop(FORKSERVER_ENV, None)
    if sock:
        env[FORKSERVER_ENV] = sock
    return subprocess.run([MMFP, *args], cwd=REPO_ROOT, env=env, capture_output=True, text=True, timeout=300)


def test_forked_command_prints_and_exits_as_a_fresh_one(server):
    fresh, forked = _run(["task", "list"]), _run(["task", "list"], server)
    assert forked.returncode == fresh.returncode == 0
    assert forked.stdout == fresh.stdout and "pouring" in forked.stdout


def test_forked_user_error_is_one_line_and_exit_2(server):
    r = _run(["train", "--task", "nope", "--method", "mmfp"], server)
    assert r.returncode == 2
    assert r.stderr.strip().splitlines() == [r.stderr.strip()] and "unknown task 'nope'" in r.stderr


def test_forked_command_sees_the_callers_folder_and_environment(server, tmp_path):
    env = {**os.environ, "HF_HUB_OFFLINE": "1", FORKSERVER_ENV: server, "MMFP_PROFILE": "no-such-profile"}
    r = subprocess.run([MMFP, "task", "list", "--params", str(REPO_ROOT / "params.yaml")], cwd=tmp_path, env=env,
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 2 and "no-such-profile" in r.stderr  # the caller's $MMFP_PROFILE reached the child


def test_without_a_server_the_command_runs_itself(tmp_path):
    r = _run(["task", "list"], str(tmp_path / "missing.sock"))
    assert r.returncode == 0 and "pouring" in r.stdout


def _dvc_project(root: Path, cmd: str) -> None:
    root.mkdir()
    subprocess.run(["dvc", "init", "--no-scm", "-q"], cwd=root, check=True, capture_output=True)
    (root / "dvc.yaml").write_text(f"stages:\n  make:\n    cmd: {cmd}\n    outs:\n      - out.txt\n")


def test_dvc_repro_forked_from_the_server_equals_a_fresh_one(server, tmp_path):
    from mmfp.pipeline.forkclient import run_dvc_repro

    for name, forked in (("fresh", False), ("forked", True)):
        root = tmp_path / name
        _dvc_project(root, "echo made > out.txt")
        env = {k: v for k, v in os.environ.items() if k != FORKSERVER_ENV}
        log = tmp_path / f"{name}.log"
        with open(log, "w") as fh:
            if forked:
                code = run_dvc_repro(server, ["make"], str(root), {**env, FORKSERVER_ENV: server}, fh.fileno())
            else:
                code = subprocess.run([sys.executable, "-m", "mmfp.pipeline.dvc_repro", "make"], cwd=root, env=env,
                                      stdout=fh, stderr=subprocess.STDOUT).returncode
        assert code == 0, log.read_text()
        assert (root / "out.txt").read_text() == "made\n"
        assert "Running stage 'make'" in log.read_text()
    assert (tmp_path / "forked" / "dvc.lock").read_text() == (tmp_path / "fresh" / "dvc.lock").read_text()


def test_a_failing_stage_under_the_server_fails_with_dvc_s_status(server, tmp_path):
    from mmfp.pipeline.forkclient import run_dvc_repro

    _dvc_project(tmp_path / "p", "exit 3")
    log = tmp_path / "p.log"
    with open(log, "w") as fh:
        code = run_dvc_repro(server, ["make"], str(tmp_path / "p"), {**os.environ, FORKSERVER_ENV: server}, fh.fileno())
    assert code not in (0, None)
    assert "failed to reproduce 'make'" in log.read_text()
    assert not (tmp_path / "p" / "dvc.lock").exists()


def test_dvc_repro_without_a_server_answers_none(tmp_path):
    from mmfp.pipeline.forkclient import run_dvc_repro

    assert run_dvc_repro(str(tmp_path / "missing.sock"), ["make"], str(tmp_path), dict(os.environ), 1) is None
