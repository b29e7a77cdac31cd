"""Manifold baselines: closed-form checks of the diffusion paths, the TCVAE KL, the GMM prior and
its checkpoint round-trip (the generic train/sample/round-trip contract is in test_methods.py)."""

from __future__ import annotations

import math

import pytest
import torch

from mmfp.methods.conditional_decoder import fit_gmm, gaussian_kl, sample_gmm
from baselines.latent_diffusion import PATHS, make_path
from mmfp.errors import MMFPError


# ---- diffusion paths ----------------------------------------------------------------------------
EXPECTED = {  # name -> (a_0, sigma_0, a_half, sigma_half)
    "ve": (1.0, 3.0, 1.0, 1.5),
    "vp1": (math.exp(-5), math.sqrt(1 - math.exp(-10)), math.exp(-1.25), math.sqrt(1 - math.exp(-2.5))),
    "vp2": (math.exp(-0.5), math.sqrt(1 - math.exp(-1)), math.exp(-0.125), math.sqrt(1 - math.exp(-0.25))),
}


@pytest.mark.parametrize("name", sorted(PATHS))
def test_path_means_and_sigmas(name):
    path = make_path(name)
    z1 = torch.tensor([[1.0, -2.0, 0.5]], dtype=torch.float64)
    a0, s0, ah, sh = EXPECTED[name]
    for s, a, sig in [(0.0, a0, s0), (0.5, ah, sh)]:
        c = path.scheduler(torch.tensor([s], dtype=torch.float64))
        assert float(c.alpha) == pytest.approx(a, abs=1e-12)
        assert float(c.sigma) == pytest.approx(sig, abs=1e-12)
        # x_0 = 0: the path's mean a_s z1
        assert torch.allclose(path.sample(torch.zeros_like(z1), z1, torch.tensor([s])).x_s, a * z1, atol=1e-12)
    # s = 1 (clamped to 1 - eps): the data point, with a vanishing sigma
    one = path.scheduler(torch.tensor([1.0], dtype=torch.float64))
    assert float(one.alpha) == pytest.approx(1.0, abs=1e-4)
    assert float(one.sigma) < 1e-2
    assert path.sigma0 == pytest.approx(s0, rel=1e-6)


@pytest.mark.parametrize("name", sorted(PATHS))
def test_target_velocity_is_derivative_of_conditional_flow(name):
    path = make_path(name, sigma_min=1e-8, time_eps=1e-6)
    g = torch.Generator().manual_seed(0)
    x0 = torch.randn(64, 3, generator=g, dtype=torch.float64)
    z1 = torch.randn(64, 3, generator=g, dtype=torch.float64)
    s = torch.rand(64, generator=g, dtype=torch.float64) * 0.98 + 0.01
    h = 1e-6
    fd = (path.sample(x0, z1, s + h).x_s - path.sample(x0, z1, s - h).x_s) / (2 * h)
    assert torch.allclose(path.sample(x0, z1, s).dx_s, fd, atol=1e-6, rtol=1e-6)


def test_start_distribution_scale():
    for name, sd in [("ve", 3.0), ("vp1", 1.0), ("vp2", math.sqrt(1 - math.exp(-1)))]:
        assert make_path(name).sigma0 == pytest.approx(sd, rel=1e-4)


def test_bad_path_is_an_error():
    with pytest.raises(MMFPError, match="path"):
        make_path("subvp")


# ---- TCVAE KL -------------------------------------------------------------------------------------
def test_tcvae_kl_closed_form():
    g = torch.Generator().manual_seed(0)
    mu = torch.randn(16, 4, generator=g, dtype=torch.float64)
    logvar = torch.randn(16, 4, generator=g, dtype=torch.float64)
    q = torch.distributions.Normal(mu, torch.exp(0.5 * logvar))
    p = torch.distributions.Normal(torch.zeros_like(mu), torch.ones_like(mu))
    ref = torch.distributions.kl_divergence(q, p).sum(-1)
    assert torch.allclose(gaussian_kl(mu, logvar), ref, atol=1e-12)
    assert float(gaussian_kl(torch.zeros(1, 3), torch.zeros(1, 3))) == 0.0


# ---- GMM prior ------------------------------------------------------------------------------------
def test_gmm_recovers_separated_clusters():
    g = torch.Generator().manual_seed(0)
    centres = torch.tensor([[5.0, 0.0], [-5.0, 0.0], [0.0, 5.0]])
    z = torch.cat([c + 0.3 * torch.randn(200, 2, generator=g) for c in centres])
    w, mu, cov, _ = fit_gmm(z, 3, reg=0.0, generator=torch.Generator().manual_seed(1))
    order = [int(((mu - c) ** 2).sum(-1).argmin()) for c in centres]
    assert sorted(order) == [0, 1, 2]
    assert torch.allclose(mu[order], centres, atol=0.1)
    assert torch.allclose(w, torch.full((3,), 1 / 3), atol=1e-3)
    emp = torch.stack([torch.cov(z[200 * k:200 * (k + 1)].T, correction=0) for k in range(3)])
    assert torch.allclose(cov[order], emp, atol=1e-4)  # well separated: EM = per-cluster ML estimates
    x = sample_gmm(w, mu, cov, 3000, torch.Generator().manual_seed(2))
    assert x.shape == (3000, 2)
    assert torch.allclose(x.mean(0), centres.mean(0), atol=0.3)


def test_mmp_gmm_prior_roundtrips_through_checkpoint(tmp_path):
    from mmfp import tasks
    from mmfp.config import load_params
    from mmfp.methods.checkpoint import load_checkpoint
    from mmfp.pipeline.runner import fit_method
    from mmfp.text.encoder import TextEncoder

    from conftest import tiny_params_file

    tiny = load_params(tiny_params_file(tmp_path, steps=10), overrides=["methods.mmp.toy2d.gmm_components=3"])
    encoder = TextEncoder.from_params(tiny)
    data = tasks.load("toy2d", tiny)
    model = fit_method(tiny, "mmp", data, encoder, seed=0, progress=False)
    assert bool(model.gmm_fitted)
    assert model.gmm_weights.sum().item() == pytest.approx(1.0, abs=1e-5)
    assert not torch.equal(model.gmm_means, torch.zeros_like(model.gmm_means))  # fitted, not the init
    # the fitted prior matches a refit on the demos' codes
    assert model.config.gmm_components == 3
    w, mu, cov, _ = fit_gmm(model.encode(data.trajectories).detach(), 3, model.config.gmm_iters, model.config.gmm_reg,
                            model.config.gmm_restarts, torch.Generator().manual_seed(model.config.gmm_seed))
    assert torch.allclose(model.gmm_means, mu) and torch.allclose(model.gmm_covs, cov)
    again = load_checkpoint(model.save(tmp_path / "mmp.pt")).attach_text_encoder(encoder)
    for k in ("gmm_weights", "gmm_means", "gmm_covs", "gmm_fitted"):
        assert torch.equal(getattr(model, k), getattr(again, k)), k
    texts = [data.texts[0].text]
    assert torch.equal(model.sample(texts, 4, torch.Generator().manual_seed(0)),
                       again.sample(texts, 4, torch.Generator().manual_seed(0)))


def test_configs_validate():
    from baselines.latent_diffusion import LatentDiffusionConfig
    from baselines.mmp import MMPConfig
    from baselines.tcvae import TCVAEConfig

    with pytest.raises(MMFPError, match="beta"):
        TCVAEConfig(beta=-1.0)
    with pytest.raises(MMFPError, match="gmm_components"):
        MMPConfig(gmm_components=0)
    with pytest.raises(MMFPError, match="unknown params keys"):
        MMPConfig.from_dict({"n_components": 3})
    with pytest.raises(MMFPError, match="time_eps"):
        LatentDiffusionConfig(time_eps=1.0)


def test_diffusion_variants_share_section_and_fix_path():
    from mmfp.methods.registry import get_method
    from mmfp.pipeline.runner import params_key

    kinds = {}
    for name in ("mmp_diffusion_ve", "mmp_diffusion_vp1", "mmp_diffusion_vp2"):
        cls = get_method(name)
        assert cls.needs_manifold and params_key(name) == "mmp_diffusion"
        kinds[name] = cls.path_name
    assert kinds == {"mmp_diffusion_ve": "ve", "mmp_diffusion_vp1": "vp1", "mmp_diffusion_vp2": "vp2"}
