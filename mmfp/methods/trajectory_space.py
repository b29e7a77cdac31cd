"""Shared pieces of the trajectory-space baselines (ddpm, fm, rfm): no method class here.

- :class:`TextConditionedField`: text MLP h (Sentence-BERT vector -> small embedding) plus a fully
  connected ELU net over [x, Fourier features of the time, h(c)] (:class:`mmfp.core.nets.TimeConditionedMLP`).
- :class:`FlatCoordinates`: :class:`mmfp.core.representation.TrajectoryCoordinates`, optionally followed by a
  per-coordinate standardisation (each of the step_dim coordinates, pooled over demos and time, to unit RMS).
- :class:`FlatDataCache`: the normalised flat training vectors, computed once per data tensor.
- :func:`pick_pairs`: a minibatch of (demo, text) pairs drawn with replacement.
"""

from __future__ import annotations

from typing import Any, Sequence

import torch
from torch import nn

from mmfp.errors import MMFPError
from mmfp.core.nets import DenselyConditionedMLP, TimeConditionedMLP, mlp
from mmfp.core.representation import TrajectoryCoordinates


CONDITIONINGS = ("input", "every_layer")


class TextConditionedField(nn.Module):
    """f(x (B, d), c (B, c_dim), s (B,) or scalar) -> (B, out_dim); s in [0, 1]. ``conditioning``: the text and
    time enter the first layer only (``input``, as in the paper's baselines) or every layer (``every_layer``)."""

    def __init__(self, x_dim: int, text_in_dim: int, text_hidden: Sequence[int], text_embed_dim: int,
                 hidden: Sequence[int], out_dim: int, time_freqs: int, conditioning: str = "input") -> None:
        super().__init__()
        if conditioning not in CONDITIONINGS:
            raise MMFPError(f"conditioning {conditioning!r} unknown; choose one of {', '.join(CONDITIONINGS)}")
        self.h = mlp(text_in_dim, tuple(text_hidden), text_embed_dim)
        net = TimeConditionedMLP if conditioning == "input" else DenselyConditionedMLP
        self.net = net(x_dim, text_embed_dim, tuple(hidden), out_dim, n_freq=time_freqs)

    def forward(self, x: torch.Tensor, c: torch.Tensor, s: torch.Tensor) -> torch.Tensor:
        return self.net(x, self.h(c), s)


def check_net_sizes(name: str, hidden: Sequence[int], text_hidden: Sequence[int], text_embed_dim: int,
                    time_freqs: int, batch_size: int) -> None:
    """Shared config validation of the three baselines (raises MMFPError)."""
    if len(hidden) == 0 or any(int(h) < 1 for h in hidden) or any(int(h) < 1 for h in text_hidden):
        raise MMFPError(f"{name}: hidden layer sizes must be a non-empty list of positive integers")
    if text_embed_dim < 1 or time_freqs < 0 or batch_size < 1:
        raise MMFPError(f"{name}: text_embed_dim and batch_size must be >= 1, time_freqs >= 0")


class FlatCoordinates(nn.Module):
    """Trajectories (N, T, *Q) <-> flat vectors (N, T * step_dim) for the networks.

    ``standardize=False``: exactly ``TrajectoryCoordinates`` (one scale for the whole vector, in protocol units;
    for SE(3) positions then have a much smaller spread than rotations). ``True``: additionally divide each
    per-step coordinate (SE(3): w_x, w_y, w_z, u_x, u_y, u_z; R^n: each joint) by its RMS over the demos.
    """

    def __init__(self, space: str, T: int, q_shape: tuple[int, ...]) -> None:
        super().__init__()
        self.base = TrajectoryCoordinates(space, T, q_shape)
        self.register_buffer("coord_std", torch.ones(self.base.step_dim))

    @property
    def dim(self) -> int:
        return self.base.dim

    @property
    def T(self) -> int:
        return self.base.T

    @property
    def step_dim(self) -> int:
        return self.base.step_dim

    @torch.no_grad()
    def fit(self, x: torch.Tensor, standardize: bool) -> "FlatCoordinates":
        self.base.fit(x)
        self.coord_std.fill_(1.0)
        if standardize:
            v = self.base.to_flat(x).reshape(-1, self.step_dim)
            rms = (v**2).mean(0).sqrt()
            self.coord_std.copy_(rms.clamp_min(1e-3 * rms.max().clamp_min(1e-8)))
        return self

    def to_flat(self, x: torch.Tensor) -> torch.Tensor:
        v = self.base.to_flat(x)
        return (v.reshape(v.shape[0], self.T, self.step_dim) / self.coord_std).reshape(v.shape)

    def from_flat(self, v: torch.Tensor, contiguous: bool = True) -> torch.Tensor:
        flat = (v.reshape(v.shape[0], self.T, self.step_dim) * self.coord_std).reshape(v.shape)
        return self.base.from_flat(flat, contiguous=contiguous)

    def tangent_factor(self) -> torch.Tensor:
        """(step_dim,): d to_flat = factor * d local (SE(3): local = [w, u] around the reference pose)."""
        return self.base._weights() / self.base.scale / self.coord_std


class FlatDataCache:
    """Normalised flat trajectories (N, D) of the training tensor ``x``; recomputed only if ``x`` changes."""

    def __init__(self) -> None:
        self._key: torch.Tensor | None = None
        self._flat: torch.Tensor | None = None

    def get(self, coords: "FlatCoordinates | TrajectoryCoordinates", x: torch.Tensor) -> torch.Tensor:
        if self._key is not x or self._flat is None:
            with torch.no_grad():
                self._flat = coords.to_flat(x)
            self._key = x
        return self._flat


def pick_pairs(batch: dict[str, Any], batch_size: int, generator: torch.Generator | None):
    """(demo index (B,), text vector (B, c_dim)) for B pairs drawn uniformly with replacement."""
    pairs = batch["pairs"]
    pick = torch.randint(0, pairs.shape[0], (batch_size,), generator=generator)
    return pairs[pick, 0], batch["text_vecs"][pairs[pick, 1]]
