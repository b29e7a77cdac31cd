"""SO(3)/SE(3) maps and distances, trajectory distances and smoothness (torch, batched).

Shapes: rotations (..., 3, 3); rotation vectors (..., 3); poses (..., 4, 4). The maths is element-wise on the
entries of the small matrices (see "entries" below): no batched 3x3 matmuls. The ``*_entries`` functions are the
building blocks, for callers that keep entries between steps (:mod:`mmfp.core.representation`).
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


# ---- entries ---------------------------------------------------------------------------------------------------
# The maths below works on the entries of small matrices and vectors, each a batch-shaped tensor: a rotation's 9
# entries row-major (r00, r01, ..., r22), a vector's 3. Everything is then element-wise: no batched 3x3 matmuls
# (slow for many tiny matrices) and no reductions over the tiny trailing dimensions, forward and backward.
# Entries are read from (and stacked into) a "component-major" layout, the components just before the last batch
# dimension ((..., 3, 3, T) for rotations (..., T, 3, 3)), so that every entry is a tensor with a contiguous last
# dimension; tensors in another layout are transposed once (a copy costs far less than reading entries with large
# strides, op after op). ``contiguous=False`` in the stacking functions returns such a layout as a view.
Entries = tuple[torch.Tensor, ...]


class _ContiguousGrad(torch.autograd.Function):
    """Identity whose backward hands the gradient on as a contiguous tensor: a gradient that arrives in another
    memory layout is transposed once here instead of being read with large strides by every later backward op."""

    @staticmethod
    def forward(ctx, x: torch.Tensor) -> torch.Tensor:
        return x.view_as(x)

    @staticmethod
    def backward(ctx, grad: torch.Tensor) -> torch.Tensor:
        return grad.contiguous()


def _entries(t: torch.Tensor, k: int) -> Entries:
    """t (..., c_1, ..., c_k) -> its c_1 * ... * c_k entries, row-major, each (...): views of t when t is
    component-major already, else of one component-major copy."""
    if t.dim() == k:  # no batch dimensions
        return tuple(t.reshape(-1).unbind(0))
    moved = t.movedim(tuple(range(-k, 0)), tuple(range(-k - 1, -1)))  # (..., c_1, ..., c_k, last batch dim)
    probe = moved[(Ellipsis, *([0] * k), slice(None))]
    if probe.shape[-1] > 1 and probe.stride(-1) != 1:
        moved = moved.contiguous()
    out: list[torch.Tensor] = [moved]
    for j in range(k):  # split the outermost remaining component dimension, at -(k - j) - 1
        out = [e for part in out for e in part.unbind(j - k - 1)]
    return tuple(out)


def matrix_entries(R: torch.Tensor) -> Entries:
    """(..., a, b) -> its a * b entries, row-major, each (...)."""
    return _entries(R, 2)


def vector_entries(w: torch.Tensor) -> Entries:
    """(..., n) -> its n components, each (...)."""
    return _entries(w, 1)


def _stack(entries: Entries, comp: tuple[int, ...], contiguous: bool) -> torch.Tensor:
    """Broadcastable entries (...) -> (..., *comp); component-major (a view) unless ``contiguous``."""
    shape = torch.broadcast_shapes(*(e.shape for e in entries))
    full = [e.expand(shape) for e in entries]
    if len(shape) == 0:
        return torch.stack(full, 0).reshape(comp)
    k = len(comp)
    stacked = torch.stack(full, -2).unflatten(-2, comp)  # (..., *comp, last batch dim)
    if contiguous:
        stacked = _ContiguousGrad.apply(stacked)
    out = stacked.movedim(tuple(range(-k - 1, -1)), tuple(range(-k, 0)))
    return out.contiguous() if contiguous else out


def stack_matrix(entries: Entries, rows: int = 3, contiguous: bool = True) -> torch.Tensor:
    """rows * cols entries (...) (row-major, broadcastable) -> (..., rows, cols). ``contiguous=False``: a
    component-major view (no transposing copy; the fastest input of the functions here)."""
    return _stack(entries, (rows, len(entries) // rows), contiguous)


def stack_vector(entries: Entries, contiguous: bool = True) -> torch.Tensor:
    """n components (...) (broadcastable) -> (..., n); ``contiguous=False``: a component-major view."""
    return _stack(entries, (len(entries),), contiguous)


def _dot3(a: Entries, b: Entries) -> torch.Tensor:
    """a0 b0 + a1 b1 + a2 b2, element-wise (plain products and sums: their backward is cheaper than addcmul's)."""
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


def mm_entries(A: Entries, B: Entries) -> Entries:
    """Entries of A @ B from the entries of 3x3 A and B (broadcast over the batch)."""
    return tuple(_dot3(A[3 * i:3 * i + 3], B[k::3]) for i in range(3) for k in range(3))


def mm_tn_entries(A: Entries, B: Entries) -> Entries:
    """Entries of A^T @ B from the entries of 3x3 A and B (broadcast over the batch)."""
    return tuple(_dot3(A[k::3], B[l::3]) for k in range(3) for l in range(3))


def so3_exp_entries(wx: torch.Tensor, wy: torch.Tensor, wz: torch.Tensor) -> Entries:
    """Rodrigues on components: R = I + a [w]x + b [w]x^2 = c I + a [w]x + b w w^T, with a = sin(theta) / theta,
    b = (1 - cos(theta)) / theta^2 (Taylor terms below theta^2 = 1e-8, smooth at 0) -> the 9 entries of R."""
    xx, yy, zz = wx * wx, wy * wy, wz * wz
    theta2 = xx + yy + zz
    theta2_eps = theta2 + 1e-20
    theta = torch.sqrt(theta2_eps)
    a = torch.sin(theta) / theta
    b = (1 - torch.cos(theta)) / theta2_eps
    small = theta2 < 1e-8
    if bool(small.any()):  # the series where they are needed (elsewhere torch.where picks the same values)
        a = torch.where(small, 1 - theta2 / 6, a)
        b = torch.where(small, 0.5 - theta2 / 24, b)
    bxy, bxz, byz = b * (wx * wy), b * (wx * wz), b * (wy * wz)
    ax, ay, az = a * wx, a * wy, a * wz
    return (1 - b * (zz + yy), bxy - az, bxz + ay,
            bxy + az, 1 - b * (zz + xx), byz - ax,
            bxz - ay, byz + ax, 1 - b * (yy + xx))


def _vee_trace(R: Entries) -> tuple[Entries, torch.Tensor]:
    """Entries of a 3x3 matrix -> (vee((R - R^T) / 2) components, (trace(R) - 1) / 2)."""
    v = (0.5 * (R[7] - R[5]), 0.5 * (R[2] - R[6]), 0.5 * (R[3] - R[1]))
    c = 0.5 * (R[0] + R[4] + R[8] - 1)
    return v, c


def rotation_angle_sq_entries(R: Entries) -> torch.Tensor:
    """|log(R)|^2 from the 9 entries of R: atan2(sqrt(|vee R|^2 + 1e-12), (tr R - 1) / 2)^2 (finite gradients at I)."""
    (vx, vy, vz), c = _vee_trace(R)
    s = torch.sqrt(vx * vx + vy * vy + vz * vz + 1e-12)
    return torch.atan2(s, c) ** 2


def _log_near_pi(R: torch.Tensor, v: torch.Tensor, c: torch.Tensor, theta: torch.Tensor) -> torch.Tensor:
    """Rotation vectors (K, 3) of rotations R (K, 3, 3) near pi (their skew part v (K, 3) vanishes): the axis
    from the symmetric part, signed by v; c = (tr R - 1) / 2 and theta the angle, both (K,)."""
    B = 0.5 * (R + R.transpose(-1, -2)) + torch.eye(3, dtype=R.dtype, device=R.device) * (1 - c[..., None, None]) / 2
    # columns of B are proportional to axis * axis_k * (1 - c); take the largest
    idx = B.diagonal(dim1=-2, dim2=-1).argmax(-1)
    col = torch.gather(B, -1, idx[..., None, None].expand(*B.shape[:-1], 1)).squeeze(-1)
    axis = col / torch.linalg.norm(col, dim=-1, keepdim=True).clamp_min(1e-12)
    sign = torch.where((axis * v).sum(-1, keepdim=True) < 0, -1.0, 1.0)
    return sign * axis * theta[..., None]


def so3_log_entries(R: Entries) -> Entries:
    """Rotation vector components (wx, wy, wz) of the rotation with entries R; angle in [0, pi], stable near 0 and
    pi (near pi, on those elements only: the axis from the symmetric part)."""
    (vx, vy, vz), c = _vee_trace(R)  # v = sin(theta) * axis
    s = torch.sqrt(vx * vx + vy * vy + vz * vz + 1e-24)
    theta = torch.atan2(s, c)
    scale = theta / s
    tiny = s < 1e-7
    if bool(tiny.any()):  # the series where it is needed (elsewhere torch.where picks the same values)
        scale = torch.where(tiny, 1 + theta**2 / 6, scale)
    w = [scale * vx, scale * vy, scale * vz]
    near_pi = c < -0.999
    if bool(near_pi.any()):
        shape = torch.broadcast_shapes(*(e.shape for e in R))
        idx = near_pi.expand(shape).reshape(-1).nonzero().squeeze(1)  # flat indices of the elements near pi

        def pick(e: torch.Tensor) -> torch.Tensor:
            return e.expand(shape).reshape(-1)[idx]

        fix = _log_near_pi(torch.stack([pick(e) for e in R], -1).unflatten(-1, (3, 3)),
                           torch.stack([pick(vi) for vi in (vx, vy, vz)], -1), pick(c), pick(theta))
        w = [wi.expand(shape).reshape(-1).index_put((idx,), fix[:, k]).reshape(shape) for k, wi in enumerate(w)]
    return tuple(w)


def relative_rotation_angle_sq_entries(A: Entries, B: Entries) -> torch.Tensor:
    """|log(A^T B)|^2 from the entries of A and B."""
    return rotation_angle_sq_entries(mm_tn_entries(A, B))


def squared_distance_entries(a: Entries, b: Entries) -> torch.Tensor:
    """|a - b|^2 from the components of a and b."""
    out = None
    for ai, bi in zip(a, b):
        d = ai - bi
        out = d * d if out is None else out + d * d
    return out


def se3_step_distance_sq_entries(Rx: Entries, px: Entries, Ry: Entries, py: Entries,
                                 rotation_weight: float = ROTATION_WEIGHT) -> torch.Tensor:
    """w |log(R_x^T R_y)|^2 + |p_x - p_y|^2 from the entries of the rotations and positions."""
    return rotation_weight * relative_rotation_angle_sq_entries(Rx, Ry) + squared_distance_entries(px, py)


# ---- unit quaternions (w, x, y, z), as entries ---------------------------------------------------------------------
# Used where a rotation is only composed and compared (the smoothness energy of decoded trajectories): 4 entries and
# about half the element-wise operations of the 3x3 form, with the same angles up to rounding.
def quaternion_exp_entries(wx: torch.Tensor, wy: torch.Tensor, wz: torch.Tensor) -> Entries:
    """Rotation vector components -> the unit quaternion (cos(theta / 2), sin(theta / 2) / theta * w) of exp([w]x);
    Taylor terms below theta^2 = 1e-8 (smooth at 0)."""
    theta2 = wx * wx + wy * wy + wz * wz
    theta = torch.sqrt(theta2 + 1e-20)
    half = 0.5 * theta
    q0 = torch.cos(half)
    k = torch.sin(half) * theta.reciprocal()
    small = theta2 < 1e-8
    if bool(small.any()):
        q0 = torch.where(small, 1 - theta2 / 8, q0)
        k = torch.where(small, 0.5 - theta2 / 48, k)
    return q0, k * wx, k * wy, k * wz


def quaternion_mul_entries(a: Entries, b: Entries) -> Entries:
    """Hamilton product a b of quaternions given as entries (w, x, y, z) (broadcast over the batch)."""
    a0, a1, a2, a3 = a
    b0, b1, b2, b3 = b
    return (a0 * b0 - a1 * b1 - a2 * b2 - a3 * b3,
            a0 * b1 + a1 * b0 + a2 * b3 - a3 * b2,
            a0 * b2 - a1 * b3 + a2 * b0 + a3 * b1,
            a0 * b3 + a1 * b2 - a2 * b1 + a3 * b0)


def quaternion_relative_angle_sq_entries(a: Entries, b: Entries) -> torch.Tensor:
    """|log(R(a)^T R(b))|^2 for unit quaternions a, b, in the form of :func:`rotation_angle_sq`:
    atan2(sqrt(sin^2 + 1e-12), cos)^2 of the relative angle, from r = conj(a) b: cos = r0^2 - |r_v|^2,
    sin^2 = 4 r0^2 |r_v|^2 (either sign of a quaternion gives the same)."""
    a0, a1, a2, a3 = a
    b0, b1, b2, b3 = b
    r0 = a0 * b0 + a1 * b1 + a2 * b2 + a3 * b3
    # r_v = a0 b_v - b0 a_v - a_v x b_v
    r1 = a0 * b1 - b0 * a1 - a2 * b3 + a3 * b2
    r2 = a0 * b2 - b0 * a2 - a3 * b1 + a1 * b3
    r3 = a0 * b3 - b0 * a3 - a1 * b2 + a2 * b1
    v2 = r1 * r1 + r2 * r2 + r3 * r3
    r02 = r0 * r0
    s = torch.sqrt(4 * (r02 * v2) + 1e-12)
    return torch.atan2(s, r02 - v2) ** 2


def quaternion_from_rotation_entries(R: Entries) -> Entries:
    """The entries (w, x, y, z) of a unit quaternion of the rotation with entries R (Shepperd's method: the
    best-conditioned of the four formulas per element; sign not normalised)."""
    r00, r01, r02, r10, r11, r12, r20, r21, r22 = R
    t = r00 + r11 + r22
    cands = [  # (4 q_k^2 - 1 for the pivot k, the four entries times 4 q_k)
        (t, (1 + t, r21 - r12, r02 - r20, r10 - r01)),
        (2 * r00 - t, (r21 - r12, 1 + 2 * r00 - t, r01 + r10, r02 + r20)),
        (2 * r11 - t, (r02 - r20, r01 + r10, 1 + 2 * r11 - t, r12 + r21)),
        (2 * r22 - t, (r10 - r01, r02 + r20, r12 + r21, 1 + 2 * r22 - t)),
    ]
    pivot = torch.stack([torch.broadcast_to(c[0], t.shape) for c in cands], 0).argmax(0)
    out = []
    for k in range(4):
        q = None
        for j, (_, num) in enumerate(cands):
            val = num[k] / (2 * torch.sqrt(torch.clamp_min(1 + cands[j][0], 1e-12)))
            q = val if q is None else torch.where(pivot == j, val, q)
        out.append(q)
    return tuple(out)


# ---- SO(3) -------------------------------------------------------------------------------------------------------
def so3_exp(w: torch.Tensor) -> torch.Tensor:
    """Rodrigues: rotation vector (..., 3) -> rotation (..., 3, 3); smooth at 0 (Taylor terms)."""
    return stack_matrix(so3_exp_entries(*vector_entries(w)))


def so3_log(R: torch.Tensor) -> torch.Tensor:
    """Rotation (..., 3, 3) -> rotation vector (..., 3) with angle in [0, pi]; stable near 0 and pi."""
    return stack_vector(so3_log_entries(matrix_entries(R)))


def rotation_angle_sq(R: torch.Tensor) -> torch.Tensor:
    """|log(R)|^2 for (..., 3, 3), with finite gradients at the identity."""
    return rotation_angle_sq_entries(matrix_entries(R))


def relative_rotation_angle_sq(Rx: torch.Tensor, Ry: torch.Tensor) -> torch.Tensor:
    """|log(R_x^T R_y)|^2 for (..., 3, 3) (broadcastable) -> (...), without forming the product."""
    return relative_rotation_angle_sq_entries(matrix_entries(Rx), matrix_entries(Ry))


# ---- SE(3) -------------------------------------------------------------------------------------------------------
def pose_entries(X: torch.Tensor) -> tuple[Entries, Entries]:
    """Poses (..., 4, 4) -> (the rotation's 9 entries, the position's 3 components), each (...)."""
    e = matrix_entries(X)
    return e[0:3] + e[4:7] + e[8:11], (e[3], e[7], e[11])


def poses_from_entries(R: Entries, p: Entries, contiguous: bool = True) -> torch.Tensor:
    """Homogeneous poses (..., 4, 4) from a rotation's 9 entries and a position's 3 components (broadcastable);
    ``contiguous=False``: a component-major view (see :func:`stack_matrix`)."""
    zero = torch.zeros((), dtype=R[0].dtype, device=R[0].device)
    one = torch.ones((), dtype=R[0].dtype, device=R[0].device)
    return stack_matrix((*R[0:3], p[0], *R[3:6], p[1], *R[6:9], p[2], zero, zero, zero, one), rows=4,
                        contiguous=contiguous)


def se3_step_distance_sq(X: torch.Tensor, Y: torch.Tensor, rotation_weight: float = ROTATION_WEIGHT) -> torch.Tensor:
    """Per-pose squared SE(3) distance: w |log(R_x^T R_y)|^2 + |p_x - p_y|^2. (..., 4, 4) -> (...)."""
    return se3_step_distance_sq_entries(*pose_entries(X), *pose_entries(Y), rotation_weight)


def se3_parts_distance_sq(Rx: torch.Tensor, px: torch.Tensor, Ry: torch.Tensor, py: torch.Tensor,
                          rotation_weight: float = ROTATION_WEIGHT) -> torch.Tensor:
    """:func:`se3_step_distance_sq` of poses given as parts: rotations (..., 3, 3), positions (..., 3) -> (...)."""
    return se3_step_distance_sq_entries(matrix_entries(Rx), vector_entries(px), matrix_entries(Ry),
                                        vector_entries(py), rotation_weight)


def se3_trajectory_distance_sq(Rx: torch.Tensor, px: torch.Tensor, Ry: torch.Tensor, py: torch.Tensor) -> torch.Tensor:
    """:func:`trajectory_distance_sq` of SE(3) trajectories given as parts: rotations (..., T, 3, 3), positions
    (..., T, 3) (broadcastable) -> (...)."""
    return se3_parts_distance_sq(Rx, px, Ry, py).mean(-1)


def _next_and_previous(e: Entries) -> tuple[Entries, Entries]:
    """Entries (..., T) -> (those at steps 1..T-1, those at steps 0..T-2)."""
    return tuple(x[..., 1:] for x in e), tuple(x[..., :-1] for x in e)


def se3_smoothness_energy_entries(R: Entries, p: Entries) -> torch.Tensor:
    """sum_t d^2(pose_{t+1}, pose_t) from rotation entries and position components, each (..., T) -> (...)."""
    (R1, R0), (p1, p0) = _next_and_previous(R), _next_and_previous(p)
    return se3_step_distance_sq_entries(R1, p1, R0, p0).sum(-1)


def se3_smoothness_energy_quaternion_entries(q: Entries, p: Entries) -> torch.Tensor:
    """:func:`se3_smoothness_energy_entries` with the rotations as unit quaternions (4 entries (..., T))."""
    (q1, q0), (p1, p0) = _next_and_previous(q), _next_and_previous(p)
    return (ROTATION_WEIGHT * quaternion_relative_angle_sq_entries(q1, q0) + squared_distance_entries(p1, p0)).sum(-1)


def se3_smoothness_energy(R: torch.Tensor, p: torch.Tensor) -> torch.Tensor:
    """:func:`smoothness_energy` of SE(3) trajectories given as parts: R (..., T, 3, 3), p (..., T, 3) -> (...)."""
    return se3_smoothness_energy_entries(matrix_entries(R), vector_entries(p))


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
        return se3_smoothness_energy_entries(*pose_entries(x))
    return ((x[..., 1:, :] - x[..., :-1, :]) ** 2).sum(-1).sum(-1)


def mean_squared_jerk(x: torch.Tensor, space: str) -> torch.Tensor:
    """Mean squared third difference per trajectory (per unit step; positions for SE(3)). (..., T, *Q) -> (...)."""
    if space == "SE3":
        R, p = pose_entries(x)
        w = so3_log_entries(mm_tn_entries(tuple(e[..., :1] for e in R), R))  # rotation relative to the start
        q = stack_vector((*p, *w))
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
