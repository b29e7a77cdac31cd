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
