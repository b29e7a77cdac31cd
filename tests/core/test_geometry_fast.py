"""The element-wise SO(3)/SE(3) maths against straightforward references (batched 3x3 matmuls, kept here): values
and gradients, near theta = 0 and near pi, in any memory layout; the quaternion forms against the matrix ones."""

from __future__ import annotations

import math

import pytest
import torch

from mmfp.core import geometry as G
from se3_reference import ref_poses

F64 = torch.float64


# ---- references: the straightforward formulas ------------------------------------------------------------------
def ref_hat(w: torch.Tensor) -> torch.Tensor:
    z = torch.zeros_like(w[..., 0])
    wx, wy, wz = w.unbind(-1)
    return torch.stack([torch.stack([z, -wz, wy], -1), torch.stack([wz, z, -wx], -1),
                        torch.stack([-wy, wx, z], -1)], -2)


def ref_vee(W: torch.Tensor) -> torch.Tensor:
    return 0.5 * torch.stack([W[..., 2, 1] - W[..., 1, 2], W[..., 0, 2] - W[..., 2, 0], W[..., 1, 0] - W[..., 0, 1]], -1)


def ref_exp(w: torch.Tensor) -> torch.Tensor:
    theta2 = (w * w).sum(-1, keepdim=True)[..., None]
    theta = torch.sqrt(theta2 + 1e-20)
    small = theta2 < 1e-8
    a = torch.where(small, 1 - theta2 / 6, torch.sin(theta) / theta)
    b = torch.where(small, 0.5 - theta2 / 24, (1 - torch.cos(theta)) / (theta2 + 1e-20))
    K = ref_hat(w)
    return torch.eye(3, dtype=w.dtype).expand(K.shape) + a * K + b * (K @ K)


def ref_log(R: torch.Tensor) -> torch.Tensor:
    v = ref_vee(R)
    s = torch.sqrt((v * v).sum(-1) + 1e-24)
    c = 0.5 * (R.diagonal(dim1=-2, dim2=-1).sum(-1) - 1)
    theta = torch.atan2(s, c)
    w = torch.where(s < 1e-7, 1 + theta**2 / 6, theta / s)[..., None] * v
    near_pi = c < -0.999
    B = 0.5 * (R + R.transpose(-1, -2)) + torch.eye(3, dtype=R.dtype) * (1 - c[..., None, None]) / 2
    idx = B.diagonal(dim1=-2, dim2=-1).argmax(-1)
    col = torch.gather(B, -1, idx[..., None, None].expand(*B.shape[:-1], 1)).squeeze(-1)
    axis = col / torch.linalg.norm(col, dim=-1, keepdim=True).clamp_min(1e-12)
    sign = torch.where((axis * v).sum(-1, keepdim=True) < 0, -1.0, 1.0)
    return torch.where(near_pi[..., None], sign * axis * theta[..., None], w)


def ref_angle_sq(R: torch.Tensor) -> torch.Tensor:
    v = ref_vee(R)
    s = torch.sqrt((v * v).sum(-1) + 1e-12)
    c = 0.5 * (R.diagonal(dim1=-2, dim2=-1).sum(-1) - 1)
    return torch.atan2(s, c) ** 2


def ref_step(X: torch.Tensor, Y: torch.Tensor) -> torch.Tensor:
    rot = ref_angle_sq(X[..., :3, :3].transpose(-1, -2) @ Y[..., :3, :3])
    return G.ROTATION_WEIGHT * rot + ((X[..., :3, 3] - Y[..., :3, 3]) ** 2).sum(-1)


# ---- test inputs -----------------------------------------------------------------------------------------------
ANGLES = [0.0, 1e-9, 1e-5, 1e-3, 0.3, 1.5, 3.0, math.pi - 1e-4]


def rotvecs(n_axes: int = 6, dtype: torch.dtype = F64, seed: int = 0) -> torch.Tensor:
    """(n_axes, len(ANGLES), 3): random axes times every angle of ANGLES (0, tiny, moderate, near pi)."""
    g = torch.Generator().manual_seed(seed)
    axes = torch.nn.functional.normalize(torch.randn(n_axes, 1, 3, generator=g, dtype=F64), dim=-1)
    return (axes * torch.tensor(ANGLES, dtype=F64)[None, :, None]).to(dtype)


def random_poses(shape: tuple[int, ...], seed: int, spread: float = 1.0) -> torch.Tensor:
    g = torch.Generator().manual_seed(seed)
    w = spread * torch.randn(*shape, 3, generator=g, dtype=F64)
    return ref_poses(ref_exp(w), torch.randn(*shape, 3, generator=g, dtype=F64))


def rel(a: torch.Tensor, b: torch.Tensor) -> float:
    return float((a - b).abs().max() / b.abs().max().clamp_min(1e-300))


def grads(f, *inputs: torch.Tensor, seed: int = 1) -> tuple[torch.Tensor, ...]:
    """Gradients of <f(inputs), random weights> w.r.t. the inputs."""
    inputs = [x.detach().clone().requires_grad_() for x in inputs]
    out = f(*inputs)
    weights = torch.randn(out.shape, generator=torch.Generator().manual_seed(seed), dtype=out.dtype)
    return torch.autograd.grad((out * weights).sum(), inputs)


# ---- SO(3) -----------------------------------------------------------------------------------------------------
@pytest.mark.parametrize("dtype, tol", [(F64, 1e-13), (torch.float32, 1e-6)])
def test_exp_matches_reference_values_and_gradients(dtype, tol):
    w = rotvecs(dtype=dtype)
    assert rel(G.so3_exp(w), ref_exp(w)) < tol
    for a, b in zip(grads(G.so3_exp, w), grads(ref_exp, w)):
        assert rel(a, b) < 10 * tol


def test_exp_taylor_branch_smooth_at_zero():
    w = torch.zeros(4, 3, dtype=F64)
    assert torch.equal(G.so3_exp(w), torch.eye(3, dtype=F64).expand(4, 3, 3))
    (g,) = grads(G.so3_exp, w)
    assert torch.isfinite(g).all()
    assert rel(g, grads(ref_exp, w)[0]) < 1e-13


@pytest.mark.parametrize("dtype, tol", [(F64, 1e-12), (torch.float32, 1e-6)])
def test_log_matches_reference_near_zero_and_pi(dtype, tol):
    R = ref_exp(rotvecs(dtype=F64)).to(dtype)
    assert rel(G.so3_log(R), ref_log(R)) < tol
    # gradients where the log is smooth (away from pi, where the axis flips)
    R_smooth = R[:, :-1]
    for a, b in zip(grads(G.so3_log, R_smooth), grads(ref_log, R_smooth)):
        assert rel(a, b) < 10 * tol


def test_log_near_pi_only_on_those_elements():
    g = torch.Generator().manual_seed(3)
    axes = torch.nn.functional.normalize(torch.randn(50, 3, generator=g, dtype=F64), dim=-1)
    theta = torch.rand(50, 1, generator=g, dtype=F64) * math.pi
    theta[::5] = math.pi - 1e-6 * torch.rand(10, 1, generator=g, dtype=F64)
    R = ref_exp(axes * theta)
    assert rel(G.so3_log(R), ref_log(R)) < 1e-10
    assert rel(G.so3_log(R[7]), ref_log(R[7])) < 1e-10  # no batch dimensions
    assert rel(G.so3_log(R[5]), ref_log(R[5])) < 1e-10


@pytest.mark.parametrize("dtype, tol", [(F64, 1e-12), (torch.float32, 1e-6)])
def test_rotation_angles_match_reference(dtype, tol):
    A = ref_exp(rotvecs(dtype=F64)).to(dtype)
    B = ref_exp(rotvecs(dtype=F64, seed=1)).to(dtype)
    assert rel(G.rotation_angle_sq(A), ref_angle_sq(A)) < tol
    rel_ref = ref_angle_sq(A.transpose(-1, -2) @ B)
    assert rel(G.relative_rotation_angle_sq(A, B), rel_ref) < tol
    new = grads(G.relative_rotation_angle_sq, A, B)
    old = grads(lambda a, b: ref_angle_sq(a.transpose(-1, -2) @ b), A, B)
    for a, b in zip(new, old):
        assert rel(a, b) < 10 * tol


def test_relative_angle_gradient_finite_at_identity():
    R = torch.eye(3, dtype=F64).expand(5, 3, 3)
    for g in grads(G.relative_rotation_angle_sq, R, R):
        assert torch.isfinite(g).all()


# ---- SE(3) -----------------------------------------------------------------------------------------------------
def test_se3_distances_match_reference_with_broadcasting():
    X, Y = random_poses((4, 1, 9), 0), random_poses((1, 3, 9), 1)
    assert rel(G.se3_step_distance_sq(X, Y), ref_step(X, Y)) < 1e-12
    assert rel(G.trajectory_distance_sq(X, Y, "SE3"), ref_step(X, Y).mean(-1)) < 1e-12
    for a, b in zip(grads(G.se3_step_distance_sq, X, Y), grads(ref_step, X, Y)):
        assert rel(a, b) < 1e-11
    # an expanded (stride 0) argument
    I = torch.eye(4, dtype=F64)
    assert rel(G.se3_step_distance_sq(I.expand(9, 4, 4), Y[0, 0]), ref_step(I.expand(9, 4, 4), Y[0, 0])) < 1e-12


def test_smoothness_and_jerk_match_reference():
    X = random_poses((3, 12), 2, spread=0.3)

    def ref_smooth(x):
        return ref_step(x[..., 1:, :, :], x[..., :-1, :, :]).sum(-1)

    def ref_jerk(x):
        R = x[..., :3, :3]
        q = torch.cat([x[..., :3, 3], ref_log(R[..., :1, :, :].transpose(-1, -2) @ R)], -1)
        j = q[..., 3:, :] - 3 * q[..., 2:-1, :] + 3 * q[..., 1:-2, :] - q[..., :-3, :]
        return (j**2).sum(-1).mean(-1)

    assert rel(G.smoothness_energy(X, "SE3"), ref_smooth(X)) < 1e-12
    assert rel(G.mean_squared_jerk(X, "SE3"), ref_jerk(X)) < 1e-12
    for a, b in zip(grads(lambda x: G.smoothness_energy(x, "SE3"), X), grads(ref_smooth, X)):
        assert rel(a, b) < 1e-11


def test_parts_functions_equal_pose_functions_in_any_layout():
    X, Y = random_poses((2, 7), 3), random_poses((2, 7), 4)
    R, p = X[..., :3, :3], X[..., :3, 3]
    # the same parts as component-major views (as from_flat_parts gives them)
    Rv = G.stack_matrix(G.matrix_entries(R), contiguous=False)
    pv = G.stack_vector(G.vector_entries(p), contiguous=False)
    assert not Rv.is_contiguous() and torch.equal(Rv, R) and torch.equal(pv, p)
    for Ra, pa in ((R, p), (Rv, pv)):
        d = G.se3_trajectory_distance_sq(Ra, pa, Y[..., :3, :3], Y[..., :3, 3])
        assert rel(d, G.trajectory_distance_sq(X, Y, "SE3")) < 1e-13
        assert rel(G.se3_smoothness_energy(Ra, pa), G.smoothness_energy(X, "SE3")) < 1e-13


def test_entries_round_trip_and_gradients_through_layouts():
    x = torch.randn(5, 6, 3, 4, dtype=F64)
    e = G.matrix_entries(x)
    assert all(torch.equal(e[4 * i + j], x[..., i, j]) for i in range(3) for j in range(4))
    for contiguous in (True, False):
        y = G.stack_matrix(e, rows=3, contiguous=contiguous)
        assert torch.equal(y, x) and y.is_contiguous() == contiguous
    assert torch.equal(G.stack_vector(G.vector_entries(x[0, 0])), x[0, 0])
    assert torch.equal(G.stack_matrix(G.matrix_entries(x[0, 0, :, :3])), x[0, 0, :, :3])  # no batch dimensions
    # gradients arriving in another layout (a transposed consumer) come back right
    (g,) = grads(lambda t: G.stack_matrix(G.matrix_entries(t)).transpose(0, 1) * 2, x)
    assert torch.allclose(g, 2 * grads(lambda t: t.transpose(0, 1), x)[0])


# ---- quaternions -----------------------------------------------------------------------------------------------
def quat_to_matrix(q: tuple[torch.Tensor, ...]) -> torch.Tensor:
    w, x, y, z = q
    return torch.stack([torch.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
                        torch.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
                        torch.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1)], -2)


def test_quaternion_exp_product_and_conversion():
    w, u = rotvecs(), rotvecs(seed=1)
    qw = G.quaternion_exp_entries(*w.unbind(-1))
    assert rel(quat_to_matrix(qw), ref_exp(w)) < 1e-13
    qu = G.quaternion_exp_entries(*u.unbind(-1))
    assert rel(quat_to_matrix(G.quaternion_mul_entries(qw, qu)), ref_exp(w) @ ref_exp(u)) < 1e-13
    back = G.quaternion_from_rotation_entries(G.matrix_entries(ref_exp(w)))
    assert rel(quat_to_matrix(back), ref_exp(w)) < 1e-13
    (g,) = grads(lambda t: torch.stack(G.quaternion_exp_entries(*t.unbind(-1)), -1), torch.zeros(3, 3, dtype=F64))
    assert torch.isfinite(g).all()


@pytest.mark.parametrize("dtype, tol", [(F64, 1e-11), (torch.float32, 1e-5)])
def test_quaternion_relative_angle_matches_matrix_form(dtype, tol):
    w, u = rotvecs(), rotvecs(seed=1)
    u[:, 0] = w[:, 0]  # identical rotations too
    w, u = w.to(dtype), u.to(dtype)

    def quat(a, b):
        return G.quaternion_relative_angle_sq_entries(G.quaternion_exp_entries(*a.unbind(-1)),
                                                      G.quaternion_exp_entries(*b.unbind(-1)))

    def matrix(a, b):
        return ref_angle_sq(ref_exp(a).transpose(-1, -2) @ ref_exp(b))

    assert rel(quat(w, u), matrix(w, u)) < tol
    assert rel(quat(w, w), matrix(w, w)) < tol  # the 1e-12 smoothing at the identity is the same
    for a, b in zip(grads(quat, w, u), grads(matrix, w, u)):
        assert rel(a, b) < 10 * tol
