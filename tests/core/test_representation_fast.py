"""TrajectoryCoordinates' element-wise SE(3) maps against the matmul formulation (kept here), the loss shortcuts
(flat_distance_sq, flat_smoothness_energy, from_flat_parts) against the pose-based functions, and cached_data's
invalidation."""

from __future__ import annotations

import pytest
import torch

from mmfp.core.geometry import smoothness_energy, so3_exp, so3_log, trajectory_distance_sq
from mmfp.core.representation import TrajectoryCoordinates
from se3_reference import ref_from_flat

F64 = torch.float64


def ref_local(c: TrajectoryCoordinates, x: torch.Tensor) -> torch.Tensor:
    w = so3_log(c.ref_rot.transpose(-1, -2) @ x[..., :3, :3])
    return torch.cat([w, x[..., :3, 3] - c.ref_pos], -1)


def ref_to_flat(c: TrajectoryCoordinates, x: torch.Tensor) -> torch.Tensor:
    return (ref_local(c, x) * c._weights() / c.scale).reshape(x.shape[0], -1)


def rel(a: torch.Tensor, b: torch.Tensor) -> float:
    return float((a - b).abs().max() / b.abs().max())


@pytest.fixture(scope="module")
def se3(pouring):
    x = pouring.trajectories[:4, ::8].to(F64)  # 4 demos, 60 steps
    c = TrajectoryCoordinates("SE3", x.shape[1], (4, 4)).double().fit(x)
    v = c.to_flat(x) + 0.3 * torch.randn(4, c.dim, generator=torch.Generator().manual_seed(0), dtype=F64)
    return c, x, v


def test_maps_match_matmul_formulation(se3):
    c, x, v = se3
    assert rel(c.to_flat(x), ref_to_flat(c, x)) < 1e-12
    assert rel(c.from_flat(v), ref_from_flat(c, v)) < 1e-12
    assert c.from_flat(v).is_contiguous()
    R, p = c.from_flat_parts(v)
    assert rel(R, ref_from_flat(c, v)[..., :3, :3]) < 1e-12 and rel(p, ref_from_flat(c, v)[..., :3, 3]) < 1e-12


def test_loss_shortcuts_match_pose_functions_with_gradients(se3):
    c, x, v = se3
    data = c.cached_data(x)

    def short(u):
        return c.flat_distance_sq(u, data) + 1e-2 * c.flat_smoothness_energy(u)

    def poses(u):
        y = ref_from_flat(c, u)
        return trajectory_distance_sq(y, x, "SE3") + 1e-2 * smoothness_energy(y, "SE3")

    assert rel(short(v), poses(v)) < 1e-12
    pick = torch.tensor([2, 0, 2])  # a subset of the data, as the conditional baselines draw pairs
    subset = trajectory_distance_sq(ref_from_flat(c, v[:3]), x[pick], "SE3")
    assert rel(c.flat_distance_sq(v[:3], data.index(pick)), subset) < 1e-12
    u = v.clone().requires_grad_()
    g_short = torch.autograd.grad(short(u).sum(), u)[0]
    g_pose = torch.autograd.grad(poses(u).sum(), u)[0]
    assert rel(g_short, g_pose) < 1e-10
    # x with gradients: coordinate_data is differentiable
    xg = x.clone().requires_grad_()
    (gx,) = torch.autograd.grad(c.flat_distance_sq(v, c.coordinate_data(xg)).sum(), xg)
    (gx_ref,) = torch.autograd.grad(trajectory_distance_sq(ref_from_flat(c, v), xg, "SE3").sum(), xg)
    assert rel(gx, gx_ref) < 1e-10


def test_loss_shortcuts_euclidean(toy2d):
    x = toy2d.trajectories[:5]
    c = TrajectoryCoordinates("R2", x.shape[1], (2,)).fit(x)
    v = c.to_flat(x) + 0.1
    data = c.cached_data(x)
    assert torch.equal(data.flat, c.to_flat(x))
    assert torch.equal(c.flat_distance_sq(v, data), trajectory_distance_sq(c.from_flat(v), x, "R2"))
    assert torch.equal(c.flat_smoothness_energy(v), smoothness_energy(c.from_flat(v), "R2"))


def test_cached_data_reused_and_invalidated(se3):
    c, x, _ = se3
    c = TrajectoryCoordinates("SE3", c.T, (4, 4)).double().fit(x)
    x = x.clone()
    first = c.cached_data(x)
    assert c.cached_data(x) is first
    assert torch.equal(first.flat, c.to_flat(x)) and not first.flat.requires_grad
    assert c.cached_data(x.clone()) is not first  # another tensor
    c.cached_data(x)
    x[0, 0, 0, 3] += 1.0  # in-place change of the data
    changed = c.cached_data(x)
    assert changed is not first and torch.equal(changed.flat, c.to_flat(x))
    c.load_state_dict(c.state_dict())  # statistics copied in: versions change
    assert c.cached_data(x) is not changed
    stored = c.cached_data(x)
    y = x.clone()
    with torch.inference_mode():
        assert c.cached_data(x) is stored  # a stored entry is used
        made_inside = c.cached_data(y)  # but nothing is stored here (it could not be saved for backward)
        c.cached_data(x.clone())  # an inference tensor: no version to key on
    assert c.cached_data(y) is not made_inside


def test_reference_quaternions_follow_the_buffers(se3):
    c, x, v = se3
    c = TrajectoryCoordinates("SE3", c.T, (4, 4)).double().fit(x)
    before = c.flat_smoothness_energy(v)
    c.fit(x[:2])  # new reference rotations
    assert rel(c.flat_smoothness_energy(v), smoothness_energy(ref_from_flat(c, v), "SE3")) < 1e-12
    assert not torch.equal(before, c.flat_smoothness_energy(v))
