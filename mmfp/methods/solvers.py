"""ODE solvers for flow models: integrate dx/ds = u(x, s) from s = 0 to 1. Plain tensors, no Lightning.

The probability paths whose velocities are integrated are in :mod:`mmfp.methods.paths`.
"""

from __future__ import annotations

from typing import Callable

import torch

Velocity = Callable[[torch.Tensor, torch.Tensor], torch.Tensor]  # (x (B, ...), s scalar) -> u (B, ...)
Step = Callable[[torch.Tensor, torch.Tensor, float], torch.Tensor]  # (x, u, h) -> x moved by h along u

SOLVERS = ("euler", "midpoint", "rk4", "dopri5")


def euclidean_step(x: torch.Tensor, u: torch.Tensor, h: float) -> torch.Tensor:
    """x + h u."""
    return x + h * u


class ODESolver:
    """Integrates ``velocity`` from s = 0 to 1 with fixed-step ``euler``/``midpoint``/``rk4`` or adaptive ``dopri5``.

    ``step`` moves a point along a velocity (default x + h u). A manifold supplies its own, e.g. the
    exponential map of :meth:`mmfp.methods.paths.GeodesicSE3Path.step` on SO(3) x R^3, where x is a pose and
    u a body-frame tangent: every stage is then a step from the current point (midpoint: the velocity at the
    half-step point, applied at the current point; rk4 combines its stages' tangents before stepping).
    ``dopri5`` (torchdiffeq) needs the Euclidean step.
    """

    def __init__(self, velocity: Velocity, step: Step = euclidean_step) -> None:
        self.velocity = velocity
        self.step = step

    @torch.no_grad()
    def sample(self, x_0: torch.Tensor, method: str = "midpoint", steps: int = 20, return_path: bool = False,
               rtol: float = 1e-5, atol: float = 1e-5) -> torch.Tensor:
        """x_0 (B, ...) -> x_1 (B, ...), or the path (steps + 1, B, ...) with ``return_path``
        (dopri5: at steps + 1 evenly spaced times; rtol/atol are dopri5's tolerances)."""
        if method not in SOLVERS:
            raise ValueError(f"unknown ODE solver {method!r}; choose one of {SOLVERS}")
        if method == "dopri5":
            return self._adaptive(x_0, steps, return_path, rtol, atol)
        u, step = self.velocity, self.step
        h = 1.0 / steps
        x = x_0
        path = [x_0]
        for k in range(steps):
            s = torch.tensor(k * h, dtype=x_0.dtype)
            if method == "euler":
                x = step(x, u(x, s), h)
            elif method == "midpoint":
                x = step(x, u(step(x, u(x, s), 0.5 * h), s + 0.5 * h), h)
            else:
                k1 = u(x, s)
                k2 = u(step(x, k1, 0.5 * h), s + 0.5 * h)
                k3 = u(step(x, k2, 0.5 * h), s + 0.5 * h)
                k4 = u(step(x, k3, h), s + h)
                x = step(x, k1 + 2 * k2 + 2 * k3 + k4, h / 6)
            if return_path:
                path.append(x)
        return torch.stack(path) if return_path else x

    def _adaptive(self, x_0: torch.Tensor, steps: int, return_path: bool, rtol: float, atol: float) -> torch.Tensor:
        if self.step is not euclidean_step:
            raise ValueError("dopri5 integrates in a vector space; use a fixed-step solver with a manifold step")
        from torchdiffeq import odeint

        ts = torch.linspace(0.0, 1.0, steps + 1 if return_path else 2, dtype=x_0.dtype)
        path = odeint(lambda s, x: self.velocity(x, s), x_0, ts, method="dopri5", rtol=rtol, atol=atol)
        return path if return_path else path[-1]
