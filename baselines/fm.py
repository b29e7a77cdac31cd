"""Flow matching baseline (Lipman et al. 2022), trained directly in the (normalised, flat) trajectory space.

x_1 is a whole trajectory as one vector of D = T * n numbers (:class:`mmfp.core.representation.TrajectoryCoordinates`,
R^n tasks only; each joint optionally standardised, ``standardize``), x_0 ~ N(0, I), conditional OT path x_s = (1 - s) x_0 + s x_1 with target velocity
x_1 - x_0 (:class:`mmfp.methods.paths.CondOTProbPath`); a text-conditioned fully connected ELU net v(x_s, s, c) is
trained with |v - (x_1 - x_0)|^2 (mean over coordinates). Sampling integrates dx/ds = v from s = 0 to 1
with :class:`mmfp.methods.solvers.ODESolver`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, ClassVar, Sequence

import torch

from mmfp.core import noise
from mmfp.methods.trajectory_space import (
    FlatCoordinates,
    FlatDataCache,
    TextConditionedField,
    check_net_sizes,
    pick_pairs,
)
from mmfp.errors import MMFPError
from mmfp.methods.paths import CondOTProbPath
from mmfp.methods.solvers import SOLVERS, ODESolver
from mmfp.methods.base import MethodConfig, MotionMethod, TaskSpec


@dataclass
class FMConfig(MethodConfig):
    velocity_hidden: tuple[int, ...] = (512, 512, 512)
    text_hidden: tuple[int, ...] = (128,)
    text_embed_dim: int = 64
    time_freqs: int = 4
    batch_size: int = 128
    standardize: bool = True  # per-coordinate unit RMS on top of TrajectoryCoordinates (see FlatCoordinates)
    solver: str = "midpoint"
    ode_steps: int = 20
    rtol: float = 1e-5
    atol: float = 1e-5
    # what the net predicts: "velocity" (Lipman et al.'s u = x_1 - x_0) or "data" (x_1 itself, the same path;
    # the velocity is then (x1_hat - x_s) / (1 - s)): with 10-30 demos in D = 400-5000 the data
    # parameterisation leaves far less residual noise in the samples (see the note of the baselines issue)
    prediction: str = "velocity"
    min_remaining: float = 1e-3  # clamp on 1 - s when turning a data prediction into a velocity
    conditioning: str = "input"  # text and time into the first layer ("input") or every layer ("every_layer")
    sampling_fields: ClassVar[tuple[str, ...]] = ("solver", "ode_steps", "rtol", "atol")

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.prediction not in ("velocity", "data"):
            raise MMFPError(f"fm: prediction must be 'velocity' or 'data', got {self.prediction!r}")
        check_net_sizes("fm", self.velocity_hidden, self.text_hidden, self.text_embed_dim, self.time_freqs,
                        self.batch_size)
        if self.solver not in SOLVERS:
            raise MMFPError(f"fm: solver {self.solver!r} unknown; choose one of {SOLVERS}")
        if self.ode_steps < 1:
            raise MMFPError("fm: ode_steps must be >= 1")


class FlowMatching(MotionMethod):
    """Text-conditioned flow matching over whole trajectories in R^(T n)."""

    name = "fm"
    per_text_streams = True  # its draws go through mmfp.core.noise
    spaces = ("euclidean",)
    config_cls = FMConfig

    def __init__(self, config: FMConfig, spec: TaskSpec) -> None:
        super().__init__(config, spec)
        if spec.space == "SE3":
            raise MMFPError("fm is Euclidean; use rfm for SE(3) trajectories")
        self.coords = FlatCoordinates(spec.space, spec.T, spec.q_shape)
        D = self.coords.dim
        self.velocity = TextConditionedField(D, spec.text_dim, config.text_hidden, config.text_embed_dim,
                                             config.velocity_hidden, D, config.time_freqs, config.conditioning)
        self.path = CondOTProbPath()
        self._cache = FlatDataCache()

    def setup_data(self, data: dict[str, Any]) -> None:
        self.coords.fit(data["x"], self.config.standardize)
        self._cache = FlatDataCache()

    def compute_loss(self, batch: dict[str, Any]) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
        cfg: FMConfig = self.config
        gen = batch.get("generator")
        flat = self._cache.get(self.coords, batch["x"])
        demo, c = pick_pairs(batch, cfg.batch_size, gen)
        x1 = flat[demo]
        x0 = torch.randn(x1.shape, generator=gen)
        s = torch.rand(cfg.batch_size, generator=gen)
        sample = self.path.sample(x0, x1, s)
        target = x1 if cfg.prediction == "data" else sample.dx_s
        loss = ((self.velocity(sample.x_s, c, s) - target) ** 2).mean()
        return loss, {"flow_matching": loss.detach()}

    def _velocity(self, x: torch.Tensor, c: torch.Tensor, s: torch.Tensor) -> torch.Tensor:
        """dx/ds at (x, s): the net's output, or (x1_hat - x) / (1 - s) for the data parameterisation."""
        out = self.velocity(x, c, s)
        if self.config.prediction == "velocity":
            return out
        return self.path.velocity_from_x1(x, out, s, self.config.min_remaining)

    @torch.no_grad()
    def sample_flat(self, c: torch.Tensor, generator: noise.Noise = None) -> torch.Tensor:
        """c (B, c_dim) -> x_1 (B, D) normalised flat samples."""
        cfg: FMConfig = self.config
        x0 = noise.randn((c.shape[0], self.coords.dim), generator)
        return ODESolver(lambda x, s: self._velocity(x, c, s)).sample(x0, method=cfg.solver, steps=cfg.ode_steps,
                                                                      rtol=cfg.rtol, atol=cfg.atol)

    @torch.no_grad()
    def sample(self, texts: Sequence[str], n: int, generator: noise.Noise = None) -> torch.Tensor:
        c = self.text_vectors(texts).repeat_interleave(n, dim=0)
        x = self.coords.from_flat(self.sample_flat(c, generator))
        return x.reshape(len(texts), n, *x.shape[1:])
