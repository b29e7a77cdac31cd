"""SO(3)/SE(3) maps against Pinocchio, and the protocol distances in closed form."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest
import torch

from mmfp.core.geometry import (
    gram_schmidt,
    mean_squared_jerk,
    project_to_so3,
    rotation_angle_sq,
    se3_step_distance_sq,
    so3_exp,
    so3_log,
    trajectory_distance_sq,
)
from mmfp.core.representation import TrajectoryCoordinates


def test_exp_matches_pinocchio():
    rng = np.random.default_rng(0)
    for _ in range(20):
        w = rng.normal(size=3) * rng.uniform(0, 3)
        R = so3_exp(torch.tensor(w, dtype=torch.float64)).numpy()
        np.testing.assert_allclose(R, pin.exp3(w), atol=1e-10)


def test_log_inverts_exp_including_near_zero_and_pi():
    angles = [0.0, 1e-9, 1e-4, 0.5, 2.0, np.pi - 1e-3, np.pi - 1e-6]
    rng = np.random.default_rng(1)
    for a in angles:
        axis = rng.normal(size=3)
        axis /= np.linalg.norm(axis)
        w = torch.tensor(axis * a, dtype=torch.float64)
        w2 = so3_log(so3_exp(w))
        R1, R2 = so3_exp(w), so3_exp(w2)
        assert torch.allclose(R1, R2, atol=1e-6), a
        np.testing.assert_allclose(np.linalg.norm(w2.numpy()), a, atol=1e-5)


def test_log_matches_pinocchio():
    rng = np.random.default_rng(2)
    for _ in range(20):
        R = pin.exp3(rng.normal(size=3))
        np.testing.assert_allclose(so3_log(torch.tensor(R)).numpy(), pin.log3(R), atol=1e-8)


def test_se3_distance_closed_form():
    X = torch.eye(4, dtype=torch.float64)
    Y = torch.eye(4, dtype=torch.float64)
    Y[:3, :3] = so3_exp(torch.tensor([0.0, 0.0, 0.3], dtype=torch.float64))
    Y[:3, 3] = torch.tensor([0.1, -0.2, 0.0])
    d = se3_step_distance_sq(X, Y)
    assert torch.allclose(d, torch.tensor(20 * 0.09 + 0.05, dtype=torch.float64))
    # trajectory distance is the mean over time
    x = X.expand(5, 4, 4)
    y = torch.stack([X, X, Y, Y, X])
    assert torch.allclose(trajectory_distance_sq(x, y, "SE3"), 2 * d / 5)


def test_rotation_angle_gradient_finite_at_identity():
    w = torch.zeros(3, dtype=torch.float64, requires_grad=True)
    rotation_angle_sq(so3_exp(w)).backward()
    assert torch.isfinite(w.grad).all()


def test_gram_schmidt_and_projection_give_rotations():
    a, b = torch.randn(10, 3), torch.randn(10, 3)
    for R in (gram_schmidt(a, b), project_to_so3(torch.randn(10, 3, 3))):
        assert torch.allclose(R.transpose(-1, -2) @ R, torch.eye(3).expand(10, 3, 3), atol=1e-5)
        assert torch.allclose(torch.linalg.det(R), torch.ones(10), atol=1e-5)


def test_jerk_zero_for_quadratic_and_known_for_cubic():
    t = torch.arange(50, dtype=torch.float64)
    quad = torch.stack([t**2, 3 * t], -1)[None]
    assert mean_squared_jerk(quad, "R2").item() == pytest.approx(0.0, abs=1e-12)
    cubic = (t**3)[None, :, None]
    assert mean_squared_jerk(cubic, "R1").item() == pytest.approx(36.0)


@pytest.mark.parametrize("space", ["SE3", "R2"])
def test_coordinates_round_trip(space, pouring, toy2d):
    data = pouring if space == "SE3" else toy2d
    x = data.trajectories.double()
    c = TrajectoryCoordinates(space, data.horizon, tuple(x.shape[2:])).double().fit(x)
    flat = c.to_flat(x)
    assert flat.shape == (x.shape[0], c.dim)
    assert 0.1 < float(flat.std()) < 10
    assert trajectory_distance_sq(c.from_flat(flat), x, space).max() < 1e-10
