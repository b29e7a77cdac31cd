"""Closed-form checks of the trajectory-space baselines: DDPM schedule and posterior, the SE(3)
geodesic of RFM, the FM straight path, and oracle-velocity sampling (no text model needed)."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest
import torch
from torch import nn

from baselines.ddpm import DDPM, DDPMConfig, beta_schedule, posterior_mean, predict_x0, q_sample, schedule_terms
from baselines.fm import FlowMatching, FMConfig
from baselines.rfm import RFMConfig, RiemannianFlowMatching
from mmfp.errors import MMFPError
from mmfp.core.geometry import hat, so3_log
from mmfp.methods.base import TaskSpec
from mmfp.methods.paths import GeodesicSE3Path, poses


class FakeEncoder:
    """Text -> fixed random vector (deterministic per text)."""

    def __init__(self, dim: int) -> None:
        self.dim = dim

    def encode(self, texts):
        return torch.stack([torch.randn(self.dim, generator=torch.Generator().manual_seed(hash(t) % 2**31)) for t in texts])


def random_rotations(n: int, rng: np.random.Generator, scale: float = 1.0) -> torch.Tensor:
    return torch.tensor(np.stack([pin.exp3(scale * rng.normal(size=3)) for _ in range(n)]))


# ---- DDPM ------------------------------------------------------------------------------------
@pytest.mark.parametrize("kind", ["linear", "cosine"])
def test_schedule_alpha_bar_monotone(kind):
    betas = beta_schedule(kind, 200, 5e-4, 0.1)
    terms = schedule_terms(betas)
    assert betas.shape == (200,) and (betas > 0).all() and (betas < 1).all()
    abar = terms["abar"]
    assert (abar[1:] < abar[:-1]).all() and abar[0] < 1 and abar[-1] > 0 and abar[-1] < 1e-3
    assert torch.allclose(abar, torch.cumprod(1 - betas, 0))
    assert terms["abar_prev"][0] == 1 and torch.equal(terms["abar_prev"][1:], abar[:-1])


def test_cosine_schedule_matches_formula():
    K, s = 50, 0.008
    abar = schedule_terms(beta_schedule("cosine", K))["abar"]
    f = lambda t: np.cos((t / K + s) / (1 + s) * np.pi / 2) ** 2  # noqa: E731
    np.testing.assert_allclose(abar[:-1].numpy(), [f(t) / f(0) for t in range(1, K)], rtol=1e-10)


def test_q_sample_mean_and_std():
    terms = schedule_terms(beta_schedule("linear", 100, 1e-3, 0.2))
    abar = terms["abar"]
    t = torch.tensor([0, 10, 50, 99])
    x0 = torch.tensor([[1.0, -2.0], [0.5, 3.0], [-1.0, 0.0], [2.0, 2.0]], dtype=torch.float64)
    # closed form: the mean is sqrt(abar) x0, the noise enters with sqrt(1 - abar)
    assert torch.allclose(q_sample(x0, t, torch.zeros_like(x0), abar), abar[t, None].sqrt() * x0)
    eps = torch.ones_like(x0)
    assert torch.allclose(q_sample(torch.zeros_like(x0), t, eps, abar), (1 - abar[t, None]).sqrt().expand_as(x0))
    # empirical: 200k draws of q(x_t | x_0) at t = 10
    g = torch.Generator().manual_seed(0)
    n = 200_000
    tt = torch.full((n,), 10)
    xt = q_sample(x0[1].expand(n, 2), tt, torch.randn(n, 2, generator=g, dtype=torch.float64), abar)
    assert torch.allclose(xt.mean(0), abar[10].sqrt() * x0[1], atol=0.01)
    assert torch.allclose(xt.std(0), (1 - abar[10]).sqrt().expand(2), atol=0.01)
    # x0 is recovered from (x_t, eps)
    e = torch.randn(4, 2, generator=g, dtype=torch.float64)
    assert torch.allclose(predict_x0(q_sample(x0, t, e, abar), t, e, abar), x0)


def test_posterior_mean_is_bayes_and_ho_eq11():
    terms = schedule_terms(beta_schedule("linear", 10, 0.05, 0.3))
    b, a, ab, abp = (terms[k] for k in ("betas", "alphas", "abar", "abar_prev"))
    x0 = torch.tensor([[1.0, -1.0, 0.5]], dtype=torch.float64)
    xt = torch.tensor([[0.2, 0.4, -2.0]], dtype=torch.float64)
    for k in range(1, 10):
        t = torch.tensor([k])
        # Gaussian conditioning: x_{t-1} ~ N(sqrt(abp) x0, 1 - abp), x_t | x_{t-1} ~ N(sqrt(a) x_{t-1}, b)
        prec = 1 / (1 - abp[k]) + a[k] / b[k]
        mean = (abp[k].sqrt() * x0 / (1 - abp[k]) + a[k].sqrt() * xt / b[k]) / prec
        assert torch.allclose(posterior_mean(x0, xt, t, terms), mean)
        assert torch.allclose(terms["posterior_var"][k], 1 / prec)
        # Ho et al. eq. 11: mu = (x_t - b / sqrt(1 - abar) eps) / sqrt(a) with x0 = predict_x0(x_t, eps)
        eps = torch.tensor([[0.3, -0.7, 1.1]], dtype=torch.float64)
        mu = posterior_mean(predict_x0(xt, t, eps, ab), xt, t, terms)
        assert torch.allclose(mu, (xt - b[k] / (1 - ab[k]).sqrt() * eps) / a[k].sqrt())
    # a known number: K = 2, betas (0.1, 0.5): abar = (0.9, 0.45); at t = 1 mean = c0 x0 + ct xt
    terms = schedule_terms(torch.tensor([0.1, 0.5], dtype=torch.float64))
    c0 = 0.9**0.5 * 0.5 / 0.55
    ct = 0.5**0.5 * 0.1 / 0.55
    out = posterior_mean(torch.tensor([[2.0]], dtype=torch.float64), torch.tensor([[1.0]], dtype=torch.float64),
                         torch.tensor([1]), terms)
    assert out.item() == pytest.approx(2 * c0 + ct, abs=1e-12)
    assert terms["posterior_var"][1].item() == pytest.approx(0.5 * 0.1 / 0.55, abs=1e-12)
    assert terms["posterior_var"][0] == 0 and terms["coef_xt"][0] == 0
    assert terms["coef_x0"][0].item() == pytest.approx(1.0, abs=1e-12)  # the last step returns x0_hat


class OracleEps(nn.Module):
    """The optimal eps for a point mass at x_star: (x_t - sqrt(abar_t) x_star) / sqrt(1 - abar_t)."""

    def __init__(self, x_star: torch.Tensor, abar: torch.Tensor, K: int) -> None:
        super().__init__()
        self.x_star, self.abar, self.K = x_star, abar, K

    def forward(self, x, c, s):
        t = (s * self.K - 1).round().long()
        a = self.abar[t].unsqueeze(-1)
        return (x - a.sqrt() * self.x_star) / (1 - a).sqrt()


def test_ddpm_oracle_sampling_returns_the_point_mass():
    spec = TaskSpec("toy2d", "R2", 6, (2,), 8)
    model = DDPM(DDPMConfig(hidden=(8,), text_hidden=(8,), diffusion_steps=30, batch_size=4), spec)
    x = torch.randn(3, 6, 2, generator=torch.Generator().manual_seed(0))
    model.setup_data({"x": x})
    target = model.coords.to_flat(x[:1])
    model.eps_net = OracleEps(target, model.abar, 30)
    model.attach_text_encoder(FakeEncoder(8))
    out = model.sample(["a", "b"], 5, torch.Generator().manual_seed(1))
    assert out.shape == (2, 5, 6, 2)
    assert torch.allclose(out, x[0].expand_as(out), atol=1e-4)


def _ddpm_reference_sample(model, c, generator):
    """DDPM's ancestral sampler written out with posterior_mean and fresh tensors (no in-place updates)."""
    from mmfp.core import noise

    cfg, terms = model.config, model.terms
    x = noise.randn((c.shape[0], model.coords.dim), generator)
    for k in reversed(range(cfg.diffusion_steps)):
        t = torch.full((c.shape[0],), k, dtype=torch.long)
        out = model.eps_net(x, c, model._time(t))
        x0 = out if cfg.prediction == "x0" else predict_x0(x, t, out, terms["abar"])
        if cfg.clip_x0 > 0:
            x0 = x0.clamp(-cfg.clip_x0, cfg.clip_x0)
        mean = posterior_mean(x0, x, t, terms)
        if k > 0:
            var = terms["posterior_var"][k] if cfg.variance == "posterior" else terms["betas"][k]
            x = mean + var.sqrt() * noise.randn(x.shape, generator)
        else:
            x = mean
    return x


@pytest.mark.parametrize("prediction,variance,clip", [("x0", "posterior", 1.0), ("eps", "beta", 0.0)])
def test_ddpm_in_place_sampler_gives_the_reference_samples_bit_for_bit(prediction, variance, clip):
    """The sampler updates x in place; the numbers are those of the written-out posterior-mean loop, with one
    seeded stream per text as in the evaluation."""
    from mmfp.core import noise

    spec = TaskSpec("toy2d", "R2", 6, (2,), 8)
    torch.manual_seed(0)
    model = DDPM(DDPMConfig(hidden=(16, 16), text_hidden=(8,), diffusion_steps=12, batch_size=4,
                            prediction=prediction, variance=variance, clip_x0=clip), spec)
    model.setup_data({"x": torch.randn(3, 6, 2, generator=torch.Generator().manual_seed(0))})
    c = torch.randn(2, 8).repeat_interleave(5, dim=0)
    with torch.no_grad():
        ref = _ddpm_reference_sample(model, c, noise.TextStreams.seeded([3, 4], 5))
        got = model.sample_flat(c, noise.TextStreams.seeded([3, 4], 5))
    assert torch.equal(got, ref)


def test_respaced_betas_keep_the_visited_marginals():
    """The respaced chain's cumulative products are the schedule's at the visited steps; all steps give the betas."""
    from baselines.ddpm import respaced_betas

    betas = beta_schedule("linear", 100, 1e-3, 0.2)
    abar = schedule_terms(betas)["abar"]
    assert torch.allclose(respaced_betas(abar, torch.arange(100)), betas, rtol=1e-12, atol=1e-15)
    steps = torch.tensor([0, 9, 33, 66, 99])
    new = schedule_terms(respaced_betas(abar, steps))
    assert torch.allclose(new["abar"], abar[steps], rtol=1e-12)
    assert (new["betas"] > 0).all() and (new["betas"] < 1).all()
    assert new["betas"][1] > betas[9]  # a jump of 24 steps removes more signal than one step does


def _small_ddpm(**kw):
    spec = TaskSpec("toy2d", "R2", 6, (2,), 8)
    torch.manual_seed(0)
    model = DDPM(DDPMConfig(hidden=(16, 16), text_hidden=(8,), diffusion_steps=12, batch_size=4, prediction="x0",
                            clip_x0=3.0, **kw), spec)
    model.setup_data({"x": torch.randn(3, 6, 2, generator=torch.Generator().manual_seed(0))})
    return model


def test_ddpm_sample_steps_all_is_the_full_chain_and_fewer_visit_fewer_steps():
    from mmfp.core import noise

    c = torch.randn(2, 8).repeat_interleave(5, dim=0)
    full = _small_ddpm()
    with torch.no_grad():
        ref = full.sample_flat(c, noise.TextStreams.seeded([3, 4], 5))
        for every in (12, 50):  # as many as the diffusion steps, or more: the same chain
            full.config.sample_steps = every
            assert torch.equal(full.sample_flat(c, noise.TextStreams.seeded([3, 4], 5)), ref)
    short = _small_ddpm(sample_steps=4)
    short.load_state_dict(full.state_dict())
    visited = []  # the timestep of each call of the net, from its time input (t + 1) / K
    short.eps_net.register_forward_pre_hook(lambda m, args: visited.append(round(float(args[2][0]) * 12) - 1))
    with torch.no_grad():
        got = short.sample_flat(c, noise.TextStreams.seeded([3, 4], 5))
    assert visited == [11, 7, 4, 0]  # evenly spaced from the last step to the first
    assert got.shape == ref.shape and torch.isfinite(got).all() and not torch.equal(got, ref)
    with pytest.raises(MMFPError, match="sample_steps"):
        DDPMConfig(diffusion_steps=12, sample_steps=-2)
    with pytest.raises(MMFPError, match="sample_steps"):
        DDPMConfig(diffusion_steps=12, sample_steps=1)


def test_bad_configs_are_named():
    with pytest.raises(MMFPError, match="schedule"):
        DDPMConfig(schedule="quadratic")
    with pytest.raises(MMFPError, match="solver"):
        RFMConfig(solver="rk4")
    with pytest.raises(MMFPError, match="unknown params keys"):
        FMConfig.from_dict({"hiden": [3]})
    with pytest.raises(MMFPError, match="SE"):
        FlowMatching(FMConfig(), TaskSpec("pouring", "SE3", 4, (4, 4), 8))


# ---- FM --------------------------------------------------------------------------------------
def test_fm_loss_regresses_the_straight_path_target():
    spec = TaskSpec("toy2d", "R2", 5, (2,), 8)
    cfg = FMConfig(velocity_hidden=(8,), text_hidden=(8,), batch_size=6)
    model = FlowMatching(cfg, spec)
    g = torch.Generator().manual_seed(0)
    x = torch.randn(3, 5, 2, generator=g)
    batch = {"x": x, "pairs": torch.tensor([[0, 0], [1, 1], [2, 0]]), "text_vecs": torch.randn(2, 8, generator=g)}
    model.setup_data(batch)
    seen = {}

    class Spy(nn.Module):
        def forward(self, xs, c, s):
            seen.update(xs=xs, s=s)
            return torch.zeros_like(xs)

    model.velocity = Spy()
    loss, _ = model.compute_loss({**batch, "generator": torch.Generator().manual_seed(7)})
    # replay the same draws: pairs, x0, s
    g = torch.Generator().manual_seed(7)
    pick = torch.randint(0, 3, (6,), generator=g)
    x1 = model.coords.to_flat(x)[batch["pairs"][pick, 0]]
    x0 = torch.randn(x1.shape, generator=g)
    s = torch.rand(6, generator=g)
    assert torch.allclose(seen["s"], s)
    assert torch.allclose(seen["xs"], (1 - s[:, None]) * x0 + s[:, None] * x1)
    assert torch.allclose(loss, ((x1 - x0) ** 2).mean())  # zero prediction: loss = |target|^2 = |x1 - x0|^2


# ---- RFM -------------------------------------------------------------------------------------
def se3_geodesic(R0, p0, R1, p1, s):
    """(R_s, p_s, omega, v) of GeodesicSE3Path between (R0, p0) and (R1, p1)."""
    out = GeodesicSE3Path().sample(poses(R0, p0), poses(R1, p1), s)
    return out.x_s[..., :3, :3], out.x_s[..., :3, 3], out.dx_s[..., :3], out.dx_s[..., 3:]


def test_se3_geodesic_endpoints_pin_and_constant_speed():
    rng = np.random.default_rng(0)
    R0, R1 = random_rotations(8, rng), random_rotations(8, rng)
    p0, p1 = torch.tensor(rng.normal(size=(8, 3))), torch.tensor(rng.normal(size=(8, 3)))
    R, p, w, v = se3_geodesic(R0, p0, R1, p1, torch.zeros(8))
    assert torch.allclose(R, R0, atol=1e-10) and torch.allclose(p, p0)
    R, p, _, _ = se3_geodesic(R0, p0, R1, p1, torch.ones(8))
    assert torch.allclose(R, R1, atol=1e-8) and torch.allclose(p, p1)
    s = torch.tensor(rng.uniform(size=8))
    R, p, w, v = se3_geodesic(R0, p0, R1, p1, s)
    for i in range(8):
        w_pin = pin.log3(R0[i].numpy().T @ R1[i].numpy())
        np.testing.assert_allclose(w[i].numpy(), w_pin, atol=1e-8)
        np.testing.assert_allclose(R[i].numpy(), R0[i].numpy() @ pin.exp3(s[i].item() * w_pin), atol=1e-8)
    assert torch.allclose(p, (1 - s[:, None]) * p0 + s[:, None] * p1)
    assert torch.allclose(v, p1 - p0)
    # constant speed: d(R_a, R_b) = |b - a| |omega|
    Ra, _, _, _ = se3_geodesic(R0, p0, R1, p1, torch.full((8,), 0.2, dtype=torch.float64))
    Rb, _, _, _ = se3_geodesic(R0, p0, R1, p1, torch.full((8,), 0.7, dtype=torch.float64))
    dist = torch.linalg.norm(so3_log(Ra.transpose(-1, -2) @ Rb), dim=-1)
    assert torch.allclose(dist, 0.5 * torch.linalg.norm(w, dim=-1), atol=1e-8)


def test_se3_geodesic_velocity_is_finite_difference():
    rng = np.random.default_rng(1)
    R0, R1 = random_rotations(5, rng), random_rotations(5, rng)
    p0, p1 = torch.tensor(rng.normal(size=(5, 3))), torch.tensor(rng.normal(size=(5, 3)))
    h = 1e-6
    for s in (0.1, 0.5, 0.9):
        Ra, pa, w, v = se3_geodesic(R0, p0, R1, p1, torch.full((5,), s, dtype=torch.float64))
        Rb, pb, _, _ = se3_geodesic(R0, p0, R1, p1, torch.full((5,), s + h, dtype=torch.float64))
        assert torch.allclose(so3_log(Ra.transpose(-1, -2) @ Rb) / h, w, atol=1e-5)  # body frame
        assert torch.allclose((Rb - Ra) / h, Ra @ hat(w), atol=1e-5)  # dR/ds = R_s [omega]_x
        assert torch.allclose((pb - pa) / h, v, atol=1e-6)
    # a full Euler step along the velocity lands on the end point
    x = GeodesicSE3Path.step(poses(R0, p0), torch.cat([w, v], -1), 1.0)
    assert torch.allclose(x, poses(R1, p1), atol=1e-8)


class OracleVelocity(nn.Module):
    """Normalised geodesic velocity from the current poses to fixed poses x1, over the remaining time."""

    def __init__(self, model: RiemannianFlowMatching, x1: torch.Tensor) -> None:
        super().__init__()
        self._model = [model]  # not a submodule (the model owns this one)
        self.x1 = x1

    def forward(self, flat, c, s):
        model = self._model[0]
        x = model.coords.from_flat(flat)
        R, p = x[..., :3, :3], x[..., :3, 3]
        R1, p1 = self.x1[..., :3, :3], self.x1[..., :3, 3]
        rem = (1 - torch.as_tensor(s)).reshape(-1, 1, 1)
        w = so3_log(R.transpose(-1, -2) @ R1) / rem
        v = (p1 - p) / rem
        return (torch.cat([w, v], -1) * model._metric()).reshape(flat.shape[0], -1)


@pytest.mark.parametrize("solver", ["euler", "midpoint"])
def test_rfm_oracle_sampling_reaches_the_target_and_loss_target(solver):
    rng = np.random.default_rng(2)
    T = 4
    spec = TaskSpec("pouring", "SE3", T, (4, 4), 8)
    model = RiemannianFlowMatching(RFMConfig(velocity_hidden=(8,), text_hidden=(8,), batch_size=5, solver=solver,
                                             ode_steps=7, base_std=0.5), spec)
    x = poses(random_rotations(3 * T, rng, 0.3).reshape(3, T, 3, 3).float(),
              torch.tensor(rng.normal(size=(3, T, 3)), dtype=torch.float32))
    model.setup_data({"x": x})
    model.velocity = OracleVelocity(model, x[1])
    model.attach_text_encoder(FakeEncoder(8))
    out = model.sample(["a"], 3, torch.Generator().manual_seed(0))
    assert out.shape == (1, 3, T, 4, 4)
    assert torch.allclose(out, x[1].expand_as(out), atol=1e-4)
    R = out[..., :3, :3].double()
    assert (R.transpose(-1, -2) @ R - torch.eye(3, dtype=torch.float64)).abs().max() < 1e-5
    # the loss regresses exactly this oracle velocity at s (s = 0 is the geodesic's own velocity)
    batch = {"x": x, "pairs": torch.tensor([[1, 0]]), "text_vecs": torch.zeros(1, 8), "generator": torch.Generator()}
    loss, _ = model.compute_loss(batch)
    assert loss.item() < 1e-6


# ---- data (x_1 / x_0) parameterisations ------------------------------------------------------
class ConstantPrediction(nn.Module):
    """A "net" that always predicts one fixed flat vector (a perfect data predictor for one target)."""

    def __init__(self, flat: torch.Tensor) -> None:
        super().__init__()
        self.flat = flat

    def forward(self, x, c, s):
        return self.flat.expand(x.shape[0], -1)


@pytest.mark.parametrize("solver", ["euler", "midpoint"])
def test_fm_data_prediction_lands_on_the_prediction_and_loss_is_zero(solver):
    spec = TaskSpec("toy2d", "R2", 5, (2,), 8)
    model = FlowMatching(FMConfig(velocity_hidden=(8,), text_hidden=(8,), batch_size=4, prediction="data",
                                  solver=solver, ode_steps=6), spec)
    x = torch.randn(3, 5, 2, generator=torch.Generator().manual_seed(0))
    model.setup_data({"x": x})
    model.velocity = ConstantPrediction(model.coords.to_flat(x[2:3]))
    model.attach_text_encoder(FakeEncoder(8))
    out = model.sample(["a"], 4, torch.Generator().manual_seed(1))
    assert torch.allclose(out, x[2].expand_as(out), atol=1e-4)  # straight path to x1_hat: exact at s = 1
    batch = {"x": x, "pairs": torch.tensor([[2, 0]]), "text_vecs": torch.zeros(1, 8), "generator": torch.Generator()}
    assert model.compute_loss(batch)[0].item() < 1e-10


def test_ddpm_x0_prediction_returns_the_point_mass():
    spec = TaskSpec("toy2d", "R2", 6, (2,), 8)
    model = DDPM(DDPMConfig(hidden=(8,), text_hidden=(8,), diffusion_steps=30, batch_size=4, prediction="x0"), spec)
    x = torch.randn(3, 6, 2, generator=torch.Generator().manual_seed(0))
    model.setup_data({"x": x})
    model.eps_net = ConstantPrediction(model.coords.to_flat(x[:1]))
    model.attach_text_encoder(FakeEncoder(8))
    out = model.sample(["a", "b"], 5, torch.Generator().manual_seed(1))
    assert torch.allclose(out, x[0].expand_as(out), atol=1e-4)
    batch = {"x": x, "pairs": torch.tensor([[0, 0]]), "text_vecs": torch.zeros(1, 8), "generator": torch.Generator()}
    assert model.compute_loss(batch)[0].item() < 1e-10


@pytest.mark.parametrize("solver", ["euler", "midpoint"])
def test_rfm_data_prediction_follows_the_geodesic_to_the_prediction(solver):
    rng = np.random.default_rng(3)
    T = 4
    spec = TaskSpec("pouring", "SE3", T, (4, 4), 8)
    model = RiemannianFlowMatching(RFMConfig(velocity_hidden=(8,), text_hidden=(8,), batch_size=5, solver=solver,
                                             ode_steps=7, base_std=0.5, prediction="data"), spec)
    x = poses(random_rotations(3 * T, rng, 0.3).reshape(3, T, 3, 3).float(),
              torch.tensor(rng.normal(size=(3, T, 3)), dtype=torch.float32))
    model.setup_data({"x": x})
    model.velocity = ConstantPrediction(model.coords.to_flat(x[1:2]))
    model.attach_text_encoder(FakeEncoder(8))
    out = model.sample(["a"], 3, torch.Generator().manual_seed(0))
    assert torch.allclose(out, x[1].expand_as(out), atol=1e-4)
    batch = {"x": x, "pairs": torch.tensor([[1, 0]]), "text_vecs": torch.zeros(1, 8), "generator": torch.Generator()}
    assert model.compute_loss(batch)[0].item() < 1e-10


@pytest.mark.parametrize("prediction", ["velocity", "data"])
def test_rfm_sampling_in_component_major_layout_gives_the_same_samples(prediction):
    """RFM.sample keeps its ODE state as component-major views; integrating with contiguous (B, T, 4, 4) poses
    at every step (the straightforward layout) must give bit-identical samples, and the result is contiguous."""
    from mmfp.core import noise
    from mmfp.methods.solvers import ODESolver

    rng = np.random.default_rng(4)
    T, n = 6, 5
    spec = TaskSpec("pouring", "SE3", T, (4, 4), 8)
    model = RiemannianFlowMatching(RFMConfig(velocity_hidden=(16, 16), text_hidden=(8,), batch_size=5,
                                             ode_steps=5, prediction=prediction), spec)
    x = poses(random_rotations(4 * T, rng, 0.5).reshape(4, T, 3, 3).float(),
              torch.tensor(rng.normal(size=(4, T, 3)), dtype=torch.float32))
    model.setup_data({"x": x})
    model.attach_text_encoder(FakeEncoder(8))
    model.eval()
    out = model.sample(["a", "b"], n, noise.TextStreams.seeded([3, 4], n))
    assert out.is_contiguous() and out.shape == (2, n, T, 4, 4)
    c = model.text_vectors(["a", "b"]).repeat_interleave(n, dim=0)
    solver = ODESolver(lambda y, s: model.predict_velocity(y, c, s), step=model.path.step)
    with torch.no_grad():
        ref = solver.sample(model.base_sample(2 * n, noise.TextStreams.seeded([3, 4], n)), method="midpoint", steps=5)
    assert torch.equal(out, ref.reshape(2, n, T, 4, 4))
