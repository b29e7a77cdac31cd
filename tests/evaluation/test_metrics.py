"""MMD and bandwidth in closed form."""

from __future__ import annotations

import math

import pytest
import torch

from mmfp.core.geometry import so3_exp
from mmfp.evaluation.metrics import bandwidth, mmd2, mmd2_estimates, pairwise_distance_sq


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


def _brute_force_mmd2(x, y, h, space, unbiased):
    kern = lambda a, b: math.exp(-float(pairwise_distance_sq(a[None], b[None], space)) / h)  # noqa: E731
    n, m = x.shape[0], y.shape[0]
    pairs = [(i, j) for i in range(n) for j in range(n) if not (unbiased and i == j)]
    kxx = sum(kern(x[i], x[j]) for i, j in pairs) / len(pairs)
    kyy = sum(kern(y[i], y[j]) for i in range(m) for j in range(m)) / m ** 2
    kxy = sum(kern(x[i], y[j]) for i in range(n) for j in range(m)) / (n * m)
    return kxx + kyy - 2 * kxy


@pytest.mark.parametrize("space", ["R2", "SE3"])
def test_both_estimates_match_their_pairwise_sums(space):
    gen = torch.Generator().manual_seed(3)
    if space == "R2":
        x, y = torch.randn(6, 5, 2, generator=gen), torch.randn(4, 5, 2, generator=gen) + 0.3
    else:
        def poses(n):
            out = torch.eye(4, dtype=torch.float64).repeat(n, 5, 1, 1)
            out[..., :3, :3] = so3_exp(0.3 * torch.randn(n, 5, 3, generator=gen, dtype=torch.float64))
            out[..., :3, 3] = 0.2 * torch.randn(n, 5, 3, generator=gen, dtype=torch.float64)
            return out
        x, y = poses(6), poses(4)
    biased, unbiased = mmd2_estimates(x, y, 0.7, space)
    assert biased == pytest.approx(_brute_force_mmd2(x, y, 0.7, space, False), rel=1e-9)
    assert unbiased == pytest.approx(_brute_force_mmd2(x, y, 0.7, space, True), rel=1e-9)
    assert mmd2(x, y, 0.7, space) == biased
    # the biased estimate exceeds the unbiased one by exactly (1 - mean k over the distinct pairs of samples) / N
    kxx = torch.exp(-pairwise_distance_sq(x, x, space) / 0.7)
    distinct = (kxx.sum() - kxx.diagonal().sum()) / (6 * 5)
    assert biased - unbiased == pytest.approx(float(1 - distinct) / 6, rel=1e-9)


def test_sample_unbiased_mmd_of_draws_from_the_reference_averages_zero():
    """Samples drawn from the reference demonstrations themselves: the biased estimate's mean is its 1/N term,
    the sample-unbiased one's mean is 0 within its standard error."""
    gen = torch.Generator().manual_seed(0)
    ref = torch.cat([torch.randn(5, 20, 2, generator=gen) * 0.05 + torch.tensor([dx, 0.0])
                     for dx in (0.0, 1.0, 2.0, 3.0)])  # four modes of five demos
    h = bandwidth(ref, "R2")
    draws = [mmd2_estimates(ref[torch.randint(0, 20, (50,), generator=gen)], ref, h, "R2") for _ in range(300)]
    biased = torch.tensor([b for b, _ in draws])
    unbiased = torch.tensor([u for _, u in draws])
    sem = float(unbiased.std()) / len(draws) ** 0.5
    assert abs(float(unbiased.mean())) < 3 * sem
    assert float(biased.mean()) > 10 * sem
    assert (unbiased < 0).any()  # an unbiased estimate of 0 falls below it about half the time


def test_sample_unbiased_mmd_of_one_sample_is_nan():
    biased, unbiased = mmd2_estimates(torch.zeros(1, 3, 2), torch.zeros(2, 3, 2), 1.0, "R2")
    assert biased == pytest.approx(0.0) and math.isnan(unbiased)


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
