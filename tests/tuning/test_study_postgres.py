"""Scale-out: two worker processes on one study through a real PostgreSQL server on a loopback port.

Slow tier (``-m slow``), run by CI, which installs PostgreSQL from Debian's packages when it is missing.
The server lives in a temporary folder and is stopped at the end; as root, it runs as the ``postgres`` user.
"""

from __future__ import annotations

import glob
import os
import shutil
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import pytest

pytestmark = [pytest.mark.slow, pytest.mark.postgres]


def _pg_bin(name: str) -> str | None:
    found = shutil.which(name)
    if found:
        return found
    candidates = sorted(glob.glob(f"/usr/lib/postgresql/*/bin/{name}"))
    return candidates[-1] if candidates else None


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture()
def postgres_url():
    initdb, pg_ctl = _pg_bin("initdb"), _pg_bin("pg_ctl")
    if not (initdb and pg_ctl):
        pytest.fail("PostgreSQL server binaries not found: apt-get install postgresql (CI's .ci/run does)")
    root = Path(tempfile.mkdtemp(prefix="mmfp-pg-"))  # not under pytest's 0700 root-owned folder
    data, sock = root / "data", root / "sock"
    sock.mkdir()
    as_user: list[str] = []
    if os.geteuid() == 0:  # initdb refuses to run as root
        as_user = ["runuser", "-u", "postgres", "--"]
        shutil.chown(root, "postgres")
        shutil.chown(sock, "postgres")
    port = _free_port()
    subprocess.run(as_user + [initdb, "-D", str(data), "-U", "mmfp", "--auth=trust", "-E", "UTF8"], check=True,
                   capture_output=True)
    subprocess.run(as_user + [pg_ctl, "-D", str(data), "-l", str(root / "server.log"), "-w", "-o",
                              f"-p {port} -h 127.0.0.1 -k {sock}", "start"], check=True, capture_output=True)
    try:
        import psycopg

        for _ in range(50):
            try:
                conn = psycopg.connect(host="127.0.0.1", port=port, user="mmfp", dbname="postgres", autocommit=True)
                break
            except psycopg.OperationalError:
                time.sleep(0.2)
        conn.execute("CREATE DATABASE studies")
        conn.close()
        yield f"postgresql://mmfp@127.0.0.1:{port}/studies"
    finally:
        subprocess.run(as_user + [pg_ctl, "-D", str(data), "-m", "fast", "-w", "stop"], capture_output=True)
        shutil.rmtree(root, ignore_errors=True)


def test_two_workers_share_one_study_through_postgresql(tiny_params, tmp_path, postgres_url):
    import optuna

    env = {**os.environ, "HF_HUB_OFFLINE": "1", "MLFLOW_TRACKING_URI": f"sqlite:///{tmp_path / 'mlflow.db'}",
           "PYTHONPATH": str(Path(__file__).resolve().parent)}
    n_trials = 6
    # `mmfp study launch NAME --workers 2 --storage postgresql://...`: two worker processes, one study
    cmd = [sys.executable, "-m", "mmfp.cli", "study", "launch", "mmfp-toy2d", "--workers", "2", "--n-trials",
           str(n_trials), "--storage", postgres_url, "--params", str(tiny_params), "--set",
           "manifold.toy2d.steps=30", "--set", "methods.mmfp.toy2d.steps=30", "--set", "evaluation.n_samples=4"]
    r = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=1500)
    assert r.returncode == 0, r.stderr[-3000:]
    study = optuna.load_study(study_name="mmfp-toy2d", storage=postgres_url)
    finished = [t for t in study.trials if t.state.is_finished()]
    workers = {t.user_attrs.get("worker") for t in study.trials}
    assert len(finished) >= n_trials, [t.state.name for t in study.trials]
    assert all(t.state.name != "RUNNING" for t in study.trials)  # none left hanging or lost
    assert len(workers) == 2 and None not in workers, workers  # both processes ran trials
    assert sorted(t.number for t in study.trials) == list(range(len(study.trials)))  # no gap: no trial lost
    # a third process (another machine, in a cluster) resumes the same study and adds one trial
    again = [a if a != str(n_trials) else str(len(finished) + 1) for a in cmd]
    again[again.index("--workers") + 1] = "1"
    r = subprocess.run(again, env=env, capture_output=True, text=True, timeout=900)
    assert r.returncode == 0, r.stderr[-3000:]
    study = optuna.load_study(study_name="mmfp-toy2d", storage=postgres_url)
    assert sum(t.state.is_finished() for t in study.trials) == len(finished) + 1
