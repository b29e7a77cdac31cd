"""The one interface, for every registered method: build tiny, train a few steps, sample, round-trip."""

from __future__ import annotations

import pytest
import torch

from mmfp import tasks
from mmfp.methods.checkpoint import load_checkpoint
from mmfp.methods.registry import get_method, method_names
from mmfp.pipeline.runner import fit_manifold, fit_method, method_config
from mmfp.text.encoder import TextEncoder

SPACE_KIND = {"toy2d": "euclidean", "pouring": "SE3", "waving": "euclidean"}
CASES = [(m, t) for m in method_names() for t in SPACE_KIND if SPACE_KIND[t] in get_method(m).spaces]


def _build(tiny, encoder, method, task):
    data = tasks.load(task, tiny)
    manifold = fit_manifold(tiny, data, seed=0, progress=False) if get_method(method).needs_manifold else None
    return fit_method(tiny, method, data, encoder, seed=0, manifold=manifold, progress=False), data


@pytest.mark.parametrize("method,task", CASES)
def test_train_sample_roundtrip(tiny, encoder, method, task, tmp_path):
    model, data = _build(tiny, encoder, method, task)
    texts = [data.texts[0].text, data.texts[-1].text]
    x = model.sample(texts, 3, torch.Generator().manual_seed(0))
    assert x.shape == (2, 3, data.horizon, *data.trajectories.shape[2:])
    assert torch.isfinite(x).all()
    assert not x.requires_grad
    if data.space == "SE3":
        R = x[..., :3, :3].double()
        assert (R.transpose(-1, -2) @ R - torch.eye(3, dtype=torch.float64)).abs().max() < 1e-4
        assert torch.allclose(torch.linalg.det(R), torch.ones((), dtype=torch.float64), atol=1e-4)
        assert torch.equal(x[..., 3, :], torch.tensor([0.0, 0, 0, 1]).expand_as(x[..., 3, :]))
    path = model.save(tmp_path / "m.pt")
    again = load_checkpoint(path).attach_text_encoder(encoder)
    y = again.sample(texts, 3, torch.Generator().manual_seed(0))
    assert torch.equal(x, y)
    # different generator seeds give different samples
    z = again.sample(texts, 3, torch.Generator().manual_seed(1))
    assert not torch.allclose(x, z)


def test_each_text_encoded_once(tiny, encoder):
    model, data = _build(tiny, encoder, "mmfp", "toy2d")
    fresh = TextEncoder.from_params(tiny)
    fresh._memory.clear()
    model.attach_text_encoder(fresh)
    fresh.cache_dir = None
    calls = fresh.n_model_calls
    model.sample(["Go to the origin, please."] * 5, 4)
    assert fresh.n_model_calls - calls == 1


def test_training_is_deterministic(tiny, encoder):
    a, _ = _build(tiny, encoder, "mmfp", "toy2d")
    b, _ = _build(tiny, encoder, "mmfp", "toy2d")
    for (k, va), (_, vb) in zip(a.state_dict().items(), b.state_dict().items()):
        assert torch.equal(va, vb), k


def test_noreg_forces_gamma_zero(tiny, encoder):
    model, _ = _build(tiny, encoder, "mmfp_noreg", "toy2d")
    assert model.config.gamma == 0.0 and model.config.paraphrase_condition_prob == 0.0
    assert method_config(tiny, "mmfp", "toy2d").gamma > 0


def test_bad_config_key_is_named(tiny):
    from mmfp.errors import MMFPError
    from mmfp.methods.latent_flow import LatentFlowConfig

    with pytest.raises(MMFPError, match="unknown params keys \\['gama'\\]"):
        LatentFlowConfig.from_dict({"gama": 1.0})
    with pytest.raises(MMFPError, match="solver"):
        LatentFlowConfig.from_dict({"solver": "leapfrog"})
