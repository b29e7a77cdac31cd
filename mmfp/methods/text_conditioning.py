"""Text conditioning shared by the methods: the embedding network h, MMFP's paraphrase regulariser and
encoding each distinct text of a ``sample`` call once.
"""

from __future__ import annotations

from typing import Callable, Sequence

import torch
from torch import nn

from mmfp.core.nets import mlp


class TextEmbedding(nn.Module):
    """h: Sentence-BERT vector (B, c) -> tau (B, p); ``norm="sphere"`` projects tau onto the unit sphere."""

    def __init__(self, in_dim: int, hidden: tuple[int, ...], out_dim: int, norm: str = "none") -> None:
        super().__init__()
        self.net = mlp(in_dim, hidden, out_dim)
        self.norm = norm

    def forward(self, c: torch.Tensor) -> torch.Tensor:
        tau = self.net(c)
        if self.norm == "sphere":
            tau = tau / torch.linalg.norm(tau, dim=-1, keepdim=True).clamp_min(1e-6)
        return tau


def paraphrase_regulariser(h: nn.Module, c_anchor: torch.Tensor, c_para: torch.Tensor) -> torch.Tensor:
    """mean_k |h(c_k) - h(c~_k)|^2 over K (text, paraphrase) vector pairs c_anchor, c_para (K, c); 0 when K = 0."""
    if c_para.shape[0] == 0:
        return torch.zeros(())
    return ((h(c_anchor) - h(c_para)) ** 2).sum(-1).mean()


def attribute_contrast(tau: torch.Tensor, group: torch.Tensor, margin: float) -> torch.Tensor:
    """Supervised contrast over sentences labelled by the attribute values they name: tau (B, p), group (B,) the
    index of each one's attribute set. Mean over pairs of |tau_i - tau_j|^2 for the same set, plus
    max(0, margin - |tau_i - tau_j|)^2 for different sets: the same request in other words lands on the same
    condition, and different requests stay apart. 0 when B < 2."""
    if tau.shape[0] < 2:
        return torch.zeros(())
    d2 = torch.cdist(tau, tau).pow(2)
    same = group[:, None] == group[None, :]
    off_diag = ~torch.eye(tau.shape[0], dtype=torch.bool)
    pos = d2[same & off_diag]
    neg = (margin - d2[~same].clamp_min(1e-12).sqrt()).clamp_min(0.0).pow(2)
    pull = pos.mean() if pos.numel() else torch.zeros(())
    push = neg.mean() if neg.numel() else torch.zeros(())
    return pull + push


def encode_distinct(encode: Callable[[list[str]], torch.Tensor], texts: Sequence[str]) -> torch.Tensor:
    """encode(texts) (len(texts), ...), calling ``encode`` once on the distinct texts (first-seen order)
    and repeating its rows."""
    row = {t: i for i, t in enumerate(dict.fromkeys(texts))}
    return encode(list(row))[[row[t] for t in texts]]
