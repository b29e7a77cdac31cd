"""Shared pieces of the conditional-autoencoder baselines (TCVAE, MMP): plain functions and modules.

- :class:`ConditionalDecoder` f(z, tau): latent (B, m) and text embedding (B, p) -> normalised flat
  trajectory coordinates (B, D) (see :class:`mmfp.core.representation.TrajectoryCoordinates`).
- :func:`sample_pairs`: a minibatch of (demo, text) training pairs.
- :func:`fit_gmm` / :func:`sample_gmm`: a small, seeded EM for a full-covariance Gaussian mixture
  (MMP's latent prior), in torch so that its parameters can live in buffers.
- :func:`pairwise_scale`: half the mean pairwise protocol d^2 among demos (a data-variance unit); every pair up to
  ``PAIRWISE_EXACT_MAX_PAIRS`` pairs, above that an O(N) closed form (R^n) or a seeded subsample (SE(3) rotations).
"""

from __future__ import annotations

import math
from typing import Sequence

import torch
from torch import nn

from mmfp.core import noise
from mmfp.core.geometry import (
    ROTATION_WEIGHT,
    pose_entries,
    relative_rotation_angle_sq_entries,
    stack_vector,
    trajectory_distance_sq,
)
from mmfp.core.nets import mlp


class ConditionalDecoder(nn.Module):
    """f(z, tau) = MLP([z, tau]): (B, m), (B, p) -> (B, D)."""

    def __init__(self, latent_dim: int, text_dim: int, hidden: Sequence[int], out_dim: int) -> None:
        super().__init__()
        self.net = mlp(latent_dim + text_dim, hidden, out_dim)

    def forward(self, z: torch.Tensor, tau: torch.Tensor) -> torch.Tensor:
        return self.net(torch.cat([z, tau], dim=-1))


def sample_pairs(pairs: torch.Tensor, batch_size: int, generator: torch.Generator | None = None
                 ) -> tuple[torch.Tensor, torch.Tensor]:
    """``batch_size`` rows of ``pairs`` (P, 2) drawn with replacement -> (demo (B,), text (B,))."""
    pick = torch.randint(0, pairs.shape[0], (batch_size,), generator=generator)
    return pairs[pick, 0], pairs[pick, 1]


PAIRWISE_EXACT_MAX_PAIRS = 20_000  # pairwise_scale: every pair up to this many (N <= 200), else O(N) / subsampled
PAIRWISE_SAMPLE_SEED = 0  # its generator for the subsample of pairs (SE(3) rotations above the threshold)
_PAIR_CHUNK = 256  # pairs per batched distance evaluation


def _mean_pairwise_sq_closed_form(a: torch.Tensor) -> torch.Tensor:
    """mean over pairs i < j of mean_t |a_i,t - a_j,t|^2 for a (N, T, k), N >= 2, exactly in O(N):
    sum_{i<j} |a_i - a_j|^2 = N sum_i |a_i - mean|^2, so the mean over the N (N - 1) / 2 pairs is
    2 / (N - 1) sum_i |a_i - mean|^2 (float64 accumulation)."""
    a = a.double()
    dev = a - a.mean(0)
    return 2.0 * (dev**2).sum(-1).mean(-1).sum() / (a.shape[0] - 1)


def _sampled_pairs(n: int, count: int, seed: int) -> tuple[torch.Tensor, torch.Tensor]:
    """``count`` pairs (i, j), i != j, uniform over the n (n - 1) / 2 unordered pairs, from a generator seeded with
    ``seed`` (the global random state is left alone)."""
    gen = torch.Generator().manual_seed(seed)
    i = torch.randint(0, n, (count,), generator=gen)
    j = torch.randint(0, n - 1, (count,), generator=gen)
    return i, j + (j >= i).long()


@torch.no_grad()
def pairwise_scale(x: torch.Tensor, space: str, max_pairs: int = PAIRWISE_EXACT_MAX_PAIRS) -> torch.Tensor:
    """Half the mean pairwise d^2 among trajectories x (N, T, *Q) (the total variance for R^n).

    Up to ``max_pairs`` pairs (N (N - 1) / 2 <= max_pairs): the mean over every pair i < j. Above (the all-pairs
    cost grows as N^2): R^n by the identity of :func:`_mean_pairwise_sq_closed_form` (exact, O(N)); SE(3) the
    position part the same way and the rotation part 20 |log(R_i^T R_j)|^2 averaged over ``max_pairs`` pairs drawn
    uniformly with a generator seeded with ``PAIRWISE_SAMPLE_SEED`` (an unbiased estimate, deterministic; with
    20,000 pairs within a few 0.1 % of the all-pairs value on pouring-like data)."""
    n = x.shape[0]
    n_pairs = n * (n - 1) // 2
    if n_pairs == 0:
        return torch.ones(())
    if n_pairs <= max_pairs:
        i, j = torch.triu_indices(n, n, offset=1)
        d2 = torch.cat([trajectory_distance_sq(x[i[k:k + 64]], x[j[k:k + 64]], space) for k in range(0, i.numel(), 64)])
        return (d2.mean() / 2).clamp_min(1e-8)
    if space != "SE3":
        mean_d2 = _mean_pairwise_sq_closed_form(x)
    else:
        count = max(max_pairs, 1)
        i, j = _sampled_pairs(n, count, PAIRWISE_SAMPLE_SEED)
        R, p = pose_entries(x)  # each (N, T), read once
        rot = 0.0
        for k in range(0, count, _PAIR_CHUNK):
            a, b = i[k:k + _PAIR_CHUNK], j[k:k + _PAIR_CHUNK]
            angle = relative_rotation_angle_sq_entries(tuple(e[a] for e in R), tuple(e[b] for e in R))
            rot += float(angle.double().mean(-1).sum())
        mean_d2 = ROTATION_WEIGHT * rot / count + _mean_pairwise_sq_closed_form(stack_vector(p))
    return (torch.as_tensor(mean_d2, dtype=x.dtype) / 2).clamp_min(1e-8)


def gaussian_kl(mu: torch.Tensor, logvar: torch.Tensor) -> torch.Tensor:
    """KL(N(mu, diag(exp(logvar))) || N(0, I)) per row: (B, m) -> (B,)."""
    return 0.5 * (mu**2 + logvar.exp() - 1.0 - logvar).sum(-1)


# ---- Gaussian mixture prior (EM) -------------------------------------------------------------------
def _log_gauss(z: torch.Tensor, means: torch.Tensor, covs: torch.Tensor) -> torch.Tensor:
    """log N(z_n | means_k, covs_k): z (N, m), means (K, m), covs (K, m, m) -> (N, K)."""
    L = torch.linalg.cholesky(covs)  # (K, m, m)
    diff = (z[:, None, :] - means[None]).unsqueeze(-1)  # (N, K, m, 1)
    sol = torch.linalg.solve_triangular(L[None].expand(z.shape[0], -1, -1, -1), diff, upper=False).squeeze(-1)
    logdet = 2 * torch.log(torch.diagonal(L, dim1=-2, dim2=-1)).sum(-1)  # (K,)
    m = z.shape[1]
    return -0.5 * ((sol**2).sum(-1) + logdet[None] + m * math.log(2 * math.pi))


@torch.no_grad()
def fit_gmm(z: torch.Tensor, n_components: int, iters: int = 300, reg: float = 1e-3, restarts: int = 5,
            generator: torch.Generator | None = None) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, float]:
    """Full-covariance GMM on points z (N, m) by EM with k-means++ starts; the best of ``restarts``.

    ``reg`` is added to every covariance's diagonal, relative to the mean per-dimension variance of z.
    Returns weights (K,), means (K, m), covariances (K, m, m) (float32) and the mean log-likelihood.
    """
    z = z.double()
    N, m = z.shape
    K = max(1, min(int(n_components), N))
    var = z.var(0, unbiased=False).mean().clamp_min(1e-12) if N > 1 else torch.tensor(1.0, dtype=z.dtype)
    eye = torch.eye(m, dtype=z.dtype)
    reg_mat = reg * var * eye
    best = None
    for _ in range(max(1, restarts)):
        # k-means++ initial means
        idx = [int(torch.randint(0, N, (1,), generator=generator))]
        for _k in range(1, K):
            d2 = ((z[:, None] - z[idx][None]) ** 2).sum(-1).min(1).values
            p = d2 / d2.sum() if d2.sum() > 0 else torch.full((N,), 1.0 / N, dtype=z.dtype)
            idx.append(int(torch.multinomial(p, 1, generator=generator)))
        means = z[idx].clone()
        covs = (var * eye).expand(K, m, m).clone() / max(K, 1) ** (2.0 / m) + reg_mat
        weights = torch.full((K,), 1.0 / K, dtype=z.dtype)
        prev = -math.inf
        for _it in range(iters):
            logp = _log_gauss(z, means, covs) + torch.log(weights)[None]
            ll = torch.logsumexp(logp, 1)
            r = torch.exp(logp - ll[:, None])  # (N, K) responsibilities
            nk = r.sum(0) + 1e-10
            weights = nk / N
            means = (r.T @ z) / nk[:, None]
            diff = z[:, None, :] - means[None]
            covs = torch.einsum("nk,nki,nkj->kij", r, diff, diff) / nk[:, None, None] + reg_mat
            cur = float(ll.mean())
            if abs(cur - prev) < 1e-8:
                break
            prev = cur
        score = float(torch.logsumexp(_log_gauss(z, means, covs) + torch.log(weights)[None], 1).mean())
        if best is None or score > best[3]:
            best = (weights, means, covs, score)
    w, mu, cov, score = best
    return w.float(), mu.float(), cov.float(), score


def sample_gmm(weights: torch.Tensor, means: torch.Tensor, covs: torch.Tensor, n: int,
               generator: noise.Noise = None) -> torch.Tensor:
    """n points (n, m) from the mixture (component by ``weights``, then its Gaussian)."""
    comp = noise.multinomial(weights.double(), n, generator)
    eps = noise.randn((n, means.shape[1]), generator)
    L = torch.linalg.cholesky(covs.double()).float()
    return means[comp] + (L[comp] @ eps[..., None]).squeeze(-1)
