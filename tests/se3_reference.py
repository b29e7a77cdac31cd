"""The pose-based (matrix) formulation of SE(3) coordinates, kept as the reference that the element-wise code in
``mmfp/core/geometry.py`` and ``mmfp/core/representation.py`` is tested against."""

from __future__ import annotations

import torch

from mmfp.core.geometry import so3_exp
from mmfp.core.representation import TrajectoryCoordinates


def ref_poses(R: torch.Tensor, p: torch.Tensor) -> torch.Tensor:
    """Rotations (..., 3, 3), positions (..., 3) -> zero-filled homogeneous poses (..., 4, 4)."""
    out = torch.zeros(*R.shape[:-2], 4, 4, dtype=R.dtype)
    out[..., :3, :3] = R
    out[..., :3, 3] = p
    out[..., 3, 3] = 1.0
    return out


def ref_from_flat(c: TrajectoryCoordinates, v: torch.Tensor) -> torch.Tensor:
    """from_flat with the matmul formulation (R_t = R_ref_t @ exp(w_t)): (N, D) -> (N, T, *Q)."""
    if c.space != "SE3":
        return v.reshape(v.shape[0], c.T, c.step_dim) * c.scale + c.mean
    local = v.reshape(v.shape[0], c.T, 6) * c.scale / c._weights()
    return ref_poses(c.ref_rot @ so3_exp(local[..., :3]), local[..., 3:] + c.ref_pos)
