"""MMP: motion manifold primitives with a conditional decoder and a Gaussian-mixture prior (Lee et al. 2023).

- deterministic encoder g(x) -> z (R^m), text-independent;
- text embedding h: Sentence-BERT vector (384) -> tau (64), trained jointly;
- conditional decoder f(z, tau) -> trajectory;
- training loss over a minibatch of (demo, text) pairs, with MMFP's manifold regularisers:
      mean d^2(x, f(g(x), h(c))) + eta * mean |g(x)|^2 + delta * mean E(f(z_mix, h(c))),
  E the smoothness energy at extrapolated mix-ups z_mix = a g(x_i) + (1 - a) g(x_j), a ~ U[low, high]
  (the text of each mix-up: that of a random training pair);
- after training (``on_train_end``), a full-covariance GMM with ``gmm_components`` components is fitted
  by EM to the demos' codes g(x_i); its weights/means/covariances are buffers, so checkpoints are
  self-contained. The prior is shared by all texts.
Sampling: z ~ GMM, decode with the text's tau.

Per step the demonstrations' coordinates are reused (``TrajectoryCoordinates.cached_data``), the pairs and the
mix-ups are decoded in one pass, and d^2 and E are taken on the decoder's flat output without assembling poses
(``TrajectoryCoordinates.flat_distance_sq`` / ``flat_smoothness_energy``): the same loss up to float rounding.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Sequence

import torch

from mmfp.core import noise
from mmfp.methods.conditional_decoder import ConditionalDecoder, fit_gmm, sample_gmm, sample_pairs
from mmfp.errors import MMFPError
from mmfp.methods.base import MethodConfig, MotionMethod, TaskSpec
from mmfp.methods.text_conditioning import TextEmbedding
from mmfp.core.nets import mlp
from mmfp.core.representation import TrajectoryCoordinates


@dataclass
class MMPConfig(MethodConfig):
    latent_dim: int = 3
    text_dim: int = 64
    text_hidden: tuple[int, ...] = (128,)
    encoder_hidden: tuple[int, ...] = (512, 256, 128)
    decoder_hidden: tuple[int, ...] = (128, 256, 512)
    eta: float = 1e-4
    delta: float = 1e-2
    mixup_low: float = -0.4
    mixup_high: float = 1.4
    n_mixup: int = 64
    batch_size: int = 128  # (demo, text) pairs per step
    gmm_components: int = 4
    gmm_reg: float = 1e-3  # added to covariance diagonals, relative to the codes' mean variance
    gmm_iters: int = 300
    gmm_restarts: int = 5
    gmm_seed: int = 0

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.latent_dim < 1 or self.text_dim < 1:
            raise MMFPError("mmp: latent_dim and text_dim must be >= 1")
        if self.eta < 0 or self.delta < 0 or self.gmm_reg < 0:
            raise MMFPError("mmp: eta, delta and gmm_reg must be >= 0")
        if not self.mixup_low < self.mixup_high:
            raise MMFPError("mmp: mixup_low must be < mixup_high")
        if self.gmm_components < 1 or self.gmm_iters < 1 or self.gmm_restarts < 1 or self.batch_size < 1:
            raise MMFPError("mmp: gmm_components, gmm_iters, gmm_restarts and batch_size must be >= 1")


class MMP(MotionMethod):
    name = "mmp"
    per_text_streams = True  # its draws go through mmfp.core.noise
    config_cls = MMPConfig

    def __init__(self, config: MMPConfig, spec: TaskSpec) -> None:
        super().__init__(config, spec)
        self.coords = TrajectoryCoordinates(spec.space, spec.T, spec.q_shape)
        D = self.coords.dim
        m, K = config.latent_dim, config.gmm_components
        self.encoder = mlp(D, config.encoder_hidden, m)
        self.h = TextEmbedding(spec.text_dim, config.text_hidden, config.text_dim)
        self.decoder = ConditionalDecoder(m, config.text_dim, config.decoder_hidden, D)
        # GMM prior (K may shrink to the number of demos: unused components get weight 0)
        self.register_buffer("gmm_weights", torch.full((K,), 1.0 / K))
        self.register_buffer("gmm_means", torch.zeros(K, m))
        self.register_buffer("gmm_covs", torch.eye(m).repeat(K, 1, 1))
        self.register_buffer("gmm_fitted", torch.zeros((), dtype=torch.bool))
        self._train_x: torch.Tensor | None = None

    def setup_data(self, data: dict[str, Any]) -> None:
        self.coords.fit(data["x"])
        self._train_x = data["x"]

    # ---- model pieces ------------------------------------------------------------------------
    def encode(self, x: torch.Tensor) -> torch.Tensor:
        """g: (N, T, *Q) -> (N, m)."""
        return self.encoder(self.coords.to_flat(x))

    def decode_with(self, z: torch.Tensor, tau: torch.Tensor) -> torch.Tensor:
        """f(z, tau): (B, m), (B, p) -> (B, T, *Q) in data units."""
        return self.coords.from_flat(self.decoder(z, tau))

    def compute_loss(self, batch: dict[str, Any]) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
        cfg: MMPConfig = self.config
        gen = batch.get("generator")
        x = batch["x"]
        # the demonstrations' coordinates do not depend on the parameters: computed once per data tensor
        data = self.coords.coordinate_data(x) if x.requires_grad else self.coords.cached_data(x)
        z_all = self.encoder(data.flat)  # (N, m)
        demo, text = sample_pairs(batch["pairs"], cfg.batch_size, gen)  # (B,), (B,)
        tau_all = self.h(batch["text_vecs"])  # (n_texts, p)
        latent_norm = (z_all**2).sum(-1).mean()
        n = x.shape[0]
        i = torch.randint(0, n, (cfg.n_mixup,), generator=gen)
        j = torch.randint(0, n, (cfg.n_mixup,), generator=gen)
        a = cfg.mixup_low + (cfg.mixup_high - cfg.mixup_low) * torch.rand(cfg.n_mixup, 1, generator=gen)
        z_mix = a * z_all[i] + (1 - a) * z_all[j]  # (n_mixup, m)
        _, mix_text = sample_pairs(batch["pairs"], cfg.n_mixup, gen)
        # one decoder pass for the pairs and the mix-ups: (B + n_mixup, D), split
        v, v_mix = self.decoder(torch.cat([z_all[demo], z_mix]), tau_all[torch.cat([text, mix_text])]).split(
            [demo.shape[0], cfg.n_mixup])
        recon = self.coords.flat_distance_sq(v, data.index(demo)).mean()
        energy = self.coords.flat_smoothness_energy(v_mix).mean()
        loss = recon + cfg.eta * latent_norm + cfg.delta * energy
        return loss, {"recon": recon.detach(), "latent_norm": latent_norm.detach(), "energy": energy.detach()}

    # ---- the latent prior ----------------------------------------------------------------------
    @torch.no_grad()
    def fit_prior(self, x: torch.Tensor) -> float:
        """Fit the GMM prior to the codes g(x) of demos x (N, T, *Q); returns the mean log-likelihood."""
        cfg: MMPConfig = self.config
        z = self.encode(x)
        gen = torch.Generator().manual_seed(cfg.gmm_seed)
        w, mu, cov, score = fit_gmm(z, cfg.gmm_components, cfg.gmm_iters, cfg.gmm_reg, cfg.gmm_restarts, gen)
        K = w.shape[0]
        self.gmm_weights.zero_()
        self.gmm_weights[:K] = w
        self.gmm_means[:K] = mu
        self.gmm_covs[:K] = cov
        self.gmm_fitted.fill_(True)
        return score

    def on_train_end(self) -> None:
        if self._train_x is not None:
            was = self.training
            self.eval()
            self.fit_prior(self._train_x)
            self.train(was)

    # ---- generation --------------------------------------------------------------------------
    @torch.no_grad()
    def sample(self, texts: Sequence[str], n: int, generator: noise.Noise = None) -> torch.Tensor:
        if not bool(self.gmm_fitted):
            raise MMFPError("mmp: the GMM prior is not fitted; train the model (or call fit_prior(x)) first")
        tau = self.text_vectors(texts, self.h).repeat_interleave(n, dim=0)
        z = sample_gmm(self.gmm_weights, self.gmm_means, self.gmm_covs, len(texts) * n, generator)
        x = self.decode_with(z, tau)
        return x.reshape(len(texts), n, *x.shape[1:])
