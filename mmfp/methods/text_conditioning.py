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


def encode_distinct(encode: Callable[[list[str]], torch.Tensor], texts: Sequence[str]) -> torch.Tensor:
    """encode(texts) (len(texts), ...), calling ``encode`` once on the distinct texts (first-seen order)
    and repeating its rows."""
    row = {t: i for i, t in enumerate(dict.fromkeys(texts))}
    return encode(list(row))[[row[t] for t in texts]]
