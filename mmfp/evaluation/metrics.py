"""Scores of the evaluation protocol: MMD with a fixed Gaussian bandwidth, jerk.

Trajectory distance d^2(x, y) = mean over time steps of the per-step squared distance
(R^n: |q - q'|^2; SE(3): 20 |log(R^T R')|^2 + |p - p'|^2), see :mod:`mmfp.geometry`.
"""

from __future__ import annotations

import torch

from mmfp.core.geometry import ROTATION_WEIGHT, mean_squared_jerk


def pairwise_distance_sq(x: torch.Tensor, y: torch.Tensor, space: str) -> torch.Tensor:
    """d^2 for every pair: x (N, T, *Q), y (M, T, *Q) -> (N, M), float64."""
    x, y = x.double(), y.double()
    if space != "SE3":
        T = x.shape[1]
        a, b = x.reshape(x.shape[0], -1), y.reshape(y.shape[0], -1)
        d = (a * a).sum(-1)[:, None] + (b * b).sum(-1)[None, :] - 2.0 * a @ b.T
        return d.clamp_min(0.0) / T
    # Positions: the time-mean of |p_t - p'_t|^2 is the R^n distance of the flattened positions (one matmul, no
    # (T, N, M) array). Rotations: tr(Rx^T Ry) is the dot product of the flattened rotations, so theta_t =
    # acos((tr - 1) / 2) for every pair and step is one batched matmul over time, then in-place elementwise passes;
    # in float64 acos is accurate to ~1e-8 rad even for tiny angles.
    T = x.shape[1]
    px, py = x[..., :3, 3].reshape(x.shape[0], T * 3), y[..., :3, 3].reshape(y.shape[0], T * 3)
    pos = ((px * px).sum(-1)[:, None] + (py * py).sum(-1)[None, :] - 2.0 * px @ py.T).clamp_min(0.0) / T
    rx = x[..., :3, :3].reshape(x.shape[0], T, 9).transpose(0, 1)  # (T, N, 9)
    ry = y[..., :3, :3].reshape(y.shape[0], T, 9).transpose(0, 1)  # (T, M, 9)
    half = torch.full((1, 1, 1), -0.5, dtype=torch.float64)
    theta = torch.baddbmm(half, rx, ry.transpose(1, 2), alpha=0.5).clamp_(-1.0, 1.0).arccos_()  # (T, N, M)
    rot = theta.mul_(theta).mean(0)
    return rot.mul_(ROTATION_WEIGHT).add_(pos)


def bandwidth(demos: torch.Tensor, space: str) -> float:
    """Mean pairwise squared distance among distinct demonstrations (the protocol's fixed h)."""
    d = pairwise_distance_sq(demos, demos, space)
    n = d.shape[0]
    off = ~torch.eye(n, dtype=torch.bool)
    return float(d[off].mean())


def mmd2(x: torch.Tensor, y: torch.Tensor, h: float, space: str) -> float:
    """Biased (V-statistic) MMD^2 with kernel exp(-d^2 / h): x (N, T, *Q) samples, y (M, T, *Q) reference."""
    return mmd2_estimates(x, y, h, space)[0]


def mmd2_estimates(x: torch.Tensor, y: torch.Tensor, h: float, space: str) -> tuple[float, float]:
    """(biased, sample-unbiased) MMD^2 of samples x (N, T, *Q) against the reference y (M, T, *Q), one kernel pass.

    biased (the protocol's, the paper's): mean k(x, x') over all N^2 pairs, each sample's k(x, x) = 1 included,
    + mean k(y, y') - 2 mean k(x, y). Its expectation is MMD^2 + (1 - E k(x, x')) / N: with N = 100 samples
    that 1/N term is as large as the whole number when the reference is a broad set (level 1), and it is smaller
    for samplers whose samples resemble each other. sample-unbiased: the same with k(x, x') averaged over the
    N (N - 1) pairs of distinct samples, so that its expectation is exactly MMD^2 between the sampler and the
    reference demonstrations taken as they are (the reference is fixed, not a sample, so its own pairs stay in):
    a sampler that draws the reference demonstrations themselves scores 0 on average; single values can be < 0.
    With one sample there are no distinct pairs, and the sample-unbiased value is NaN."""
    n = x.shape[0]
    kxx_matrix = torch.exp(-pairwise_distance_sq(x, x, space) / h)
    kxx_sum, kxx_trace = kxx_matrix.sum(), kxx_matrix.diagonal().sum()
    kyy = torch.exp(-pairwise_distance_sq(y, y, space) / h).mean()
    kxy = torch.exp(-pairwise_distance_sq(x, y, space) / h).mean()
    biased = kxx_sum / (n * n) + kyy - 2 * kxy
    if n < 2:
        return float(biased), float("nan")
    unbiased = (kxx_sum - kxx_trace) / (n * (n - 1)) + kyy - 2 * kxy
    return float(biased), float(unbiased)


def jerk(x: torch.Tensor, space: str) -> float:
    """Mean over trajectories of the mean squared jerk (third difference per step): (N, T, *Q) -> float."""
    return float(mean_squared_jerk(x.double(), space).mean())
