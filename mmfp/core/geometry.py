"""SO(3)/SE(3) maps and distances, trajectory distances and smoothness (torch, batched).

Shapes: rotations (..., 3, 3); rotation vectors (..., 3); poses (..., 4, 4).
"""

from __future__ import annotations

import numpy as np
import torch

ROTATION_WEIGHT = 20.0  # SE(3) step distance: 20 |log(R^T R')|^2 + |p - p'|^2 (authors' 10 |[w]x|_F^2)


def hat(w: torch.Tensor) -> torch.Tensor:
    """(..., 3) -> skew-symmetric (..., 3, 3)."""
    zero = torch.zeros_like(w[..., 0])
    wx, wy, wz = w.unbind(-1)
    return torch.stack(
        [torch.stack([zero, -wz, wy], -1), torch.stack([wz, zero, -wx], -1), torch.stack([-wy, wx, zero], -1)], -2
    )


def vee(W: torch.Tensor) -> torch.Tensor:
    """Skew part of (..., 3, 3) -> (..., 3): vee((W - W^T) / 2)."""
    return 0.5 * torch.stack([W[..., 2, 1] - W[..., 1, 2], W[..., 0, 2] - W[..., 2, 0], W[..., 1, 0] - W[..., 0, 1]], -1)


def so3_exp(w: torch.Tensor) -> torch.Tensor:
    """Rodrigues: rotation vector (..., 3) -> rotation (..., 3, 3); smooth at 0 (Taylor terms)."""
    theta2 = (w * w).sum(-1, keepdim=True)[..., None]  # (..., 1, 1)
    theta = torch.sqrt(theta2 + 1e-20)
    small = theta2 < 1e-8
    a = torch.where(small, 1 - theta2 / 6, torch.sin(theta) / theta)
    b = torch.where(small, 0.5 - theta2 / 24, (1 - torch.cos(theta)) / (theta2 + 1e-20))
    K = hat(w)
    eye = torch.eye(3, dtype=w.dtype, device=w.device).expand(K.shape)
    return eye + a * K + b * (K @ K)


def so3_log(R: torch.Tensor) -> torch.Tensor:
    """Rotation (..., 3, 3) -> rotation vector (..., 3) with angle in [0, pi]; stable near 0 and pi."""
    v = vee(R)  # sin(theta) * axis
    s = torch.sqrt((v * v).sum(-1) + 1e-24)
    c = 0.5 * (R.diagonal(dim1=-2, dim2=-1).sum(-1) - 1)
    theta = torch.atan2(s, c)
    scale = torch.where(s < 1e-7, 1 + theta**2 / 6, theta / s)
    w = scale[..., None] * v
    # near pi the skew part vanishes: recover the axis from the symmetric part
    near_pi = c < -0.999
    if bool(near_pi.any()):
        B = 0.5 * (R + R.transpose(-1, -2)) + torch.eye(3, dtype=R.dtype, device=R.device) * (1 - c[..., None, None]) / 2
        # columns of B are proportional to axis * axis_k * (1 - c); take the largest
        idx = B.diagonal(dim1=-2, dim2=-1).argmax(-1)
        col = torch.gather(B, -1, idx[..., None, None].expand(*B.shape[:-1], 1)).squeeze(-1)
        axis = col / torch.linalg.norm(col, dim=-1, keepdim=True).clamp_min(1e-12)
        sign = torch.where((axis * v).sum(-1, keepdim=True) < 0, -1.0, 1.0)
        w = torch.where(near_pi[..., None], sign * axis * theta[..., None], w)
    return w


def rotation_angle_sq(R: torch.Tensor) -> torch.Tensor:
    """|log(R)|^2 for (..., 3, 3), with finite gradients at the identity."""
    v = vee(R)
    s = torch.sqrt((v * v).sum(-1) + 1e-12)
    c = 0.5 * (R.diagonal(dim1=-2, dim2=-1).sum(-1) - 1)
    return torch.atan2(s, c) ** 2


def se3_step_distance_sq(X: torch.Tensor, Y: torch.Tensor, rotation_weight: float = ROTATION_WEIGHT) -> torch.Tensor:
    """Per-pose squared SE(3) distance: w |log(R_x^T R_y)|^2 + |p_x - p_y|^2. (..., 4, 4) -> (...)."""
    Rx, Ry = X[..., :3, :3], Y[..., :3, :3]
    rot = rotation_angle_sq(Rx.transpose(-1, -2) @ Ry)
    pos = ((X[..., :3, 3] - Y[..., :3, 3]) ** 2).sum(-1)
    return rotation_weight * rot + pos


def trajectory_distance_sq(x: torch.Tensor, y: torch.Tensor, space: str) -> torch.Tensor:
    """Protocol d^2: mean over time of the per-step squared distance.

    x, y broadcastable to (..., T, *Q) -> (...). ``space`` is "SE3" or a Euclidean space ("R2", "R7").
    """
    if space == "SE3":
        return se3_step_distance_sq(x, y).mean(-1)
    return ((x - y) ** 2).sum(-1).mean(-1)


def smoothness_energy(x: torch.Tensor, space: str) -> torch.Tensor:
    """sum_t |x_{t+1} - x_t|^2 per trajectory: (..., T, *Q) -> (...), SE(3) with the protocol metric."""
    if space == "SE3":
        return se3_step_distance_sq(x[..., 1:, :, :], x[..., :-1, :, :]).sum(-1)
    return ((x[..., 1:, :] - x[..., :-1, :]) ** 2).sum(-1).sum(-1)


def mean_squared_jerk(x: torch.Tensor, space: str) -> torch.Tensor:
    """Mean squared third difference per trajectory (per unit step; positions for SE(3)). (..., T, *Q) -> (...)."""
    if space == "SE3":
        p = x[..., :3, 3]
        R = x[..., :3, :3]
        w = so3_log(R[..., :1, :, :].transpose(-1, -2) @ R)  # rotation relative to the start
        q = torch.cat([p, w], -1)
    else:
        q = x
    j = q[..., 3:, :] - 3 * q[..., 2:-1, :] + 3 * q[..., 1:-2, :] - q[..., :-3, :]
    return (j**2).sum(-1).mean(-1)


def gram_schmidt(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """6D representation (Zhou et al. 2019): two vectors (..., 3) -> rotation (..., 3, 3), columns e1 e2 e3."""
    e1 = a / torch.linalg.norm(a, dim=-1, keepdim=True).clamp_min(1e-8)
    b = b - (e1 * b).sum(-1, keepdim=True) * e1
    e2 = b / torch.linalg.norm(b, dim=-1, keepdim=True).clamp_min(1e-8)
    e3 = torch.cross(e1, e2, dim=-1)
    return torch.stack([e1, e2, e3], -1)


def project_to_so3(M: torch.Tensor) -> torch.Tensor:
    """Nearest rotation (..., 3, 3) to a matrix, by SVD with det correction."""
    U, _, Vh = torch.linalg.svd(M)
    d = torch.sign(torch.linalg.det(U @ Vh))
    D = torch.diag_embed(torch.stack([torch.ones_like(d), torch.ones_like(d), d], -1))
    return U @ D @ Vh


def so3_log_np(R: np.ndarray) -> np.ndarray:
    """NumPy convenience wrapper of :func:`so3_log`."""
    return so3_log(torch.as_tensor(R, dtype=torch.float64)).numpy()
