"""TCVAE: task-conditioned variational autoencoder (Noseworthy et al. 2019), text as the task.

- encoder q(z | x) = N(mu(x), diag(exp(logvar(x)))): MLP on normalised flat coordinates -> (mu, logvar),
  reparametrised; the latent does not see the text;
- text embedding h: Sentence-BERT vector (384) -> tau (64) (MLP), trained jointly;
- decoder f(z, tau) -> trajectory (normalised flat coordinates, decoded to data units; SE(3) rotations
  valid by construction);
- prior N(0, I), shared by all texts.

Loss over a minibatch of (demo, text) pairs (the negative beta-ELBO):
    mean d^2(x, f(z, h(c))) / s + beta * mean KL(q(z | x) || N(0, I)),   z ~ q(z | x),
with d^2 the protocol metric and s = half the mean pairwise d^2 among the demos (a fixed buffer),
so that ``beta`` is unit-free (a Gaussian likelihood with variance ~ the data's). Sampling: z ~ N(0, I),
decode with the text's tau.

Per step the demonstrations' coordinates are reused (``TrajectoryCoordinates.cached_data``) and d^2 is taken on
the decoder's flat output without assembling poses (``TrajectoryCoordinates.flat_distance_sq``): the same loss
up to float rounding.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Sequence

import torch

from mmfp.core import noise
from mmfp.methods.conditional_decoder import ConditionalDecoder, gaussian_kl, pairwise_scale, sample_pairs
from mmfp.errors import MMFPError
from mmfp.methods.base import MethodConfig, MotionMethod, TaskSpec
from mmfp.methods.text_conditioning import TextEmbedding
from mmfp.core.nets import mlp
from mmfp.core.representation import TrajectoryCoordinates


@dataclass
class TCVAEConfig(MethodConfig):
    latent_dim: int = 3
    text_dim: int = 64  # tau = h(c)
    text_hidden: tuple[int, ...] = (128,)
    encoder_hidden: tuple[int, ...] = (512, 256, 128)
    decoder_hidden: tuple[int, ...] = (128, 256, 512)
    beta: float = 1e-3  # KL weight, relative to the reconstruction in units of the data variance
    batch_size: int = 128  # (demo, text) pairs per step

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.latent_dim < 1 or self.text_dim < 1:
            raise MMFPError("tcvae: latent_dim and text_dim must be >= 1")
        if self.beta < 0:
            raise MMFPError(f"tcvae: beta must be >= 0, got {self.beta}")
        if self.batch_size < 1:
            raise MMFPError("tcvae: batch_size must be >= 1")


class TCVAE(MotionMethod):
    name = "tcvae"
    per_text_streams = True  # its draws go through mmfp.core.noise
    config_cls = TCVAEConfig

    def __init__(self, config: TCVAEConfig, spec: TaskSpec) -> None:
        super().__init__(config, spec)
        self.coords = TrajectoryCoordinates(spec.space, spec.T, spec.q_shape)
        D = self.coords.dim
        m = config.latent_dim
        self.encoder = mlp(D, config.encoder_hidden, 2 * m)
        self.h = TextEmbedding(spec.text_dim, config.text_hidden, config.text_dim)
        self.decoder = ConditionalDecoder(m, config.text_dim, config.decoder_hidden, D)
        self.register_buffer("recon_scale", torch.ones(()))

    def setup_data(self, data: dict[str, Any]) -> None:
        self.coords.fit(data["x"])
        self.recon_scale.copy_(pairwise_scale(data["x"], self.spec.space))

    # ---- model pieces ------------------------------------------------------------------------
    def posterior(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """q(z | x): (N, T, *Q) -> mu (N, m), logvar (N, m)."""
        return self._posterior_flat(self.coords.to_flat(x))

    def _posterior_flat(self, flat: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """q(z | x) from the flat coordinates (N, D) of x -> mu (N, m), logvar (N, m)."""
        mu, logvar = self.encoder(flat).chunk(2, dim=-1)
        return mu, logvar.clamp(-12.0, 6.0)

    def encode(self, x: torch.Tensor) -> torch.Tensor:
        """The posterior mean (N, m)."""
        return self.posterior(x)[0]

    def decode_with(self, z: torch.Tensor, tau: torch.Tensor) -> torch.Tensor:
        """f(z, tau): (B, m), (B, p) -> (B, T, *Q) in data units."""
        return self.coords.from_flat(self.decoder(z, tau))

    def compute_loss(self, batch: dict[str, Any]) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
        cfg: TCVAEConfig = self.config
        gen = batch.get("generator")
        x = batch["x"]
        # the demonstrations' coordinates do not depend on the parameters: computed once per data tensor
        data = self.coords.coordinate_data(x) if x.requires_grad else self.coords.cached_data(x)
        mu_all, logvar_all = self._posterior_flat(data.flat)  # each demo once, then index the pairs
        demo, text = sample_pairs(batch["pairs"], cfg.batch_size, gen)
        mu, logvar = mu_all[demo], logvar_all[demo]
        z = mu + torch.exp(0.5 * logvar) * torch.randn(mu.shape, generator=gen)
        tau = self.h(batch["text_vecs"][text])
        recon = self.coords.flat_distance_sq(self.decoder(z, tau), data.index(demo)).mean() / self.recon_scale
        kl = gaussian_kl(mu, logvar).mean()
        loss = recon + cfg.beta * kl
        return loss, {"recon": recon.detach(), "kl": kl.detach()}

    # ---- generation --------------------------------------------------------------------------
    @torch.no_grad()
    def sample(self, texts: Sequence[str], n: int, generator: noise.Noise = None) -> torch.Tensor:
        tau = self.text_vectors(texts, self.h).repeat_interleave(n, dim=0)
        z = noise.randn((len(texts) * n, self.config.latent_dim), generator)
        x = self.decode_with(z, tau)
        return x.reshape(len(texts), n, *x.shape[1:])
