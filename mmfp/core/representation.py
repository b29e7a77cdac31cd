"""Flat, normalised coordinates of trajectories, and back.

A :class:`TrajectoryCoordinates` maps trajectories (N, T, *Q) in data units to vectors (N, D) with
roughly unit scale, and back. Its statistics are buffers, so any module holding one is self-contained.

- R^n: (x - mean_t) / scale, D = T * n.
- SE(3): local coordinates around a per-step reference pose (R_ref_t, p_ref_t):
  w_t = log(R_ref_t^T R_t) (rotation vector), u_t = p_t - p_ref_t; D = T * 6. Back: R_t = R_ref_t exp(w_t),
  so decoded rotations are valid by construction. Rotation and position are scaled separately, with the
  rotation scale sqrt(20) times the position one so that unit errors match the protocol metric.

The SE(3) maps are element-wise on the entries of the rotations (:mod:`mmfp.core.geometry`). For training losses
on decoded vectors there are shortcuts that never assemble (N, T, 4, 4) poses:

- ``flat_distance_sq(v, data)``: the protocol d^2 of ``from_flat(v)`` to data given as :class:`CoordinateData`
  (``coordinate_data(x)``, or ``cached_data(x)``, kept for a fixed tensor such as the training demonstrations);
- ``flat_smoothness_energy(v)``: the smoothness energy E of ``from_flat(v)``;
- ``from_flat_parts(v)``: the rotations and positions of ``from_flat(v)``, not poses.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import torch
from torch import nn

from mmfp.core.geometry import (
    ROTATION_WEIGHT,
    Entries,
    matrix_entries,
    mm_entries,
    mm_tn_entries,
    pose_entries,
    poses_from_entries,
    project_to_so3,
    quaternion_exp_entries,
    quaternion_from_rotation_entries,
    quaternion_mul_entries,
    relative_rotation_angle_sq_entries,
    se3_smoothness_energy_quaternion_entries,
    smoothness_energy,
    so3_exp_entries,
    so3_log_entries,
    squared_distance_entries,
    stack_matrix,
    stack_vector,
    trajectory_distance_sq,
    vector_entries,
)


@dataclass(frozen=True)
class CoordinateData:
    """Trajectories x (N, T, *Q) with what the losses need of them: ``flat`` = ``to_flat(x)`` (N, D); for SE(3) also
    ``local_rot`` = R_ref_t^T R_t (N, T, 3, 3) and the positions ``pos`` (N, T, 3) (views of component-major
    tensors), else None."""

    x: torch.Tensor
    flat: torch.Tensor
    local_rot: torch.Tensor | None = None
    pos: torch.Tensor | None = None

    def index(self, idx: torch.Tensor) -> "CoordinateData":
        """The trajectories ``idx`` (an index tensor (B,)) of these: every field indexed along its first dimension."""
        return CoordinateData(*(None if t is None else t[idx] for t in (self.x, self.flat, self.local_rot, self.pos)))


def _tensor_key(tensors: tuple[torch.Tensor, ...]) -> tuple:
    """What a result computed from ``tensors`` depends on: each tensor and its version counter."""
    return tuple((t, t._version) for t in tensors)


def _same_key(a: tuple, b: tuple) -> bool:
    return len(a) == len(b) and all(t is c and v == cv for (t, v), (c, cv) in zip(a, b))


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
        self._memo: dict[str, tuple[tuple, object]] = {}  # name -> (key of what it depends on, value)

    def __getstate__(self) -> dict:
        state = dict(self.__dict__)
        state["_memo"] = {}  # copies and pickles start without memoised data
        return state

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

    # ---- memoised functions of fixed tensors ---------------------------------------------------------------
    def _memoised(self, name: str, depends: tuple[torch.Tensor, ...], compute: Callable[[], object]) -> object:
        """``compute()``, reused while ``depends`` are the same tensors with the same versions (in-place changes,
        ``fit`` and ``load_state_dict`` bump a tensor's version; moving the module replaces its buffers). Nothing
        is stored under ``torch.inference_mode`` (its results could not be saved for backward later), and inference
        tensors (which have no versions) are never looked up."""
        if any(t.is_inference() for t in depends):
            return compute()
        memo = self.__dict__.setdefault("_memo", {})
        key = _tensor_key(depends)
        hit = memo.get(name)
        if hit is not None and _same_key(hit[0], key):
            return hit[1]
        value = compute()
        if not torch.is_inference_mode_enabled():
            memo[name] = (key, value)
        return value

    def _ref_quaternion(self) -> Entries:
        """The unit quaternions (4 entries (T,)) of the reference rotations."""
        def compute() -> Entries:
            with torch.no_grad():
                return quaternion_from_rotation_entries(matrix_entries(self.ref_rot))

        return self._memoised("ref_quaternion", (self.ref_rot,), compute)

    # ---- to flat -------------------------------------------------------------------------------------------
    def _relative_to_reference(self, x: torch.Tensor) -> tuple[Entries, Entries]:
        """SE(3) trajectories (..., T, 4, 4) -> (entries of R_ref_t^T R_t, position components), each (..., T)."""
        R, p = pose_entries(x)
        return mm_tn_entries(matrix_entries(self.ref_rot), R), p

    def _local_from(self, local_rot: Entries, p: Entries) -> Entries:
        """The 6 local coordinates [w, u] from R_ref^T R and p."""
        w = so3_log_entries(local_rot)
        u = tuple(pi - ri for pi, ri in zip(p, vector_entries(self.ref_pos)))
        return (*w, *u)

    def _local(self, x: torch.Tensor) -> torch.Tensor:
        """SE(3) trajectories (..., T, 4, 4) -> local coordinates (..., T, 6) = [w, u]."""
        return stack_vector(self._local_from(*self._relative_to_reference(x)))

    def _weights(self) -> torch.Tensor:
        """Per-coordinate weights so that unit changes cost the protocol metric."""
        if self.space == "SE3":
            return torch.tensor([ROTATION_WEIGHT**0.5] * 3 + [1.0] * 3, device=self.scale.device)
        return torch.ones(self.step_dim, device=self.scale.device)

    def _normalise(self, local: torch.Tensor) -> torch.Tensor:
        """Local coordinates (N, T, step_dim) -> flat (N, D)."""
        if self.space == "SE3":
            local = local * self._weights()
        return (local / self.scale).reshape(local.shape[0], -1)

    def to_flat(self, x: torch.Tensor) -> torch.Tensor:
        """(N, T, *Q) -> (N, T * step_dim), normalised."""
        if self.space == "SE3":
            return self._normalise(self._local(x))
        return self._normalise(x - self.mean)

    # ---- from flat -----------------------------------------------------------------------------------------
    def _local_components(self, v: torch.Tensor) -> Entries:
        """SE(3): (N, T * 6) -> the 6 local coordinates [w, u] in data units, each (N, T)."""
        factor = self.scale / self._weights().to(self.scale.dtype)  # (a 0-dim scale alone would not promote)
        local = v.reshape(v.shape[0], self.T, self.step_dim) * factor
        return vector_entries(local)  # one transposing copy: component-major

    def _positions(self, u: Entries) -> Entries:
        return tuple(ui + ri for ui, ri in zip(u, vector_entries(self.ref_pos)))

    def _flat_entries(self, v: torch.Tensor) -> tuple[Entries, Entries]:
        """SE(3): (N, T * 6) -> (the 9 entries of R_t = R_ref_t exp(w_t), the 3 of p_t = p_ref_t + u_t), each (N, T)."""
        c = self._local_components(v)
        return mm_entries(matrix_entries(self.ref_rot), so3_exp_entries(*c[:3])), self._positions(c[3:])

    def from_flat_parts(self, v: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """SE(3): (N, T * 6) -> rotations R (N, T, 3, 3) and positions p (N, T, 3) in data units, the parts of
        ``from_flat(v)``, as views of component-major tensors (not contiguous; the fastest input of
        :func:`mmfp.core.geometry.se3_trajectory_distance_sq` and :func:`~mmfp.core.geometry.se3_smoothness_energy`)."""
        if self.space != "SE3":
            raise ValueError("from_flat_parts is for SE(3) coordinates")
        R, p = self._flat_entries(v)
        return stack_matrix(R, contiguous=False), stack_vector(p, contiguous=False)

    def from_flat(self, v: torch.Tensor, contiguous: bool = True) -> torch.Tensor:
        """(N, T * step_dim) -> trajectories (N, T, *Q) in data units. SE(3) with ``contiguous=False``: poses as a
        component-major view (no transposing copy), the fastest input of the next pose-entry read."""
        if self.space != "SE3":
            local = v.reshape(v.shape[0], self.T, self.step_dim) * self.scale
            return local + self.mean
        return poses_from_entries(*self._flat_entries(v), contiguous=contiguous)

    # ---- losses on flat vectors, without poses -------------------------------------------------------------
    def coordinate_data(self, x: torch.Tensor) -> CoordinateData:
        """x (N, T, *Q) with its flat coordinates and (SE(3)) its rotations relative to the reference and its
        positions; differentiable in x."""
        if self.space != "SE3":
            return CoordinateData(x, self.to_flat(x))
        local_rot, p = self._relative_to_reference(x)
        flat = self._normalise(stack_vector(self._local_from(local_rot, p)))
        return CoordinateData(x, flat, stack_matrix(local_rot, contiguous=False), stack_vector(p, contiguous=False))

    def cached_data(self, x: torch.Tensor) -> CoordinateData:
        """:meth:`coordinate_data` of x without gradients, computed once and reused while ``x`` is the same tensor,
        unmodified, and the statistics (buffers) are unchanged (one tensor is kept: the last one asked for)."""
        def compute() -> CoordinateData:
            with torch.no_grad():
                return self.coordinate_data(x)

        return self._memoised("data", (x, *self.buffers()), compute)

    def flat_distance_sq(self, v: torch.Tensor, data: CoordinateData) -> torch.Tensor:
        """The protocol d^2 (mean over time) between ``from_flat(v)`` (v (N, D)) and ``data.x`` (N, T, *Q) -> (N,).
        SE(3): |log(R_t^T R_x,t)|^2 = |log(exp(w_t)^T (R_ref_t^T R_x,t))|^2, so no product with the reference."""
        if self.space != "SE3":
            return trajectory_distance_sq(self.from_flat(v), data.x, self.space)
        c = self._local_components(v)
        rot = relative_rotation_angle_sq_entries(so3_exp_entries(*c[:3]), matrix_entries(data.local_rot))
        pos = squared_distance_entries(self._positions(c[3:]), vector_entries(data.pos))
        return (ROTATION_WEIGHT * rot + pos).mean(-1)

    def flat_smoothness_energy(self, v: torch.Tensor) -> torch.Tensor:
        """:func:`mmfp.core.geometry.smoothness_energy` of ``from_flat(v)`` (v (N, D)) -> (N,); SE(3) with the
        rotations as unit quaternions q_ref_t exp(w_t) (the same angles up to rounding, half the work)."""
        if self.space != "SE3":
            return smoothness_energy(self.from_flat(v), self.space)
        c = self._local_components(v)
        q = quaternion_mul_entries(self._ref_quaternion(), quaternion_exp_entries(*c[:3]))
        return se3_smoothness_energy_quaternion_entries(q, self._positions(c[3:]))
