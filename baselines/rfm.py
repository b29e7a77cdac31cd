"""Riemannian flow matching baseline (Chen & Lipman 2023) on SE(3)^T = (SO(3) x R^3)^T.

Base distribution (x_0): a wrapped Gaussian in the local coordinates of
:class:`mmfp.core.representation.TrajectoryCoordinates` around the demos' per-step reference poses
(R_ref_t, p_ref_t): x_0 = from_flat(base_std * eps), eps ~ N(0, I_{6T}), i.e. per step and axis
R_0 = R_ref_t exp(sigma_rot * eps_rot), p_0 = p_ref_t + sigma_pos * eps_pos, with sigma the demos' RMS
deviation from the reference of that coordinate (``standardize: true``; ``false``: one scale, the RMS
spread in the protocol metric, sigma_rot = scale / sqrt(20), sigma_pos = scale). This is the SE(3)
analogue of FM's N(0, I) in normalised coordinates.

Path (per pose, the geodesic of the product metric): R_s = R_0 exp(s log(R_0^T R_1)),
p_s = (1 - s) p_0 + s p_1, with constant body-frame angular velocity omega = log(R_0^T R_1) and linear
velocity v = p_1 - p_0 (:class:`mmfp.methods.paths.GeodesicSE3Path`). A text-conditioned fully connected
ELU net reads the local coordinates to_flat(x_s) (normalised, D = 6T), s and c, and predicts the tangent [omega, v] per
step in the same normalised units (each coordinate divided by its sigma), or, with ``prediction: data``,
the end poses x_1 in normalised local coordinates (velocity log_{x_s}(x1_hat) / (1 - s)); the loss is the
mean squared error there (with ``standardize: false`` that is the protocol metric 20 |d omega|^2 + |d v|^2 / scale^2).
Sampling integrates on the group with :class:`mmfp.methods.solvers.ODESolver` and the path's step:
R <- R exp(h omega_hat), p <- p + h v_hat (``euler``), or the same step taken with the velocity at the
midpoint pose (``midpoint``).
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
from mmfp.methods.base import MethodConfig, MotionMethod, TaskSpec
from mmfp.methods.paths import GeodesicSE3Path
from mmfp.methods.solvers import ODESolver

RFM_SOLVERS = ("euler", "midpoint")


# ---- the method ------------------------------------------------------------------------------
@dataclass
class RFMConfig(MethodConfig):
    velocity_hidden: tuple[int, ...] = (512, 512, 512)
    text_hidden: tuple[int, ...] = (128,)
    text_embed_dim: int = 64
    time_freqs: int = 4
    batch_size: int = 128
    standardize: bool = True  # per-coordinate unit RMS on top of TrajectoryCoordinates (see FlatCoordinates)
    base_std: float = 1.0  # std of the base distribution in normalised local coordinates
    solver: str = "midpoint"
    ode_steps: int = 20
    # what the net predicts: "velocity" (the tangent [omega, v] of the geodesic) or "data" (the end poses
    # x_1, as normalised local coordinates; the velocity is then log_{x_s}(x1_hat) / (1 - s), the conditional
    # RFM field): as for FM and DDPM, the data parameterisation leaves far less noise in the samples
    prediction: str = "velocity"
    min_remaining: float = 1e-3  # clamp on 1 - s when turning a data prediction into a velocity
    sampling_fields: ClassVar[tuple[str, ...]] = ("solver", "ode_steps")

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.prediction not in ("velocity", "data"):
            raise MMFPError(f"rfm: prediction must be 'velocity' or 'data', got {self.prediction!r}")
        check_net_sizes("rfm", self.velocity_hidden, self.text_hidden, self.text_embed_dim, self.time_freqs,
                        self.batch_size)
        if self.solver not in RFM_SOLVERS:
            raise MMFPError(f"rfm: solver {self.solver!r} unknown; choose one of {RFM_SOLVERS}")
        if self.ode_steps < 1 or not self.base_std > 0:
            raise MMFPError("rfm: ode_steps must be >= 1 and base_std > 0")


class RiemannianFlowMatching(MotionMethod):
    """Text-conditioned Riemannian flow matching over SE(3)^T trajectories."""

    name = "rfm"
    per_text_streams = True  # its draws go through mmfp.core.noise
    # the geodesic steps are memory-bound: 2000 pouring samples take 37 s in calls of 100, 46 s in calls of 500 and
    # 55 s in one call (one thread), so the evaluation samples it one text at a time
    sample_batch_limit = 100
    spaces = ("SE3",)
    config_cls = RFMConfig

    def __init__(self, config: RFMConfig, spec: TaskSpec) -> None:
        super().__init__(config, spec)
        if spec.space != "SE3":
            raise MMFPError("rfm is for SE(3) trajectories; use fm for Euclidean ones")
        self.coords = FlatCoordinates(spec.space, spec.T, spec.q_shape)
        D = self.coords.dim
        self.velocity = TextConditionedField(D, spec.text_dim, config.text_hidden, config.text_embed_dim,
                                             config.velocity_hidden, D, config.time_freqs)
        self.path = GeodesicSE3Path()
        self._cache = FlatDataCache()

    def setup_data(self, data: dict[str, Any]) -> None:
        self.coords.fit(data["x"], self.config.standardize)
        self._cache = FlatDataCache()

    def _metric(self) -> torch.Tensor:
        """(6,) per-coordinate factors: tangent [omega, v] -> the network's normalised units
        ([sqrt(20) omega, v] / scale, then / coord_std with ``standardize``)."""
        return self.coords.tangent_factor()

    def base_sample(self, B: int, generator: noise.Noise = None, contiguous: bool = True) -> torch.Tensor:
        """x_0 (B, T, 4, 4) from the base distribution (a component-major view unless ``contiguous``)."""
        return self.coords.from_flat(self.config.base_std * noise.randn((B, self.coords.dim), generator),
                                     contiguous=contiguous)

    def predict_velocity(self, x: torch.Tensor, c: torch.Tensor, s: torch.Tensor,
                         contiguous: bool = True) -> torch.Tensor:
        """The tangent [omega_hat, v_hat] (B, T, 6) in data units at poses x (B, T, 4, 4); with
        ``contiguous=False`` the intermediate poses and the tangent may be component-major views."""
        u = self.velocity(self.coords.to_flat(x), c, s)
        if self.config.prediction == "data":
            x1_hat = self.coords.from_flat(u, contiguous=contiguous)
            return self.path.velocity_from_x1(x, x1_hat, s, self.config.min_remaining, contiguous=contiguous)
        return u.reshape(x.shape[0], self.spec.T, 6) / self._metric()

    def compute_loss(self, batch: dict[str, Any]) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
        cfg: RFMConfig = self.config
        gen = batch.get("generator")
        demo, c = pick_pairs(batch, cfg.batch_size, gen)
        x1 = batch["x"][demo]
        x0 = self.base_sample(cfg.batch_size, gen, contiguous=False)
        s = torch.rand(cfg.batch_size, generator=gen)
        with torch.no_grad():  # component-major poses: the path reads their entries without transposing copies
            sample = self.path.sample(x0, x1, s[:, None], contiguous=False)
            inp = self.coords.to_flat(sample.x_s)
            if cfg.prediction == "data":  # the end poses' flat coordinates, computed once for the training set
                target = self._cache.get(self.coords, batch["x"])[demo]
            else:
                target = (sample.dx_s * self._metric()).reshape(cfg.batch_size, -1)
        loss = ((self.velocity(inp, c, s) - target) ** 2).mean()
        return loss, {"flow_matching": loss.detach()}

    @torch.no_grad()
    def sample(self, texts: Sequence[str], n: int, generator: noise.Noise = None) -> torch.Tensor:
        cfg: RFMConfig = self.config
        c = self.text_vectors(texts).repeat_interleave(n, dim=0)
        # the ODE state stays component-major ((B, 4, 4, T) in memory) between steps: every step reads the poses'
        # entries, and in the (B, T, 4, 4) layout each read and write was a transposing copy of all the poses
        # (a third of the sampling time); the values, and so the samples, are the same
        solver = ODESolver(lambda x, s: self.predict_velocity(x, c, s, contiguous=False),
                           step=lambda x, u, h: self.path.step(x, u, h, contiguous=False))
        x = solver.sample(self.base_sample(c.shape[0], generator, contiguous=False), method=cfg.solver,
                          steps=cfg.ode_steps)
        return x.contiguous().reshape(len(texts), n, *x.shape[1:])
