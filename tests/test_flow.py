"""Probability path and ODE solvers in closed form."""

from __future__ import annotations

import math

import pytest
import torch

from mmfp.methods.solvers import integrate, straight_path


def test_straight_path_ends_and_velocity():
    z0, z1 = torch.randn(6, 3), torch.randn(6, 3)
    zs, v = straight_path(z0, z1, torch.zeros(6))
    assert torch.allclose(zs, z0) and torch.allclose(v, z1 - z0)
    zs, _ = straight_path(z0, z1, torch.ones(6))
    assert torch.allclose(zs, z1)
    zs, _ = straight_path(z0, z1, torch.full((6,), 0.25))
    assert torch.allclose(zs, 0.75 * z0 + 0.25 * z1)


@pytest.mark.parametrize("method,tol", [("euler", 0.05), ("midpoint", 2e-3), ("rk4", 1e-6), ("dopri5", 1e-4)])
def test_linear_ode(method, tol):
    z0 = torch.ones(4, 2, dtype=torch.float64)
    out = integrate(lambda z, s: 0.7 * z, z0, method=method, steps=20)
    assert torch.allclose(out, z0 * math.exp(0.7), rtol=tol)


def test_time_dependent_velocity_and_path():
    z0 = torch.zeros(3, 1, dtype=torch.float64)
    path = integrate(lambda z, s: 2 * s * torch.ones_like(z), z0, method="rk4", steps=10, return_path=True)
    assert path.shape == (11, 3, 1)
    assert torch.allclose(path[-1], torch.ones(3, 1, dtype=torch.float64))
    assert torch.allclose(path[5], torch.full((3, 1), 0.25, dtype=torch.float64))


def test_unknown_solver():
    with pytest.raises(ValueError, match="unknown ODE solver"):
        integrate(lambda z, s: z, torch.zeros(1, 1), method="leapfrog")
