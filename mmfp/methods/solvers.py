"""Probability paths and ODE solvers for (latent) flow models. Plain tensors, no Lightning.

Conventions (Lipman et al.): s in [0, 1], z_0 ~ N(0, I) noise, z_1 data.
"""

from __future__ import annotations

from typing import Callable

import torch

Velocity = Callable[[torch.Tensor, torch.Tensor], torch.Tensor]  # (z (B, d), s (B,) or scalar) -> (B, d)


def straight_path(z0: torch.Tensor, z1: torch.Tensor, s: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Conditional OT path z_s = (1 - s) z_0 + s z_1 and its velocity z_1 - z_0. s (B,) -> (B, d) each."""
    s = s.reshape(-1, *([1] * (z0.dim() - 1)))
    return (1 - s) * z0 + s * z1, z1 - z0


SOLVERS = ("euler", "midpoint", "rk4", "dopri5")


@torch.no_grad()
def integrate(
    velocity: Velocity,
    z0: torch.Tensor,
    method: str = "midpoint",
    steps: int = 20,
    rtol: float = 1e-5,
    atol: float = 1e-5,
    return_path: bool = False,
) -> torch.Tensor:
    """Integrate dz/ds = v(z, s) from s = 0 to 1.

    Fixed-step ``euler``/``midpoint``/``rk4`` with ``steps`` steps, or adaptive ``dopri5`` (torchdiffeq).
    Returns z_1 (B, d), or the path (steps + 1, B, d) with ``return_path`` (dopri5: at steps + 1 even times).
    """
    if method not in SOLVERS:
        raise ValueError(f"unknown ODE solver {method!r}; choose one of {SOLVERS}")
    if method == "dopri5":
        from torchdiffeq import odeint

        ts = torch.linspace(0.0, 1.0, steps + 1 if return_path else 2, dtype=z0.dtype)
        path = odeint(lambda s, z: velocity(z, s), z0, ts, method="dopri5", rtol=rtol, atol=atol)
        return path if return_path else path[-1]
    h = 1.0 / steps
    z = z0
    path = [z0]
    for k in range(steps):
        s = torch.tensor(k * h, dtype=z0.dtype)
        if method == "euler":
            z = z + h * velocity(z, s)
        elif method == "midpoint":
            z = z + h * velocity(z + 0.5 * h * velocity(z, s), s + 0.5 * h)
        else:
            k1 = velocity(z, s)
            k2 = velocity(z + 0.5 * h * k1, s + 0.5 * h)
            k3 = velocity(z + 0.5 * h * k2, s + 0.5 * h)
            k4 = velocity(z + h * k3, s + h)
            z = z + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        if return_path:
            path.append(z)
    return torch.stack(path) if return_path else z
