from __future__ import annotations

import os

import pytest

os.environ.setdefault("HF_HUB_OFFLINE", "1")
os.environ.setdefault("TRANSFORMERS_OFFLINE", "1")

from mmfp.config import REPO_ROOT, load_params  # noqa: E402


@pytest.fixture(scope="session")
def params() -> dict:
    return load_params(REPO_ROOT / "params.yaml")


@pytest.fixture(scope="session")
def toy2d(params):
    from mmfp import tasks

    return tasks.load("toy2d", params)


@pytest.fixture(scope="session")
def pouring(params):
    from mmfp import tasks

    return tasks.load("pouring", params)
