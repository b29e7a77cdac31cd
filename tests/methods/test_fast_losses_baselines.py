"""The MMP and TCVAE losses (cached demonstration coordinates, pose-free SE(3) distances and energies, MMP's one
decoder pass) and the element-wise SE(3) geodesic path, each against the straightforward formulation kept here
(poses assembled with 3x3 products, two decoder passes): same values and parameter gradients, SE(3) and R^n."""

from __future__ import annotations

import pytest
import torch

from baselines.mmp import MMP, MMPConfig
from baselines.tcvae import TCVAE, TCVAEConfig
from mmfp.core.geometry import smoothness_energy, so3_exp, so3_log, trajectory_distance_sq
from mmfp.methods.base import TaskSpec
from mmfp.methods.conditional_decoder import gaussian_kl, sample_pairs
from mmfp.methods.paths import GeodesicSE3Path, PathSample
from mmfp.core.representation import TrajectoryCoordinates
from se3_reference import ref_from_flat, ref_poses

TEXT_DIM = 8  # synthetic text vectors: the losses only see them through the text embedding h
N_TEXTS = 3


# ---- the reference (pose-based) formulation -------------------------------------------------------------------
def ref_mmp_loss(m: MMP, batch: dict) -> torch.Tensor:
    """The MMP loss as first written: to_flat(x) every step, two decoder passes, poses."""
    cfg, gen, x, space = m.config, batch.get("generator"), batch["x"], m.spec.space
    z_all = m.encoder(m.coords.to_flat(x))
    demo, text = sample_pairs(batch["pairs"], cfg.batch_size, gen)
    tau_all = m.h(batch["text_vecs"])
    recon = trajectory_distance_sq(ref_from_flat(m.coords, m.decoder(z_all[demo], tau_all[text])), x[demo],
                                   space).mean()
    latent_norm = (z_all**2).sum(-1).mean()
    n = x.shape[0]
    i = torch.randint(0, n, (cfg.n_mixup,), generator=gen)
    j = torch.randint(0, n, (cfg.n_mixup,), generator=gen)
    a = cfg.mixup_low + (cfg.mixup_high - cfg.mixup_low) * torch.rand(cfg.n_mixup, 1, generator=gen)
    z_mix = a * z_all[i] + (1 - a) * z_all[j]
    _, mix_text = sample_pairs(batch["pairs"], cfg.n_mixup, gen)
    energy = smoothness_energy(ref_from_flat(m.coords, m.decoder(z_mix, tau_all[mix_text])), space).mean()
    return recon + cfg.eta * latent_norm + cfg.delta * energy


def ref_tcvae_loss(m: TCVAE, batch: dict) -> torch.Tensor:
    """The TCVAE loss as first written: to_flat(x) every step, poses."""
    cfg, gen, x = m.config, batch.get("generator"), batch["x"]
    mu_all, logvar_all = m.posterior(x)
    demo, text = sample_pairs(batch["pairs"], cfg.batch_size, gen)
    mu, logvar = mu_all[demo], logvar_all[demo]
    z = mu + torch.exp(0.5 * logvar) * torch.randn(mu.shape, generator=gen)
    tau = m.h(batch["text_vecs"][text])
    x_hat = ref_from_flat(m.coords, m.decoder(z, tau))
    recon = trajectory_distance_sq(x_hat, x[demo], m.spec.space).mean() / m.recon_scale
    return recon + cfg.beta * gaussian_kl(mu, logvar).mean()


# ---- tiny models -------------------------------------------------------------------------------------------------
def demos(request, space: str) -> torch.Tensor:
    """A few demonstrations (6, T', *Q), subsampled in time: pouring (SE(3)) or toy2d (R^2), float64."""
    data = request.getfixturevalue("pouring" if space == "SE3" else "toy2d")
    return data.trajectories[:6, ::6].double()


def text_batch(x: torch.Tensor, requires_grad: bool = False) -> dict:
    """x with every (demo, text) pair and random text vectors (N_TEXTS, TEXT_DIM)."""
    n = x.shape[0]
    pairs = torch.stack(torch.meshgrid(torch.arange(n), torch.arange(N_TEXTS), indexing="ij"), -1).reshape(-1, 2)
    vecs = torch.randn(N_TEXTS, TEXT_DIM, generator=torch.Generator().manual_seed(3), dtype=x.dtype)
    return {"x": x.requires_grad_() if requires_grad else x, "pairs": pairs, "text_vecs": vecs}


def small_model(kind: str, x: torch.Tensor, space: str) -> MMP | TCVAE:
    """A tiny MMP or TCVAE (float64) with its statistics fitted to x."""
    spec = TaskSpec("t", space, x.shape[1], tuple(x.shape[2:]), TEXT_DIM)
    common = dict(latent_dim=3, text_dim=4, text_hidden=(8,), encoder_hidden=(32,), decoder_hidden=(32,),
                  batch_size=10)
    torch.manual_seed(0)
    if kind == "mmp":
        m: MMP | TCVAE = MMP(MMPConfig(**common, n_mixup=7, delta=0.1), spec)
    else:
        m = TCVAE(TCVAEConfig(**common, beta=0.1), spec)
    m = m.double()
    m.setup_data({"x": x})
    return m.train()


REF = {"mmp": ref_mmp_loss, "tcvae": ref_tcvae_loss}


@pytest.mark.parametrize("space", ["SE3", "R2"])
@pytest.mark.parametrize("kind", ["mmp", "tcvae"])
def test_loss_and_gradients_match_reference(request, kind, space):
    x = demos(request, space)
    m = small_model(kind, x, space)
    batch = text_batch(x)
    params = list(m.parameters())
    for k in range(2):  # the second call reuses the cached coordinates
        loss, logs = m.compute_loss({**batch, "generator": torch.Generator().manual_seed(k)})
        grads = torch.autograd.grad(loss, params)
        ref = REF[kind](m, {**batch, "generator": torch.Generator().manual_seed(k)})
        ref_grads = torch.autograd.grad(ref, params)
        assert float(loss.detach()) == pytest.approx(float(ref.detach()), rel=1e-9)
        for g, r in zip(grads, ref_grads):
            assert torch.allclose(g, r, rtol=1e-7, atol=1e-10)
    assert set(logs) == ({"recon", "latent_norm", "energy"} if kind == "mmp" else {"recon", "kl"})


@pytest.mark.parametrize("kind", ["mmp", "tcvae"])
def test_float32_loss_matches_reference(request, kind):
    x = demos(request, "SE3").float()
    m = small_model(kind, x, "SE3").float()
    m.setup_data({"x": x})
    batch = text_batch(x)
    loss, _ = m.compute_loss({**batch, "generator": torch.Generator().manual_seed(5)})
    grads = torch.autograd.grad(loss, list(m.parameters()))
    ref = REF[kind](m, {**batch, "generator": torch.Generator().manual_seed(5)})
    ref_grads = torch.autograd.grad(ref, list(m.parameters()))
    assert float(loss.detach()) == pytest.approx(float(ref.detach()), rel=1e-5)
    scale = max(float(r.abs().max()) for r in ref_grads)
    for g, r in zip(grads, ref_grads):
        assert float((g - r).abs().max()) <= 1e-5 * scale


@pytest.mark.parametrize("kind", ["mmp", "tcvae"])
def test_demonstrations_with_gradients_are_not_cached(request, kind):
    x = demos(request, "SE3")
    m = small_model(kind, x, "SE3")
    batch = text_batch(x.clone(), requires_grad=True)
    loss, _ = m.compute_loss({**batch, "generator": torch.Generator().manual_seed(0)})
    (gx,) = torch.autograd.grad(loss, batch["x"])
    ref = REF[kind](m, {**batch, "generator": torch.Generator().manual_seed(0)})
    (gx_ref,) = torch.autograd.grad(ref, batch["x"])
    assert torch.allclose(gx, gx_ref, rtol=1e-7, atol=1e-10)


# ---- the SE(3) geodesic path ------------------------------------------------------------------------------------
class RefGeodesicSE3Path:
    """GeodesicSE3Path as first written: batched 3x3 products and zero-filled poses."""

    def sample(self, x_0: torch.Tensor, x_1: torch.Tensor, s: torch.Tensor) -> PathSample:
        R0, p0, R1, p1 = x_0[..., :3, :3], x_0[..., :3, 3], x_1[..., :3, :3], x_1[..., :3, 3]
        omega = so3_log(R0.transpose(-1, -2) @ R1)
        v = p1 - p0
        s = torch.as_tensor(s, dtype=p0.dtype).unsqueeze(-1)
        p_s = p0 + s * v
        return PathSample(ref_poses(R0 @ so3_exp(s * omega), p_s),
                          torch.cat([omega.expand_as(p_s), v.expand_as(p_s)], -1))

    def velocity_from_x1(self, x_s: torch.Tensor, x1_hat: torch.Tensor, s: torch.Tensor,
                         min_remaining: float = 0.0) -> torch.Tensor:
        R, p = x_s[..., :3, :3], x_s[..., :3, 3]
        remaining = (1.0 - torch.as_tensor(s, dtype=p.dtype)).clamp_min(min_remaining)
        omega = so3_log(R.transpose(-1, -2) @ x1_hat[..., :3, :3]) / remaining
        return torch.cat([omega, (x1_hat[..., :3, 3] - p) / remaining], -1)

    @staticmethod
    def step(x: torch.Tensor, u: torch.Tensor, h: float) -> torch.Tensor:
        return ref_poses(x[..., :3, :3] @ so3_exp(h * u[..., :3]), x[..., :3, 3] + h * u[..., 3:])


def random_poses(B: int, T: int, dtype: torch.dtype, seed: int) -> torch.Tensor:
    """(B, T, 4, 4) poses with rotations of every angle up to pi (a few near pi and at the identity)."""
    g = torch.Generator().manual_seed(seed)
    w = torch.randn(B, T, 3, generator=g, dtype=torch.float64)
    w = w / w.norm(dim=-1, keepdim=True) * torch.rand(B, T, 1, generator=g, dtype=torch.float64) * 3.1
    w[0, :2] = 0.0
    w[1, :2] *= 3.14 / w[1, :2].norm(dim=-1, keepdim=True)
    return ref_poses(so3_exp(w), torch.randn(B, T, 3, generator=g, dtype=torch.float64)).to(dtype)


@pytest.mark.parametrize("dtype,tol", [(torch.float64, 1e-10), (torch.float32, 1e-5)])
def test_geodesic_path_matches_reference(dtype, tol):
    new, ref = GeodesicSE3Path(), RefGeodesicSE3Path()
    x0, x1 = random_poses(5, 7, dtype, 0), random_poses(5, 7, dtype, 1)
    s = torch.rand(5, generator=torch.Generator().manual_seed(2), dtype=dtype)

    def close(a: torch.Tensor, b: torch.Tensor) -> bool:
        return a.shape == b.shape and float((a - b).abs().max()) <= tol * max(1.0, float(b.abs().max()))

    for s_b in (s[:, None], s[0], torch.tensor(0.3, dtype=dtype)):
        out, want = new.sample(x0, x1, s_b), ref.sample(x0, x1, s_b)
        assert close(out.x_s, want.x_s) and close(out.dx_s, want.dx_s)
    # one end point for the whole batch: the sample broadcasts to x_0's shape
    out, want = new.sample(x0, x1[:1], s[:, None]), ref.sample(x0, x1[:1], s[:, None])
    assert close(out.x_s, want.x_s) and close(out.dx_s, want.dx_s)
    for s_v, floor in ((torch.tensor(0.4, dtype=dtype), 0.0), (torch.tensor(1.0, dtype=dtype), 0.05)):
        assert close(new.velocity_from_x1(x0, x1, s_v, floor), ref.velocity_from_x1(x0, x1, s_v, floor))
    u = torch.randn(5, 7, 6, generator=torch.Generator().manual_seed(4), dtype=dtype)
    for h in (0.05, 0.5):
        stepped = new.step(x0, u, h)
        assert stepped.is_contiguous() and close(stepped, ref.step(x0, u, h))
