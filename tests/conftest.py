from __future__ import annotations

import os
from pathlib import Path

import pytest

os.environ.setdefault("HF_HUB_OFFLINE", "1")
os.environ.setdefault("TRANSFORMERS_OFFLINE", "1")
os.environ.pop("MMFP_PROFILE", None)  # the tests choose their own profile (tiny_params_file)

from mmfp.config import REPO_ROOT, load_params  # noqa: E402


@pytest.fixture(scope="session")
def params():
    return load_params(REPO_ROOT / "params.yaml")


@pytest.fixture(scope="session")
def toy2d(params):
    from mmfp import tasks

    return tasks.load("toy2d", params)


@pytest.fixture(scope="session")
def pouring(params):
    from mmfp import tasks

    return tasks.load("pouring", params)


TINY_PROFILE = "tiny"  # configs/profiles/tiny.yaml: tiny widths and budgets


def tiny_params_file(tmp_dir, steps: int | None = None) -> Path:
    """A params.yaml in ``tmp_dir`` that composes as the repository's under the ``tiny`` profile (everything
    it writes stays in tmp_dir): a copy of params.yaml with ``profile: tiny`` and absolute pouring data and
    text cache paths, beside a copy of ``configs/`` (the tuned layers and the profiles). ``steps`` replaces the
    profile's training budget (manifold and every method block)."""
    import shutil
    from pathlib import Path

    import yaml

    from mmfp.config import apply_overrides, resolve_path

    tmp = Path(tmp_dir)
    shutil.copytree(REPO_ROOT / "configs", tmp / "configs", dirs_exist_ok=True)
    src = load_params(REPO_ROOT / "params.yaml")
    data_dir = Path(os.environ.get("MMFP_POURING_DIR") or resolve_path(src, src["tasks"]["pouring"]["data_dir"])).resolve()
    raw = yaml.safe_load((REPO_ROOT / "params.yaml").read_text())
    apply_overrides(raw, {"profile": TINY_PROFILE, "tasks.pouring.data_dir": str(data_dir),
                          "text.cache_dir": str(REPO_ROOT / ".cache" / "text_embeddings")},  # shared, read-mostly cache
                    "tests/conftest.py")
    if steps is not None:
        profile = tmp / "configs" / "profiles" / f"{TINY_PROFILE}.yaml"
        layer = yaml.safe_load(profile.read_text())
        layer["manifold"]["*"]["steps"] = steps  # the literal "*" blocks of the profile
        layer["methods"]["*"]["*"]["steps"] = steps
        profile.write_text(yaml.safe_dump(layer, sort_keys=False))
    p = tmp / "params.yaml"
    p.write_text(yaml.safe_dump(raw, sort_keys=False))
    return p


@pytest.fixture()
def tiny_params(tmp_path, monkeypatch):
    monkeypatch.delenv("MLFLOW_TRACKING_URI", raising=False)
    path = tiny_params_file(tmp_path)
    return path


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    """Params with tiny budgets, one per test module (see tiny_params_file)."""
    return load_params(tiny_params_file(tmp_path_factory.mktemp("tiny")))


@pytest.fixture(scope="module")
def encoder(tiny):
    from mmfp.text.encoder import TextEncoder

    return TextEncoder.from_params(tiny)


# A real PostgreSQL server on a loopback port, in a temporary folder, stopped at the end (slow-tier tests of
# studies on PostgreSQL: tests/tuning/test_study_postgres.py, tests/reliability/test_study_resume.py).
def _pg_bin(name: str) -> str | None:
    import glob
    import shutil

    found = shutil.which(name)
    if found:
        return found
    candidates = sorted(glob.glob(f"/usr/lib/postgresql/*/bin/{name}"))
    return candidates[-1] if candidates else None


def _free_port() -> int:
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture()
def postgres_url():
    import shutil
    import subprocess
    import tempfile
    import time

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
