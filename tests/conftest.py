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


def tiny_params_file(tmp_dir, steps: int = 30) -> "Path":
    """A params.yaml in ``tmp_dir`` with tiny budgets (everything it writes stays in tmp_dir)."""
    from pathlib import Path

    import yaml

    from mmfp.config import resolve_path

    src = load_params(REPO_ROOT / "params.yaml")
    raw = yaml.safe_load((REPO_ROOT / "params.yaml").read_text())
    raw["tasks"]["pouring"]["data_dir"] = str(
        Path(os.environ.get("MMFP_POURING_DIR") or resolve_path(src, src["tasks"]["pouring"]["data_dir"])).resolve()
    )
    raw["text"]["cache_dir"] = str(REPO_ROOT / ".cache" / "text_embeddings")  # shared, read-mostly cache
    for group in ("manifold",):
        raw[group]["default"].update({"steps": steps, "steps_per_epoch": 10, "encoder_hidden": [32], "decoder_hidden": [32]})
    for name, node in raw["methods"].items():
        node["default"].update({"steps": steps, "steps_per_epoch": 10})
        if "velocity_hidden" in node["default"]:
            node["default"].update({"velocity_hidden": [32, 32], "text_hidden": [16], "ode_steps": 4})
        if "encoder_hidden" in node["default"]:
            node["default"].update({"encoder_hidden": [32], "decoder_hidden": [32], "text_hidden": [16]})
        for block in node.values():  # task blocks may set their own budget and widths (applied study bests)
            if isinstance(block, dict) and "steps" in block:
                block["steps"] = steps
            if isinstance(block, dict) and block is not node["default"]:
                for key in ("velocity_hidden", "encoder_hidden", "decoder_hidden", "hidden"):
                    if key in block:
                        block[key] = [32] * min(len(block[key]), 2)
        for key, small in {"hidden": [32, 32], "diffusion_steps": 10}.items():  # ddpm
            if key in node["default"]:
                node["default"][key] = small
    raw["evaluation"].update({"n_samples": 8})
    raw["evaluation"]["classifier"].update({"steps": 20, "n_test": 50})
    p = Path(tmp_dir) / "params.yaml"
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
