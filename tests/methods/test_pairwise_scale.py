"""pairwise_scale: every pair up to the threshold (unchanged results), the O(N) closed form for R^n above it, and a
seeded subsample of pairs for SE(3) rotations above it (deterministic, close to the all-pairs value, bounded work)."""

from __future__ import annotations

import pytest
import torch

import mmfp.methods.conditional_decoder as cd
from mmfp.core.geometry import so3_exp, trajectory_distance_sq
from mmfp.methods.conditional_decoder import PAIRWISE_EXACT_MAX_PAIRS, pairwise_scale


def all_pairs(x: torch.Tensor, space: str) -> torch.Tensor:
    """Half the mean d^2 over every pair i < j, as first written (chunks of 64 pairs)."""
    n = x.shape[0]
    i, j = torch.triu_indices(n, n, offset=1)
    d2 = torch.cat([trajectory_distance_sq(x[i[k:k + 64]], x[j[k:k + 64]], space) for k in range(0, i.numel(), 64)])
    return (d2.mean() / 2).clamp_min(1e-8)


def se3_demos(n: int, T: int = 12, seed: int = 0) -> torch.Tensor:
    g = torch.Generator().manual_seed(seed)
    x = torch.zeros(n, T, 4, 4)
    x[..., :3, :3] = so3_exp(torch.randn(n, 1, 3, generator=g) + 0.1 * torch.randn(n, T, 3, generator=g))
    x[..., :3, 3] = torch.randn(n, 1, 3, generator=g) + 0.05 * torch.randn(n, T, 3, generator=g)
    x[..., 3, 3] = 1.0
    return x


def test_threshold_keeps_every_task_on_all_pairs():
    assert PAIRWISE_EXACT_MAX_PAIRS >= 200 * 199 // 2


@pytest.mark.parametrize("space", ["SE3", "R2"])
def test_below_threshold_equals_all_pairs(space, pouring, toy2d):
    x = (pouring if space == "SE3" else toy2d).trajectories
    assert torch.equal(pairwise_scale(x, space), all_pairs(x, space))
    assert float(pairwise_scale(x[:1], space)) == 1.0  # no pairs


def test_euclidean_closed_form_above_threshold(toy2d):
    x = toy2d.trajectories
    exact = all_pairs(x, "R2")
    closed = pairwise_scale(x, "R2", max_pairs=10)
    assert closed.dtype == exact.dtype
    assert float(closed) == pytest.approx(float(exact), rel=1e-6)


def test_se3_subsample_above_threshold_is_close_and_deterministic():
    x = se3_demos(80)  # 3160 pairs
    exact = all_pairs(x, "SE3")
    state = torch.get_rng_state()
    sub = pairwise_scale(x, "SE3", max_pairs=2000)
    assert torch.equal(torch.get_rng_state(), state)  # the global generator is left alone
    assert torch.equal(pairwise_scale(x, "SE3", max_pairs=2000), sub)
    assert float(sub) == pytest.approx(float(exact), rel=0.03)


def test_se3_work_is_bounded_above_threshold(monkeypatch):
    x = se3_demos(1000, T=4)  # ~500k pairs: all of them would be 4 * 499500 angle evaluations
    evaluated = []
    original = cd.relative_rotation_angle_sq_entries

    def counting(A, B):
        out = original(A, B)
        evaluated.append(out.numel())
        return out

    monkeypatch.setattr(cd, "relative_rotation_angle_sq_entries", counting)
    monkeypatch.setattr(cd, "trajectory_distance_sq", None)  # the all-pairs path is not taken
    value = pairwise_scale(x, "SE3", max_pairs=5000)
    assert sum(evaluated) == 5000 * 4
    assert torch.isfinite(value) and float(value) > 0
