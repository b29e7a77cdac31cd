"""The region of text-embedding space a latent flow was trained on, and keeping new texts inside it.

After training, :class:`TextSupport` keeps the embeddings tau = h(c) of the training texts (the *anchors*) and a
radius r: the ``quantile`` of the distances from each training paraphrase's tau to its own text's anchor. For a new
tau, ``score(tau) = min_k |tau - anchor_k| / r``: at most 1 when the text lies as close to a training text as that
text's own paraphrases do, above 1 when it lies where the flow has never been conditioned (out of distribution).
``project`` moves an out-of-distribution tau onto the ball of radius r around its nearest anchor (in-distribution
taus are returned unchanged), so the flow is never asked for a condition it was not trained on.

Pure maths on tensors: anchors (K, p), radius (), taus (B, p). A support with no anchors (a model trained without
paraphrases, or a checkpoint written before this module) scores every text 0 and projects nothing.
"""

from __future__ import annotations

import torch
from torch import nn


class TextSupport(nn.Module):
    """Anchors (K, p) and radius r of the text conditions a flow was trained on; saved with the model."""

    def __init__(self, dim: int) -> None:
        super().__init__()
        self.dim = int(dim)
        self.register_buffer("anchors", torch.zeros(0, self.dim))
        self.register_buffer("radius", torch.tensor(float("inf")))

    @property
    def fitted(self) -> bool:
        return self.anchors.shape[0] > 0 and bool(torch.isfinite(self.radius))

    @torch.no_grad()
    def fit(self, tau_texts: torch.Tensor, tau_paraphrases: torch.Tensor, owner: torch.Tensor,
            quantile: float) -> None:
        """tau_texts (K, p) of the training texts; tau_paraphrases (P, p) of their training paraphrases, owner (P,)
        the index of each one's text. Without paraphrases the support stays unfitted (nothing to calibrate on)."""
        self.anchors = tau_texts.detach().clone().float()
        if tau_paraphrases.shape[0] == 0:
            self.radius = torch.tensor(float("inf"))
            return
        d = torch.linalg.norm(tau_paraphrases.float() - self.anchors[owner], dim=-1)
        self.radius = torch.quantile(d, float(quantile)).clamp_min(1e-8)

    def nearest(self, tau: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """(distance to the nearest anchor (B,), its index (B,)) for taus (B, p)."""
        d = torch.cdist(tau.float(), self.anchors)
        dist, idx = d.min(dim=-1)
        return dist, idx

    def score(self, tau: torch.Tensor) -> torch.Tensor:
        """(B,) distance to the nearest training text's tau over r; 0 for an unfitted support."""
        if not self.fitted:
            return torch.zeros(tau.shape[0])
        return self.nearest(tau)[0] / self.radius

    def project(self, tau: torch.Tensor) -> torch.Tensor:
        """taus (B, p) with every out-of-distribution one (score > 1) moved onto the ball of radius r around its
        nearest anchor, along the line between them; in-distribution taus unchanged."""
        if not self.fitted:
            return tau
        dist, idx = self.nearest(tau)
        anchor = self.anchors[idx].to(tau.dtype)
        shrink = torch.where(dist > self.radius, self.radius / dist.clamp_min(1e-12), torch.ones_like(dist))
        return anchor + (tau - anchor) * shrink[:, None].to(tau.dtype)

    def _load_from_state_dict(self, state_dict, prefix, local_metadata, strict, missing_keys, unexpected_keys,
                              error_msgs) -> None:
        """Take the saved anchors whatever their count; a checkpoint without a support loads as unfitted."""
        key = prefix + "anchors"
        if key in state_dict:
            self.anchors = torch.empty_like(state_dict[key])
        else:
            state_dict = {**state_dict, key: torch.zeros(0, self.dim), prefix + "radius": torch.tensor(float("inf"))}
        super()._load_from_state_dict(state_dict, prefix, local_metadata, strict, missing_keys, unexpected_keys,
                                      error_msgs)
