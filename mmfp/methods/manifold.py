"""The motion manifold: an autoencoder g: X -> R^m, f: R^m -> X (stage 1 of MMFP).

Loss (per batch of demonstrations x_i):
    mean_i d^2(x_i, f(g(x_i))) + eta * mean_i |g(x_i)|^2 + delta * mean_z E(f)(z),
with E(f)(z) = sum_t |f^{t+1}(z) - f^t(z)|^2 taken at extrapolated mix-ups
z = a g(x_i) + (1 - a) g(x_j), a ~ U[a_low, a_high]. d^2 and E use the protocol metric
(SE(3): 20 |log(R^T R')|^2 + |p - p'|^2 per step; R^n: squared error).

Beyond the paper, ``decoder_basis: dct`` ends the decoder in a fixed low-pass layer
(:class:`mmfp.core.nets.TemporalBasis`): the last Linear gives K coefficients per coordinate and the trajectory is
their sum of the K slowest DCT cosines over the horizon. E penalises roughness only where it is evaluated (the
mix-ups); the basis rules out step-to-step jitter for every latent code, including the flow's samples.

Per step the demonstrations' coordinates are reused (``TrajectoryCoordinates.cached_data``), the codes and the
mix-ups are decoded in one pass, and d^2 and E are taken on the decoder's flat output without assembling poses
(``TrajectoryCoordinates.flat_distance_sq`` / ``flat_smoothness_energy``): the same loss up to float rounding.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import torch
from torch import nn

from mmfp.methods.base import LossModule, MethodConfig, TaskSpec
from mmfp.core.nets import TemporalBasis, mlp
from mmfp.core.representation import TrajectoryCoordinates


@dataclass
class ManifoldConfig(MethodConfig):
    latent_dim: int = 3
    encoder_hidden: tuple[int, ...] = (512, 256, 128)
    decoder_hidden: tuple[int, ...] = (128, 256, 512)
    eta: float = 1e-4
    delta: float = 1e-2
    mixup_low: float = -0.4
    mixup_high: float = 1.4
    n_mixup: int = 64
    input_noise: float = 0.0  # Gaussian noise on normalised encoder inputs (denoising), 0 = off
    decoder_basis: str = "none"  # "dct": the decoder's output is spanned by the first n_basis DCT vectors in time
    n_basis: int = 64  # K of decoder_basis (capped at the task's horizon T)

    def __post_init__(self) -> None:
        super().__post_init__()
        from mmfp.errors import MMFPError

        if self.latent_dim < 1:
            raise MMFPError("manifold.latent_dim must be >= 1")
        if self.eta < 0 or self.delta < 0:
            raise MMFPError("manifold.eta and manifold.delta must be >= 0")
        if not self.mixup_low < self.mixup_high:
            raise MMFPError("manifold.mixup_low must be < mixup_high")
        if self.decoder_basis not in ("none", "dct"):
            raise MMFPError(f"manifold.decoder_basis must be 'none' or 'dct', not {self.decoder_basis!r}")
        if self.n_basis < 1:
            raise MMFPError(f"manifold.n_basis must be >= 1, not {self.n_basis}")


class MotionManifold(LossModule):
    """Encoder g and decoder f over normalised flat trajectory coordinates."""

    name = "manifold"
    config_cls = ManifoldConfig

    def __init__(self, config: ManifoldConfig, spec: TaskSpec) -> None:
        super().__init__(config, spec)
        self.coords = TrajectoryCoordinates(spec.space, spec.T, spec.q_shape)
        D = self.coords.dim
        self.encoder = mlp(D, config.encoder_hidden, config.latent_dim)
        if config.decoder_basis == "dct":
            K = min(int(config.n_basis), spec.T)
            basis = TemporalBasis(spec.T, K, self.coords.step_dim)
            self.decoder = nn.Sequential(mlp(config.latent_dim, config.decoder_hidden, K * self.coords.step_dim), basis)
        else:
            self.decoder = mlp(config.latent_dim, config.decoder_hidden, D)
        self.params_hash = ""  # set by the runner: which task/params/seed this manifold was trained for

    def extra_state(self) -> dict[str, Any]:
        return {"params_hash": self.params_hash}

    def load_extra_state(self, extra: dict[str, Any]) -> None:
        self.params_hash = extra.get("params_hash", "")

    def setup_data(self, data: dict[str, Any]) -> None:
        self.coords.fit(data["x"])

    def encode(self, x: torch.Tensor) -> torch.Tensor:
        """g: (N, T, *Q) -> (N, m)."""
        return self.encoder(self.coords.to_flat(x))

    def decode(self, z: torch.Tensor) -> torch.Tensor:
        """f: (N, m) -> (N, T, *Q) in data units."""
        return self.coords.from_flat(self.decoder(z))

    def compute_loss(self, batch: dict[str, Any]) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
        cfg: ManifoldConfig = self.config
        gen = batch.get("generator")
        x = batch["x"]
        # the demonstrations' coordinates do not depend on the parameters: computed once per data tensor
        data = self.coords.coordinate_data(x) if x.requires_grad else self.coords.cached_data(x)
        flat = data.flat
        if cfg.input_noise > 0 and self.training:
            flat = flat + cfg.input_noise * torch.randn(flat.shape, generator=gen)
        z = self.encoder(flat)
        latent_norm = (z**2).sum(-1).mean()
        n = x.shape[0]
        i = torch.randint(0, n, (cfg.n_mixup,), generator=gen)
        j = torch.randint(0, n, (cfg.n_mixup,), generator=gen)
        a = cfg.mixup_low + (cfg.mixup_high - cfg.mixup_low) * torch.rand(cfg.n_mixup, 1, generator=gen)
        z_mix = a * z[i] + (1 - a) * z[j]
        # one decoder pass for the codes and the mix-ups (one set of weight-gradient products, none to accumulate)
        v, v_mix = self.decoder(torch.cat([z, z_mix])).split([n, cfg.n_mixup])
        recon = self.coords.flat_distance_sq(v, data).mean()
        energy = self.coords.flat_smoothness_energy(v_mix).mean()
        loss = recon + cfg.eta * latent_norm + cfg.delta * energy
        return loss, {"recon": recon.detach(), "latent_norm": latent_norm.detach(), "energy": energy.detach()}
