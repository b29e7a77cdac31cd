"""MMD and bandwidth in closed form."""

from __future__ import annotations

import math

import pytest
import torch

from mmfp.core.geometry import so3_exp
from mmfp.evaluation.metrics import bandwidth, mmd2, pairwise_distance_sq


def test_identical_sets_give_zero():
    x = torch.randn(12, 30, 2)
    assert mmd2(x, x, 1.0, "R2") == pytest.approx(0.0, abs=1e-12)


def test_single_points_known_value():
    x = torch.zeros(1, 10, 2)
    y = torch.zeros(1, 10, 2) + torch.tensor([0.3, 0.4])  # per-step |d|^2 = 0.25
    h = 0.5
    assert mmd2(x, y, h, "R2") == pytest.approx(2 - 2 * math.exp(-0.25 / h))


def test_known_shift_of_a_two_point_set():
    a = torch.zeros(1, 5, 1)
    b = torch.ones(1, 5, 1)
    x = torch.cat([a, b])  # points 0 and 1
    y = x + 2.0  # points 2 and 3
    h = 1.0
    k = lambda d2: math.exp(-d2 / h)  # noqa: E731
    kxx = (2 * k(0) + 2 * k(1)) / 4
    kxy = (k(4) + k(9) + k(1) + k(4)) / 4
    assert mmd2(x, y, h, "R1") == pytest.approx(2 * kxx - 2 * kxy)


def test_se3_pairwise_and_bandwidth():
    T = 4
    eye = torch.eye(4, dtype=torch.float64).expand(T, 4, 4).clone()
    rot = eye.clone()
    rot[:, :3, :3] = so3_exp(torch.tensor([0.2, 0.0, 0.0], dtype=torch.float64))
    sh = eye.clone()
    sh[:, :3, 3] = torch.tensor([0.0, 0.3, 0.0])
    x = torch.stack([eye, rot, sh])
    d = pairwise_distance_sq(x, x, "SE3")
    assert d[0, 1] == pytest.approx(20 * 0.04)
    assert d[0, 2] == pytest.approx(0.09)
    assert d[1, 2] == pytest.approx(20 * 0.04 + 0.09)
    assert bandwidth(x, "SE3") == pytest.approx((0.8 + 0.09 + 0.89) / 3)


def test_mmd_grows_with_shift():
    x = torch.randn(50, 8, 2) * 0.1
    small = mmd2(x, x + 0.05, 0.1, "R2")
    large = mmd2(x, x + 0.5, 0.1, "R2")
    assert 0 < small < large


def test_fast_se3_pairwise_matches_direct_formula(pouring):
    from mmfp.core.geometry import trajectory_distance_sq

    x = pouring.trajectories[:4].double()
    y = pouring.trajectories[4:7].double()
    fast = pairwise_distance_sq(x, y, "SE3")
    direct = trajectory_distance_sq(x[:, None], y[None], "SE3")
    assert torch.allclose(fast, direct, rtol=1e-6, atol=1e-9)
