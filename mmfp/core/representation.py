"""Flat, normalised coordinates of trajectories, and back.

A :class:`TrajectoryCoordinates` maps trajectories (N, T, *Q) in data units to vectors (N, D) with
roughly unit scale, and back. Its statistics are buffers, so any module holding one is self-contained.

- R^n: (x - mean_t) / scale, D = T * n.
- SE(3): local coordinates around a per-step reference pose (R_ref_t, p_ref_t):
  w_t = log(R_ref_t^T R_t) (rotation vector), u_t = p_t - p_ref_t; D = T * 6. Back: R_t = R_ref_t exp(w_t),
  so decoded rotations are valid by construction. Rotation and position are scaled separately, with the
  rotation scale sqrt(20) times the position one so that unit errors match the protocol metric.
"""

from __future__ import annotations

import torch
from torch import nn

from mmfp.core.geometry import ROTATION_WEIGHT, project_to_so3, so3_exp, so3_log


class TrajectoryCoordinates(nn.Module):
    def __init__(self, space: str, T: int, q_shape: tuple[int, ...]) -> None:
        super().__init__()
        self.space = space
        self.T = T
        self.q_shape = tuple(q_shape)
        if space == "SE3":
            self.step_dim = 6
            self.register_buffer("ref_rot", torch.eye(3).repeat(T, 1, 1))
            self.register_buffer("ref_pos", torch.zeros(T, 3))
        else:
            self.step_dim = int(q_shape[0])
            self.register_buffer("mean", torch.zeros(T, self.step_dim))
        self.register_buffer("scale", torch.ones(()))

    @property
    def dim(self) -> int:
        return self.T * self.step_dim

    @torch.no_grad()
    def fit(self, x: torch.Tensor) -> "TrajectoryCoordinates":
        """Set the reference/mean and the scale from demonstrations x (N, T, *Q)."""
        if self.space == "SE3":
            self.ref_rot.copy_(project_to_so3(x[..., :3, :3].mean(0)))
            self.ref_pos.copy_(x[..., :3, 3].mean(0))
            local = self._local(x)
            w, u = local[..., :3], local[..., 3:]
            # one scale for the whole vector, in protocol units: sqrt(20 |w|^2 + |u|^2) per step
            rms = torch.sqrt((ROTATION_WEIGHT * (w**2).sum(-1) + (u**2).sum(-1)).mean() / 2.0)
        else:
            self.mean.copy_(x.mean(0))
            rms = torch.sqrt(((x - self.mean) ** 2).sum(-1).mean() / self.step_dim)
        self.scale.copy_(rms.clamp_min(1e-6))
        return self

    def _local(self, x: torch.Tensor) -> torch.Tensor:
        """SE(3) trajectories (..., T, 4, 4) -> local coordinates (..., T, 6) = [w, u]."""
        w = so3_log(self.ref_rot.transpose(-1, -2) @ x[..., :3, :3])
        u = x[..., :3, 3] - self.ref_pos
        return torch.cat([w, u], dim=-1)

    def _weights(self) -> torch.Tensor:
        """Per-coordinate weights so that unit changes cost the protocol metric."""
        if self.space == "SE3":
            return torch.tensor([ROTATION_WEIGHT**0.5] * 3 + [1.0] * 3, device=self.scale.device)
        return torch.ones(self.step_dim, device=self.scale.device)

    def to_flat(self, x: torch.Tensor) -> torch.Tensor:
        """(N, T, *Q) -> (N, T * step_dim), normalised."""
        if self.space == "SE3":
            local = self._local(x) * self._weights()
        else:
            local = x - self.mean
        return (local / self.scale).reshape(x.shape[0], -1)

    def from_flat(self, v: torch.Tensor) -> torch.Tensor:
        """(N, T * step_dim) -> trajectories (N, T, *Q) in data units."""
        local = v.reshape(v.shape[0], self.T, self.step_dim) * self.scale
        if self.space != "SE3":
            return local + self.mean
        local = local / self._weights()
        R = self.ref_rot @ so3_exp(local[..., :3])
        p = local[..., 3:] + self.ref_pos
        out = torch.zeros(*v.shape[:1], self.T, 4, 4, dtype=v.dtype, device=v.device)
        out[..., :3, :3] = R
        out[..., :3, 3] = p
        out[..., 3, 3] = 1.0
        return out
