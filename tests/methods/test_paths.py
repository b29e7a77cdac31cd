"""Probability paths in closed form: scheduler derivatives, the straight path, the data-prediction
velocity, the diffusion paths' floors and the SE(3) geodesic."""

from __future__ import annotations

import math

import pytest
import torch

from mmfp.core.geometry import so3_exp, so3_log
from mmfp.errors import MMFPError
from mmfp.methods.paths import (
    AffineProbPath,
    CondOTProbPath,
    CondOTScheduler,
    GeodesicSE3Path,
    VEScheduler,
    VPScheduler,
    poses,
)

F64 = torch.float64
SCHEDULERS = {
    "condot": CondOTScheduler(),
    "ve": VEScheduler(sigma_max=3.0, sigma_min=1e-8, time_eps=1e-6),
    "vp1": VPScheduler(k=5.0, sigma_min=1e-8, time_eps=1e-6),
    "vp2": VPScheduler(k=0.5, sigma_min=1e-8, time_eps=1e-6),
}


def _draws(n: int = 64, d: int = 3, seed: int = 0):
    g = torch.Generator().manual_seed(seed)
    x0 = torch.randn(n, d, generator=g, dtype=F64)
    x1 = torch.randn(n, d, generator=g, dtype=F64)
    s = torch.rand(n, generator=g, dtype=F64) * 0.98 + 0.01
    return x0, x1, s


@pytest.mark.parametrize("name", sorted(SCHEDULERS))
def test_scheduler_derivatives_are_finite_differences(name):
    sched = SCHEDULERS[name]
    s = torch.linspace(0.01, 0.99, 50, dtype=F64)
    h = 1e-6
    out, up, down = sched(s), sched(s + h), sched(s - h)
    assert torch.allclose(out.d_alpha, (up.alpha - down.alpha) / (2 * h), atol=1e-6)
    assert torch.allclose(out.d_sigma, (up.sigma - down.sigma) / (2 * h), atol=1e-6)


def test_scheduler_values():
    s = torch.tensor([0.0, 0.5], dtype=F64)
    ot = CondOTScheduler()(s)
    assert torch.equal(ot.alpha, s) and torch.equal(ot.sigma, 1 - s)
    ve = VEScheduler(sigma_max=3.0)(s)
    assert torch.allclose(ve.sigma, torch.tensor([3.0, 1.5], dtype=F64)) and torch.equal(ve.alpha, torch.ones_like(s))
    vp = VPScheduler(k=5.0)(torch.linspace(0, 0.99, 50, dtype=F64))
    assert torch.allclose(vp.alpha**2 + vp.sigma**2, torch.ones(50, dtype=F64), atol=1e-12)


def test_gaussian_schedulers_clamp_time_and_floor_sigma():
    ve = VEScheduler(sigma_max=3.0, sigma_min=1e-2, time_eps=1e-3)
    one = ve(torch.tensor([1.0, 0.9999], dtype=F64))
    assert torch.allclose(one.sigma, torch.full((2,), 1e-2, dtype=F64))  # 3 * 1e-3 < sigma_min: floored
    assert torch.equal(one.d_sigma, torch.zeros(2, dtype=F64))  # constant on the floor
    assert float(ve(torch.tensor(0.5)).d_sigma) == -3.0
    vp = VPScheduler(k=5.0, sigma_min=1e-4, time_eps=1e-3)
    assert torch.equal(vp(torch.tensor([1.0], dtype=F64)).alpha, vp(torch.tensor([1 - 1e-3], dtype=F64)).alpha)
    assert ve.s_max == 1 - 1e-3 and CondOTScheduler().s_max == 1.0
    assert VEScheduler()(torch.tensor([0, 1])).sigma.dtype == torch.get_default_dtype()  # integer times
    with pytest.raises(MMFPError, match="time_eps"):
        VPScheduler(time_eps=1.0)
    with pytest.raises(MMFPError, match="sigma_min"):
        VEScheduler(sigma_min=0.0)


def test_condot_path_is_the_straight_line():
    x0, x1, s = _draws()
    path = CondOTProbPath()
    out = path.sample(x0, x1, s)
    assert torch.allclose(out.x_s, (1 - s[:, None]) * x0 + s[:, None] * x1)
    assert torch.equal(out.dx_s, x1 - x0)
    assert torch.allclose(path.sample(x0, x1, torch.zeros(64, dtype=F64)).x_s, x0)
    assert torch.allclose(path.sample(x0, x1, torch.ones(64, dtype=F64)).x_s, x1)
    assert path.sigma0 == 1.0


@pytest.mark.parametrize("name", sorted(SCHEDULERS))
def test_target_is_derivative_of_the_path_and_velocity_from_x1(name):
    path = CondOTProbPath() if name == "condot" else AffineProbPath(SCHEDULERS[name])
    x0, x1, s = _draws()
    h = 1e-6
    out = path.sample(x0, x1, s)
    fd = (path.sample(x0, x1, s + h).x_s - path.sample(x0, x1, s - h).x_s) / (2 * h)
    assert torch.allclose(out.dx_s, fd, atol=1e-6, rtol=1e-6)
    # the conditional field at x_s towards x_1 is the target (what a perfect data predictor integrates)
    assert torch.allclose(path.velocity_from_x1(out.x_s, x1, s), out.dx_s, atol=1e-9)


def test_condot_closed_forms_equal_the_general_affine_forms():
    x0, x1, s = _draws()
    closed, general = CondOTProbPath(), AffineProbPath(CondOTScheduler())
    a, b = closed.sample(x0, x1, s), general.sample(x0, x1, s)
    assert torch.allclose(a.x_s, b.x_s) and torch.allclose(a.dx_s, b.dx_s)
    x1_hat = torch.randn(64, 3, dtype=F64)
    assert torch.allclose(closed.velocity_from_x1(a.x_s, x1_hat, s), general.velocity_from_x1(a.x_s, x1_hat, s))
    assert torch.allclose(closed.velocity_from_x1(a.x_s, x1_hat, s), (x1_hat - a.x_s) / (1 - s[:, None]))


def test_velocity_from_x1_clamps_the_remaining_time():
    x, x1_hat = torch.zeros(2, 3), torch.ones(2, 3)
    u = CondOTProbPath().velocity_from_x1(x, x1_hat, torch.tensor(1.0), min_sigma=1e-3)
    assert torch.allclose(u, torch.full((2, 3), 1e3))
    u = CondOTProbPath().velocity_from_x1(x, x1_hat, torch.tensor(0.75))  # scalar s: (x1 - x) / 0.25
    assert torch.allclose(u, torch.full((2, 3), 4.0))


def test_sigma0_and_training_times():
    assert AffineProbPath(VEScheduler(sigma_max=3.0)).sigma0 == pytest.approx(3.0)
    assert AffineProbPath(VPScheduler(k=5.0)).sigma0 == pytest.approx(math.sqrt(1 - math.exp(-10)))
    path = AffineProbPath(VEScheduler(time_eps=0.25))
    s = path.sample_times(10000, torch.Generator().manual_seed(0))
    assert s.shape == (10000,) and s.min() >= 0 and s.max() < 0.75 and s.max() > 0.74


# ---- SE(3) -----------------------------------------------------------------------------------
def _random_poses(n: int, seed: int) -> torch.Tensor:
    g = torch.Generator().manual_seed(seed)
    return poses(so3_exp(torch.randn(n, 3, generator=g, dtype=F64)), torch.randn(n, 3, generator=g, dtype=F64))


def test_se3_geodesic_endpoints_velocity_and_step():
    path = GeodesicSE3Path()
    x0, x1 = _random_poses(8, 0), _random_poses(8, 1)
    start, end = path.sample(x0, x1, torch.zeros(8, dtype=F64)), path.sample(x0, x1, torch.ones(8, dtype=F64))
    assert torch.allclose(start.x_s, x0, atol=1e-10) and torch.allclose(end.x_s, x1, atol=1e-8)
    assert start.dx_s.shape == (8, 6)
    w = so3_log(x0[:, :3, :3].transpose(-1, -2) @ x1[:, :3, :3])
    assert torch.allclose(start.dx_s, torch.cat([w, x1[:, :3, 3] - x0[:, :3, 3]], -1))
    mid = path.sample(x0, x1, torch.full((8,), 0.3, dtype=F64))
    assert torch.allclose(mid.dx_s, start.dx_s)  # constant body-frame velocity
    assert torch.allclose(path.step(x0, start.dx_s, 0.3), mid.x_s, atol=1e-10)
    assert torch.allclose(path.step(x0, start.dx_s, 1.0), x1, atol=1e-8)
    # towards x1 over the remaining time: the geodesic's own velocity, anywhere along it
    assert torch.allclose(path.velocity_from_x1(mid.x_s, x1, torch.tensor(0.3, dtype=F64)), mid.dx_s, atol=1e-8)
