"""ODE solvers in closed form (vector space and SO(3) x R^3), and the latent flow's text pieces:
the paraphrase regulariser and encoding each distinct text once."""

from __future__ import annotations

import math

import pytest
import torch

from mmfp.core.geometry import so3_exp
from mmfp.methods.paths import GeodesicSE3Path, poses
from mmfp.methods.solvers import ODESolver
from mmfp.methods.text_conditioning import encode_distinct, paraphrase_regulariser


@pytest.mark.parametrize("method,tol", [("euler", 0.05), ("midpoint", 2e-3), ("rk4", 1e-6), ("dopri5", 1e-4)])
def test_linear_ode(method, tol):
    z0 = torch.ones(4, 2, dtype=torch.float64)
    out = ODESolver(lambda z, s: 0.7 * z).sample(z0, method=method, steps=20)
    assert torch.allclose(out, z0 * math.exp(0.7), rtol=tol)


def test_time_dependent_velocity_and_path():
    z0 = torch.zeros(3, 1, dtype=torch.float64)
    path = ODESolver(lambda z, s: 2 * s * torch.ones_like(z)).sample(z0, method="rk4", steps=10, return_path=True)
    assert path.shape == (11, 3, 1)
    assert torch.allclose(path[-1], torch.ones(3, 1, dtype=torch.float64))
    assert torch.allclose(path[5], torch.full((3, 1), 0.25, dtype=torch.float64))
    adaptive = ODESolver(lambda z, s: 2 * s * torch.ones_like(z)).sample(z0, method="dopri5", steps=4, return_path=True)
    assert adaptive.shape == (5, 3, 1) and torch.allclose(adaptive[2], path[5], atol=1e-6)


def test_unknown_solver():
    with pytest.raises(ValueError, match="unknown ODE solver"):
        ODESolver(lambda z, s: z).sample(torch.zeros(1, 1), method="leapfrog")


@pytest.mark.parametrize("method", ["euler", "midpoint", "rk4"])
def test_manifold_step_integrates_a_constant_body_velocity_exactly(method):
    """dR/ds = R [w]_x, dp/ds = v from the identity: R_1 = exp(w), p_1 = v for every fixed-step method."""
    g = torch.Generator().manual_seed(0)
    u = torch.randn(5, 6, generator=g, dtype=torch.float64)
    x0 = poses(torch.eye(3, dtype=torch.float64).expand(5, 3, 3), torch.zeros(5, 3, dtype=torch.float64))
    out = ODESolver(lambda x, s: u, step=GeodesicSE3Path.step).sample(x0, method=method, steps=7)
    assert torch.allclose(out, poses(so3_exp(u[:, :3]), u[:, 3:]), atol=1e-10)
    with pytest.raises(ValueError, match="dopri5"):
        ODESolver(lambda x, s: u, step=GeodesicSE3Path.step).sample(x0, method="dopri5")


def test_paraphrase_regulariser_closed_form():
    h = torch.nn.Linear(4, 2)
    g = torch.Generator().manual_seed(0)
    c, cp = torch.randn(6, 4, generator=g), torch.randn(6, 4, generator=g)
    expected = ((h.weight @ (c - cp).T) ** 2).sum(0).mean()  # the bias cancels
    assert torch.allclose(paraphrase_regulariser(h, c, cp), expected, atol=1e-6)
    assert float(paraphrase_regulariser(h, c[:0], cp[:0])) == 0.0


def test_encode_distinct_calls_once_and_repeats_rows():
    calls = []

    def encode(texts: list[str]) -> torch.Tensor:
        calls.append(texts)
        return torch.tensor([[float(len(t))] for t in texts])

    out = encode_distinct(encode, ["bb", "a", "bb", "ccc", "a"])
    assert calls == [["bb", "a", "ccc"]]
    assert out.squeeze(-1).tolist() == [2.0, 1.0, 2.0, 3.0, 1.0]
