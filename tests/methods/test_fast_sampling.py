"""The fast inference path gives the same samples as MMFP.sample (same generator seed), for every solver."""

from __future__ import annotations

import copy
import pytest
import torch

from mmfp import tasks
from mmfp.methods.fast_sampling import FastSampler, so3_exp_elementwise
from mmfp.config import apply_overrides
from mmfp.core.geometry import so3_exp
from mmfp.core.nets import TemporalBasis
from mmfp.pipeline.runner import fit_manifold, fit_method



def test_elementwise_rodrigues_matches_matrix_form():
    w = torch.randn(500, 3) * torch.logspace(-6, 0.5, 500)[:, None]
    assert torch.allclose(so3_exp_elementwise(w), so3_exp(w), atol=1e-6)
    R = so3_exp_elementwise(torch.randn(100, 3))
    assert torch.allclose(R @ R.transpose(-1, -2), torch.eye(3).expand(100, 3, 3), atol=1e-5)


@pytest.mark.parametrize("task", ["toy2d", "pouring"])
@pytest.mark.parametrize("solver, decoder_basis", [("midpoint", "dct"), ("euler", "dct"), ("rk4", "dct"),
                                                   ("midpoint", "none")])
def test_fast_path_equals_model_sample(tiny, encoder, task, solver, decoder_basis):
    data = tasks.load(task, tiny)
    params = copy.deepcopy(tiny)
    apply_overrides(params, [f"manifold.default.decoder_basis={decoder_basis}"], "test")
    manifold = fit_manifold(params, data, seed=0, progress=False)
    assert isinstance(manifold.decoder[-1], TemporalBasis) == (decoder_basis == "dct")
    model = fit_method(tiny, "mmfp", data, encoder, seed=0, manifold=manifold, progress=False)
    model.flow.cfg.solver = solver
    texts = [data.texts[0].text, "a sentence the model never saw"]
    reference = model.sample(texts, 7, generator=torch.Generator().manual_seed(3))
    fast = FastSampler(model).sample(texts, 7, generator=torch.Generator().manual_seed(3))
    assert fast.shape == reference.shape
    assert torch.allclose(fast, reference, atol=2e-5), (fast - reference).abs().max()


def test_fast_text_vector_equals_encoder(tiny, encoder):
    data = tasks.load("toy2d", tiny)
    model = fit_method(tiny, "mmfp", data, encoder, seed=0, manifold=fit_manifold(tiny, data, seed=0, progress=False),
                       progress=False)
    text = "head for the goal, then stop there quietly"
    encoder._memory.pop(text, None)
    fast = FastSampler(model).text_vector(text)  # not in the encoder's memory: one forward pass
    assert torch.allclose(fast, encoder.encode([text])[0], atol=1e-5)
    with pytest.raises(Exception, match="empty"):
        FastSampler(model).text_vector("   ")


def test_bfloat16_text_path_is_close_to_float32(tiny, encoder):
    data = tasks.load("toy2d", tiny)
    model = fit_method(tiny, "mmfp", data, encoder, seed=0, manifold=fit_manifold(tiny, data, seed=0, progress=False),
                       progress=False)
    text = "wander over to the goal by whichever gap you like"
    encoder._memory.pop(text, None)
    reference = encoder.encode([text])[0]
    encoder._memory.pop(text, None)
    low = FastSampler(model, "bfloat16").text_vector(text)
    assert low.dtype == torch.float32
    assert torch.nn.functional.cosine_similarity(low, reference, dim=0) > 0.9999
    from mmfp.core.packed import bf16_matmul_supported

    if bf16_matmul_supported():
        assert not torch.equal(low, reference)  # it did run in bfloat16
    else:  # a CPU without bfloat16 matrix instructions: the documented float32 fallback, exactly
        assert torch.equal(low, reference)
    assert encoder.model[0].auto_model.embeddings.word_embeddings.weight.dtype == torch.float32  # shared model untouched
    with pytest.raises(Exception, match="text_dtype"):
        FastSampler(model, "float8")


def test_bfloat16_ode_path_stays_close_to_float32(tiny, encoder):
    """The velocity net in bfloat16 moves the ODE's endpoint far less than the samples' own spread; the decoder and
    the text vector are untouched by it (same text vector, float32 samples)."""
    data = tasks.load("toy2d", tiny)
    model = fit_method(tiny, "mmfp", data, encoder, seed=0, manifold=fit_manifold(tiny, data, seed=0, progress=False),
                       progress=False)
    text = data.texts[0].text
    exact = FastSampler(model).sample([text], 64, torch.Generator().manual_seed(1))[0]
    low_sampler = FastSampler(model, "float32", "bfloat16")
    low = low_sampler.sample([text], 64, torch.Generator().manual_seed(1))[0]
    assert low.dtype == torch.float32 and low.shape == exact.shape
    spread = exact.std(dim=0).mean()
    assert (low - exact).abs().mean() < 0.05 * spread
    from mmfp.core.packed import bf16_matmul_supported

    if bf16_matmul_supported():
        assert not torch.equal(low, exact)  # it did run in bfloat16
    with pytest.raises(Exception, match="ode_dtype"):
        FastSampler(model, "float32", "float16")
