"""Shared pieces of the conditional-autoencoder baselines (TCVAE, MMP): plain functions and modules.

- :class:`ConditionalDecoder` f(z, tau): latent (B, m) and text embedding (B, p) -> normalised flat
  trajectory coordinates (B, D) (see :class:`mmfp.core.representation.TrajectoryCoordinates`).
- :func:`sample_pairs`: a minibatch of (demo, text) training pairs.
- :func:`fit_gmm` / :func:`sample_gmm`: a small, seeded EM for a full-covariance Gaussian mixture
  (MMP's latent prior), in torch so that its parameters can live in buffers.
- :func:`pairwise_scale`: half the mean pairwise protocol d^2 among demos (a data-variance unit).
"""

from __future__ import annotations

import math
from typing import Sequence

import torch
from torch import nn

from mmfp.core.geometry import trajectory_distance_sq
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


@torch.no_grad()
def pairwise_scale(x: torch.Tensor, space: str) -> torch.Tensor:
    """Half the mean pairwise d^2 among trajectories x (N, T, *Q) (the total variance for R^n)."""
    n = x.shape[0]
    i, j = torch.triu_indices(n, n, offset=1)
    if i.numel() == 0:
        return torch.ones(())
    d2 = torch.cat([trajectory_distance_sq(x[i[k:k + 64]], x[j[k:k + 64]], space) for k in range(0, i.numel(), 64)])
    return (d2.mean() / 2).clamp_min(1e-8)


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
               generator: torch.Generator | None = None) -> torch.Tensor:
    """n points (n, m) from the mixture (component by ``weights``, then its Gaussian)."""
    comp = torch.multinomial(weights.double(), n, replacement=True, generator=generator)
    eps = torch.randn(n, means.shape[1], generator=generator)
    L = torch.linalg.cholesky(covs.double()).float()
    return means[comp] + (L[comp] @ eps[..., None]).squeeze(-1)
