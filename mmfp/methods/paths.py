"""Probability paths of the flow models: schedulers, affine Gaussian paths and the SE(3) geodesic path.

Conventions (Lipman et al. 2022): s in [0, 1], noise x_0 at s = 0, data x_1 at s = 1. A
:class:`Scheduler` gives (alpha_s, sigma_s) and their s-derivatives; :class:`AffineProbPath` turns it
into the conditional path
    x_s = sigma_s x_0 + alpha_s x_1,   x_0 ~ N(0, I),
with target velocity dx_s = d/ds x_s, evaluated as the conditional field at x_s,
    u_s(x_s | x_1) = (sigma_s' / sigma_s) (x_s - alpha_s x_1) + alpha_s' x_1.
:class:`CondOTProbPath` is the straight path (alpha = s, sigma = 1 - s) in its closed forms;
:class:`GeodesicSE3Path` is the geodesic path of RFM on SO(3) x R^3 per pose. Plain tensors, no Lightning.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import torch

from mmfp.core.geometry import (
    matrix_entries,
    mm_entries,
    mm_tn_entries,
    pose_entries,
    poses_from_entries,
    so3_exp_entries,
    so3_log_entries,
    stack_vector,
    vector_entries,
)
from mmfp.errors import MMFPError


@dataclass(frozen=True)
class SchedulerOutput:
    """alpha_s, sigma_s, d alpha_s / ds, d sigma_s / ds, each shaped like s."""

    alpha: torch.Tensor
    sigma: torch.Tensor
    d_alpha: torch.Tensor
    d_sigma: torch.Tensor


@dataclass(frozen=True)
class PathSample:
    """x_s (B, ...) on the path and its target velocity dx_s (B, ...; the tangent (B, T, 6) for SE(3))."""

    x_s: torch.Tensor
    dx_s: torch.Tensor


class Scheduler(Protocol):
    s_max: float  # training times are drawn from U[0, s_max)

    def __call__(self, s: torch.Tensor) -> SchedulerOutput: ...


# ---- schedulers --------------------------------------------------------------------------------
@dataclass(frozen=True)
class CondOTScheduler:
    """alpha = s, sigma = 1 - s (the conditional OT / straight path)."""

    s_max: float = 1.0

    def __call__(self, s: torch.Tensor) -> SchedulerOutput:
        return SchedulerOutput(s, 1 - s, torch.ones_like(s), -torch.ones_like(s))


@dataclass(frozen=True)
class GaussianScheduler:
    """Shared part of the diffusion schedulers: s is clamped to [0, 1 - time_eps] and sigma floored at sigma_min."""

    sigma_min: float = 1e-4
    time_eps: float = 1e-3

    def __post_init__(self) -> None:
        if not (0 <= self.time_eps < 1 and self.sigma_min > 0):
            raise MMFPError("time_eps must be in [0, 1) and sigma_min > 0")

    @property
    def s_max(self) -> float:
        return 1 - self.time_eps

    def _clamped(self, s: torch.Tensor) -> torch.Tensor:
        s = torch.as_tensor(s)
        s = s if s.is_floating_point() else s.to(torch.get_default_dtype())
        return s.clamp(0.0, 1.0 - self.time_eps)


@dataclass(frozen=True)
class VEScheduler(GaussianScheduler):
    """Variance exploding: alpha = 1, sigma = max(sigma_max (1 - s), sigma_min) (d sigma = 0 on the floor)."""

    sigma_max: float = 3.0

    def __call__(self, s: torch.Tensor) -> SchedulerOutput:
        s = self._clamped(s)
        raw = self.sigma_max * (1 - s)
        sigma = raw.clamp_min(self.sigma_min)
        d_sigma = torch.where(raw > self.sigma_min, torch.full_like(s, -self.sigma_max), torch.zeros_like(s))
        return SchedulerOutput(torch.ones_like(s), sigma, torch.zeros_like(s), d_sigma)


@dataclass(frozen=True)
class VPScheduler(GaussianScheduler):
    """Variance preserving: alpha = exp(-k (1 - s)^2), sigma = sqrt(max(1 - alpha^2, sigma_min^2))."""

    k: float = 5.0

    def __call__(self, s: torch.Tensor) -> SchedulerOutput:
        s = self._clamped(s)
        alpha = torch.exp(-self.k * (1 - s) ** 2)
        d_alpha = 2 * self.k * (1 - s) * alpha
        sigma = torch.sqrt((1 - alpha**2).clamp_min(self.sigma_min**2))
        return SchedulerOutput(alpha, sigma, d_alpha, -alpha * d_alpha / sigma)


# ---- affine paths ------------------------------------------------------------------------------
def _like(c: torch.Tensor, x: torch.Tensor) -> torch.Tensor:
    """A per-sample coefficient (B,) as (B, 1, ..., 1) against x (B, ...); a scalar stays a scalar."""
    return c.reshape(-1, *([1] * (x.dim() - 1))) if c.dim() else c


class AffineProbPath:
    """x_s = sigma_s x_0 + alpha_s x_1 for a :class:`Scheduler`; x (B, ...), s (B,) or a scalar."""

    def __init__(self, scheduler: Scheduler) -> None:
        self.scheduler = scheduler

    def coefficients(self, s: torch.Tensor, like: torch.Tensor) -> SchedulerOutput:
        """The scheduler at s, shaped to broadcast against ``like`` (B, ...)."""
        c = self.scheduler(s)
        return SchedulerOutput(*(_like(v, like) for v in (c.alpha, c.sigma, c.d_alpha, c.d_sigma)))

    def sample_times(self, n: int, generator: torch.Generator | None = None) -> torch.Tensor:
        """Training times s ~ U[0, s_max): (n,)."""
        return torch.rand(n, generator=generator) * self.scheduler.s_max

    def sample(self, x_0: torch.Tensor, x_1: torch.Tensor, s: torch.Tensor) -> PathSample:
        """x_s and its target velocity u_s(x_s | x_1); x_0, x_1 (B, ...)."""
        c = self.coefficients(s, x_1)
        x_s = c.sigma * x_0 + c.alpha * x_1
        return PathSample(x_s, self.velocity_from_x1(x_s, x_1, s))

    def velocity_from_x1(self, x_s: torch.Tensor, x1_hat: torch.Tensor, s: torch.Tensor,
                         min_sigma: float = 0.0) -> torch.Tensor:
        """The conditional field towards a (predicted) end point: (sigma' / sigma) (x_s - alpha x1_hat) + alpha' x1_hat,
        sigma floored at ``min_sigma``. x_s, x1_hat (B, ...) -> (B, ...)."""
        c = self.coefficients(s, x_s)
        return c.d_sigma / c.sigma.clamp_min(min_sigma) * (x_s - c.alpha * x1_hat) + c.d_alpha * x1_hat

    @property
    def sigma0(self) -> float:
        """sigma at s = 0: the std of the ODE's initial distribution N(0, sigma_0^2 I)."""
        return float(self.scheduler(torch.zeros(())).sigma)


class CondOTProbPath(AffineProbPath):
    """The straight path x_s = (1 - s) x_0 + s x_1 with its closed forms: target x_1 - x_0 and
    u_s(x_s | x1_hat) = (x1_hat - x_s) / (1 - s) (the general forms divide by sigma_1 = 0)."""

    def __init__(self) -> None:
        super().__init__(CondOTScheduler())

    def sample(self, x_0: torch.Tensor, x_1: torch.Tensor, s: torch.Tensor) -> PathSample:
        c = self.coefficients(s, x_1)
        return PathSample(c.sigma * x_0 + c.alpha * x_1, x_1 - x_0)

    def velocity_from_x1(self, x_s: torch.Tensor, x1_hat: torch.Tensor, s: torch.Tensor,
                         min_sigma: float = 0.0) -> torch.Tensor:
        """(x1_hat - x_s) / max(1 - s, min_sigma)."""
        return (x1_hat - x_s) / self.coefficients(s, x_s).sigma.clamp_min(min_sigma)


# ---- SE(3) -------------------------------------------------------------------------------------
# Element-wise on the entries of the rotations and positions (:mod:`mmfp.core.geometry`): no batched 3x3 products
# and no zero-filled poses.
def poses(R: torch.Tensor, p: torch.Tensor) -> torch.Tensor:
    """Rotations (..., 3, 3) and positions (..., 3) -> homogeneous (..., 4, 4)."""
    return poses_from_entries(matrix_entries(R), vector_entries(p))


class GeodesicSE3Path:
    """The geodesic of SO(3) x R^3 per pose: R_s = R_0 exp(s omega), p_s = (1 - s) p_0 + s p_1, with the
    constant body-frame velocity [omega, v] = [log(R_0^T R_1), p_1 - p_0] (dR_s/ds = R_s [omega]_x).

    Poses are homogeneous (..., 4, 4); tangents [omega, v] (..., 6).
    """

    def sample(self, x_0: torch.Tensor, x_1: torch.Tensor, s: torch.Tensor, contiguous: bool = True) -> PathSample:
        """x_0, x_1 (..., 4, 4), s broadcastable to (...) -> x_s (..., 4, 4), dx_s (..., 6) (component-major
        views unless ``contiguous``)."""
        (R0, p0), (R1, p1) = pose_entries(x_0), pose_entries(x_1)  # 9 and 3 entries, each (...)
        omega = so3_log_entries(mm_tn_entries(R0, R1))
        v = tuple(b - a for a, b in zip(p0, p1))
        s = torch.as_tensor(s, dtype=p0[0].dtype)
        R_s = mm_entries(R0, so3_exp_entries(*(s * w for w in omega)))
        p_s = tuple(a + s * d for a, d in zip(p0, v))
        # the tangent broadcast to the shape of x_s (stack_vector broadcasts its entries)
        shape = torch.broadcast_shapes(*(e.shape for e in (*R_s, *p_s)))
        dx_s = stack_vector(tuple(e.expand(shape) for e in (*omega, *v)), contiguous=contiguous)
        return PathSample(poses_from_entries(R_s, p_s, contiguous=contiguous), dx_s)

    def velocity_from_x1(self, x_s: torch.Tensor, x1_hat: torch.Tensor, s: torch.Tensor,
                         min_remaining: float = 0.0, contiguous: bool = True) -> torch.Tensor:
        """The geodesic velocity towards x1_hat over the remaining time: log_{x_s}(x1_hat) / max(1 - s, min_remaining).
        x_s, x1_hat (..., 4, 4), s a scalar -> (..., 6) (a component-major view unless ``contiguous``)."""
        (R, p), (R1, p1) = pose_entries(x_s), pose_entries(x1_hat)
        remaining = (1.0 - torch.as_tensor(s, dtype=p[0].dtype)).clamp_min(min_remaining)
        omega = so3_log_entries(mm_tn_entries(R, R1))
        return stack_vector((*omega, *(b - a for a, b in zip(p, p1))), contiguous=contiguous) / remaining

    @staticmethod
    def step(x: torch.Tensor, u: torch.Tensor, h: float, contiguous: bool = True) -> torch.Tensor:
        """One explicit step along the body-frame velocity u = [omega, v] (..., 6): (R exp(h omega), p + h v);
        x (..., 4, 4) -> (..., 4, 4) (a component-major view unless ``contiguous``)."""
        R, p = pose_entries(x)
        w = vector_entries(u)  # 6 components, each (...)
        R_new = mm_entries(R, so3_exp_entries(h * w[0], h * w[1], h * w[2]))
        return poses_from_entries(R_new, tuple(pi + h * vi for pi, vi in zip(p, w[3:])), contiguous=contiguous)
