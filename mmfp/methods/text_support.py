"""The region of text-embedding space a latent flow was trained on, and keeping new texts inside it.

After training, :class:`TextSupport` keeps the embeddings tau = h(c) of the training texts (the *anchors*) and a
radius r: the ``quantile`` of the distances from each training paraphrase's tau to its own text's anchor. For a new
tau, ``score(tau) = min_k |tau - anchor_k| / r``: at most 1 when the text lies as close to a training text as that
text's own paraphrases do, above 1 when it lies where the flow has never been conditioned (out of distribution).
``project`` moves an out-of-distribution tau onto the ball of radius r around an anchor, or onto the anchor itself
(in-distribution taus are returned unchanged), so the flow is never asked for a condition it was not trained on.

Where on that ball. r is pooled over every text's paraphrases, so it is wider than the ball of a text whose own
paraphrases lie close (toy2d's level-1 text: 0.036 against the pooled 0.053, seed 0), and the boundary point lies
on the side the outlying tau came from, in a part of the ball where none of that text's own paraphrases conditioned
the flow. ``target="anchor"`` conditions the flow on the training text itself (docs/robustness.md).

Which anchor. By default (``support_anchor: text``) the training text whose *encoder* vector c is nearest (cosine)
to the sentence's, when the support keeps those vectors (``text_anchors``, (K, c_dim)); else the anchor nearest in
tau space. Far from the support the two disagree, and the encoder is the better guide: it was fine-tuned to name
attribute values from its 384 (MiniLM) or 768 (MPNet) dimensions, while h squeezes them into p = 3-8 and was
fitted to training sentences only. A far-out tau can lie nearest the anchor of a neighbouring value ("wave to the
outer right edge" nearest "toward the right", not "toward the very right"), and projecting onto that anchor
commits every sample to the wrong request (docs/robustness.md).

Pure maths on tensors: anchors (K, p), radius (), taus (B, p), text anchors (K, c_dim), vectors c (B, c_dim). A
support with no anchors (a model trained without paraphrases, or a checkpoint written before this module) scores
every text 0 and projects nothing; one without text anchors (a checkpoint written before them) picks in tau space.
"""

from __future__ import annotations

import torch
from torch import nn

PROJECTION_TARGETS = ("boundary", "anchor")  # where :meth:`TextSupport.project` moves an outlying tau


class TextSupport(nn.Module):
    """Anchors (K, p) and radius r of the text conditions a flow was trained on; saved with the model."""

    def __init__(self, dim: int) -> None:
        super().__init__()
        self.dim = int(dim)
        self.register_buffer("anchors", torch.zeros(0, self.dim))
        self.register_buffer("radius", torch.tensor(float("inf")))
        self.register_buffer("text_anchors", torch.zeros(0, 0))  # unit encoder vectors of the training texts

    @property
    def fitted(self) -> bool:
        return self.anchors.shape[0] > 0 and bool(torch.isfinite(self.radius))

    @torch.no_grad()
    def fit(self, tau_texts: torch.Tensor, tau_paraphrases: torch.Tensor, owner: torch.Tensor,
            quantile: float, c_texts: torch.Tensor | None = None) -> None:
        """tau_texts (K, p) of the training texts; tau_paraphrases (P, p) of their training paraphrases, owner (P,)
        the index of each one's text; c_texts (K, c_dim) the texts' encoder vectors (kept to pick the anchor of an
        out-of-distribution text; None: pick in tau space). Without paraphrases the support stays unfitted."""
        self.anchors = tau_texts.detach().clone().float()
        self.text_anchors = (torch.nn.functional.normalize(c_texts.detach().float(), dim=-1).clone()
                             if c_texts is not None else torch.zeros(0, 0))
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

    @property
    def has_text_anchors(self) -> bool:
        return self.text_anchors.shape[0] == self.anchors.shape[0] > 0 and self.text_anchors.shape[1] > 0

    def anchor_index(self, tau: torch.Tensor, c: torch.Tensor | None = None) -> torch.Tensor:
        """(B,) the anchor an out-of-distribution text is moved to: nearest in encoder space (cosine) when ``c``
        (B, c_dim) is given and the support keeps text anchors of that size, else nearest in tau space."""
        if c is not None and self.has_text_anchors and c.shape[-1] == self.text_anchors.shape[1]:
            return (torch.nn.functional.normalize(c.float(), dim=-1) @ self.text_anchors.T).argmax(dim=-1)
        return self.nearest(tau)[1]

    def project(self, tau: torch.Tensor, c: torch.Tensor | None = None, target: str = "boundary") -> torch.Tensor:
        """taus (B, p) with every out-of-distribution one (score > 1) moved to its anchor (:meth:`anchor_index`;
        c (B, c_dim): the texts' encoder vectors): onto the ball of radius r around it, along the line between
        them (``target="boundary"``), or onto the anchor itself (``target="anchor"``); in-distribution taus
        unchanged."""
        if target not in PROJECTION_TARGETS:
            raise ValueError(f"text support target {target!r} unknown; choose one of {', '.join(PROJECTION_TARGETS)}")
        if not self.fitted:
            return tau
        nearest, _ = self.nearest(tau)
        outside = nearest > self.radius
        idx = self.anchor_index(tau, c)
        anchor = self.anchors[idx].to(tau.dtype)
        if target == "anchor":
            return torch.where(outside[:, None], anchor, tau)
        dist = torch.linalg.norm(tau.float() - self.anchors[idx], dim=-1)
        shrink = torch.where(outside, self.radius / dist.clamp_min(1e-12), torch.ones_like(dist))
        return torch.where(outside[:, None], anchor + (tau - anchor) * shrink[:, None].to(tau.dtype), tau)

    def _load_from_state_dict(self, state_dict, prefix, local_metadata, strict, missing_keys, unexpected_keys,
                              error_msgs) -> None:
        """Take the saved anchors whatever their count; a checkpoint without a support loads as unfitted."""
        key = prefix + "anchors"
        if key in state_dict:
            self.anchors = torch.empty_like(state_dict[key])
        else:
            state_dict = {**state_dict, key: torch.zeros(0, self.dim), prefix + "radius": torch.tensor(float("inf"))}
        text_key = prefix + "text_anchors"
        if text_key in state_dict:
            self.text_anchors = torch.empty_like(state_dict[text_key])
        else:  # written before the support kept the texts' encoder vectors: anchors are picked in tau space
            state_dict = {**state_dict, text_key: torch.zeros(0, 0)}
        super()._load_from_state_dict(state_dict, prefix, local_metadata, strict, missing_keys, unexpected_keys,
                                      error_msgs)
