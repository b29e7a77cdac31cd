"""The motion manifold's loss (cached demonstration coordinates, one decoder pass, pose-free SE(3) terms) against
the straightforward formulation kept here: same values and gradients, and the same losses over a few optimiser
steps, for SE(3) and R^n; input noise still drawn from the batch's generator."""

from __future__ import annotations

import pytest
import torch

from mmfp.core.geometry import smoothness_energy, so3_exp, trajectory_distance_sq
from mmfp.methods.base import TaskSpec
from mmfp.methods.manifold import ManifoldConfig, MotionManifold
from se3_reference import ref_from_flat


def ref_decode(m: MotionManifold, z: torch.Tensor) -> torch.Tensor:
    """f(z) with the matmul formulation (R_t = R_ref_t @ exp(w_t))."""
    return ref_from_flat(m.coords, m.decoder(z))


def ref_loss(m: MotionManifold, batch: dict) -> torch.Tensor:
    """The manifold loss as first written: to_flat(x) every step, two decoder passes, poses."""
    cfg, gen, x, space = m.config, batch.get("generator"), batch["x"], m.spec.space
    flat = m.coords.to_flat(x)
    if cfg.input_noise > 0 and m.training:
        flat = flat + cfg.input_noise * torch.randn(flat.shape, generator=gen)
    z = m.encoder(flat)
    recon = trajectory_distance_sq(ref_decode(m, z), x, space).mean()
    n = x.shape[0]
    i = torch.randint(0, n, (cfg.n_mixup,), generator=gen)
    j = torch.randint(0, n, (cfg.n_mixup,), generator=gen)
    a = cfg.mixup_low + (cfg.mixup_high - cfg.mixup_low) * torch.rand(cfg.n_mixup, 1, generator=gen)
    energy = smoothness_energy(ref_decode(m, a * z[i] + (1 - a) * z[j]), space).mean()
    return recon + cfg.eta * (z**2).sum(-1).mean() + cfg.delta * energy


def small_manifold(x: torch.Tensor, space: str, input_noise: float = 0.0) -> MotionManifold:
    cfg = ManifoldConfig(latent_dim=3, encoder_hidden=(32,), decoder_hidden=(32,), n_mixup=16, delta=0.1,
                         input_noise=input_noise, lr=1e-3)
    torch.manual_seed(0)
    m = MotionManifold(cfg, TaskSpec("t", space, x.shape[1], tuple(x.shape[2:]), 0)).double()
    m.setup_data({"x": x})
    return m


def demos(request, space: str) -> torch.Tensor:
    data = request.getfixturevalue("pouring" if space == "SE3" else "toy2d")
    return data.trajectories[:6, ::6].double()


@pytest.mark.parametrize("space", ["SE3", "R2"])
@pytest.mark.parametrize("noise", [0.0, 0.05])
def test_loss_and_gradients_match_reference(request, space, noise):
    x = demos(request, space)
    m = small_manifold(x, space, noise).train()
    for k in range(2):  # the second call reuses the cached coordinates
        loss, logs = m.compute_loss({"x": x, "generator": torch.Generator().manual_seed(k)})
        grads = torch.autograd.grad(loss, list(m.parameters()))
        ref = ref_loss(m, {"x": x, "generator": torch.Generator().manual_seed(k)})
        ref_grads = torch.autograd.grad(ref, list(m.parameters()))
        assert float(loss.detach()) == pytest.approx(float(ref.detach()), rel=1e-12)
        for g, r in zip(grads, ref_grads):
            assert torch.allclose(g, r, rtol=1e-9, atol=1e-12)
    assert set(logs) == {"recon", "latent_norm", "energy"}


def test_training_losses_match_reference(request):
    x = demos(request, "SE3")
    fast, ref = small_manifold(x, "SE3"), small_manifold(x, "SE3")
    opt_fast = torch.optim.Adam(fast.parameters(), lr=1e-3)
    opt_ref = torch.optim.Adam(ref.parameters(), lr=1e-3)
    gen_fast, gen_ref = torch.Generator().manual_seed(1), torch.Generator().manual_seed(1)
    for _ in range(20):
        loss_fast, _ = fast.compute_loss({"x": x, "generator": gen_fast})
        loss_ref = ref_loss(ref, {"x": x, "generator": gen_ref})
        assert float(loss_fast.detach()) == pytest.approx(float(loss_ref.detach()), rel=1e-9)
        for opt, loss in ((opt_fast, loss_fast), (opt_ref, loss_ref)):
            opt.zero_grad()
            loss.backward()
            opt.step()


def test_demonstrations_with_gradients_are_not_cached(request):
    x = demos(request, "SE3").requires_grad_()
    m = small_manifold(x.detach(), "SE3")
    loss, _ = m.compute_loss({"x": x, "generator": torch.Generator().manual_seed(0)})
    (gx,) = torch.autograd.grad(loss, x)
    (gx_ref,) = torch.autograd.grad(ref_loss(m, {"x": x, "generator": torch.Generator().manual_seed(0)}), x)
    assert torch.allclose(gx, gx_ref, rtol=1e-9, atol=1e-12)
