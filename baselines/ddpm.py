"""DDPM baseline (Ho et al. 2020), trained directly in the (normalised, flat) trajectory space.

x_0 is a whole trajectory as one vector of D = T * step_dim numbers given by
:class:`mmfp.core.representation.TrajectoryCoordinates` (R^n: per-step mean removed, one scale; SE(3):
exponential coordinates of SO(3) and positions around a per-step reference pose, which is the
"DDPM in local coordinates" of the paper; decoded rotations are valid by construction), with each
per-step coordinate optionally standardised to unit RMS (``standardize``, see
:class:`mmfp.methods.trajectory_space.FlatCoordinates`).

Forward process q(x_t | x_0) = N(sqrt(abar_t) x_0, (1 - abar_t) I), t = 0..K-1 (0-indexed: abar_t =
prod_{k <= t} (1 - beta_k)). A text-conditioned fully connected ELU net eps(x_t, t, c) is trained with
the simple epsilon loss |eps - eps_hat|^2 (mean over coordinates), or, with ``prediction: x0``, predicts
x0 itself with |x0_hat - x0|^2. Sampling is ancestral:
x_{t-1} = mu~_t(x_t, x0_hat) + sigma_t z, with the posterior mean
mu~_t = sqrt(abar_{t-1}) beta_t / (1 - abar_t) x0_hat + sqrt(alpha_t) (1 - abar_{t-1}) / (1 - abar_t) x_t
and sigma_t^2 the posterior variance beta~_t (or beta_t). As in Ho et al.'s sampler, x0_hat may be clamped
to the data range (``clip_x0``, normalised units): without it the plain-MLP denoiser's small eps errors are
amplified by prod 1 / sqrt(alpha_t) along the chain and samples diverge.
"""

from __future__ import annotations

import math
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

SCHEDULES = ("linear", "cosine")
VARIANCES = ("posterior", "beta")


# ---- the maths (plain tensors) ---------------------------------------------------------------
def beta_schedule(kind: str, K: int, beta_start: float = 1e-4, beta_end: float = 0.02, s: float = 0.008) -> torch.Tensor:
    """betas (K,) float64. ``linear``: beta_start..beta_end (Ho et al.); ``cosine``: Nichol & Dhariwal 2021
    abar(t) = cos^2(((t / K + s) / (1 + s)) pi / 2) / same at 0, betas clipped at 0.999."""
    if kind == "linear":
        return torch.linspace(beta_start, beta_end, K, dtype=torch.float64)
    if kind == "cosine":
        t = torch.arange(K + 1, dtype=torch.float64) / K
        f = torch.cos((t + s) / (1 + s) * math.pi / 2) ** 2
        abar = f / f[0]
        return (1 - abar[1:] / abar[:-1]).clamp(max=0.999)
    raise MMFPError(f"unknown beta schedule {kind!r}; choose one of {SCHEDULES}")


def schedule_terms(betas: torch.Tensor) -> dict[str, torch.Tensor]:
    """All per-step coefficients (K,) from betas (K,) (same dtype)."""
    alphas = 1 - betas
    abar = torch.cumprod(alphas, 0)
    abar_prev = torch.cat([abar.new_ones(1), abar[:-1]])
    return {
        "betas": betas,
        "alphas": alphas,
        "abar": abar,
        "abar_prev": abar_prev,
        "posterior_var": betas * (1 - abar_prev) / (1 - abar),
        "coef_x0": abar_prev.sqrt() * betas / (1 - abar),
        "coef_xt": alphas.sqrt() * (1 - abar_prev) / (1 - abar),
    }


def respaced_betas(abar: torch.Tensor, steps: torch.Tensor) -> torch.Tensor:
    """Betas (n,) of the chain that visits only the timesteps ``steps`` (n,) long, increasing, of a schedule with
    cumulative products ``abar`` (K,) (Nichol & Dhariwal 2021, "respacing"): beta'_i = 1 - abar_{s_i} / abar_{s_{i-1}}
    (abar before the first one: 1). Its cumulative products are abar[steps], so q(x_s | x_0) is unchanged at every
    visited step and a net trained on all K steps samples the shorter chain; ``steps = 0..K-1`` gives the betas
    back."""
    a = abar[steps]
    return 1 - a / torch.cat([a.new_ones(1), a[:-1]])


def q_sample(x0: torch.Tensor, t: torch.Tensor, eps: torch.Tensor, abar: torch.Tensor) -> torch.Tensor:
    """x_t = sqrt(abar_t) x_0 + sqrt(1 - abar_t) eps; x0, eps (B, D), t (B,) long."""
    a = abar[t].unsqueeze(-1)
    return a.sqrt() * x0 + (1 - a).sqrt() * eps


def predict_x0(xt: torch.Tensor, t: torch.Tensor, eps: torch.Tensor, abar: torch.Tensor) -> torch.Tensor:
    """x0_hat = (x_t - sqrt(1 - abar_t) eps) / sqrt(abar_t)."""
    a = abar[t].unsqueeze(-1)
    return (xt - (1 - a).sqrt() * eps) / a.sqrt()


def posterior_mean(x0: torch.Tensor, xt: torch.Tensor, t: torch.Tensor, terms: dict[str, torch.Tensor]) -> torch.Tensor:
    """Mean of q(x_{t-1} | x_t, x_0): coef_x0_t x_0 + coef_xt_t x_t."""
    return terms["coef_x0"][t].unsqueeze(-1) * x0 + terms["coef_xt"][t].unsqueeze(-1) * xt


# ---- the method ------------------------------------------------------------------------------
@dataclass
class DDPMConfig(MethodConfig):
    hidden: tuple[int, ...] = (512, 512, 512)  # denoiser MLP (ELU)
    text_hidden: tuple[int, ...] = (128,)
    text_embed_dim: int = 64
    time_freqs: int = 6  # Fourier features of t / K: sin/cos(pi 2^k t / K), k < time_freqs
    diffusion_steps: int = 100  # K
    schedule: str = "linear"
    beta_start: float = 1e-3  # linear schedule only (Ho et al.'s 1e-4..0.02 at K=1000, rescaled to K=100)
    beta_end: float = 0.2
    variance: str = "posterior"  # sigma_t^2 = beta~_t ("posterior") or beta_t ("beta")
    clip_x0: float = 0.0  # > 0: clamp x0_hat to [-clip_x0, clip_x0] while sampling (normalised units)
    # >= 2: sample the respaced chain of that many evenly spaced timesteps (first and last included;
    # :func:`respaced_betas`), every one when diffusion_steps is not more; 0: every diffusion step (Ho et al.)
    sample_steps: int = 0
    sampling_fields: ClassVar[tuple[str, ...]] = ("clip_x0", "sample_steps")
    batch_size: int = 128
    standardize: bool = True  # per-coordinate unit RMS on top of TrajectoryCoordinates (see FlatCoordinates)
    # what the net predicts: "eps" (Ho et al.'s simple loss) or "x0" (the clean trajectory, loss |x0_hat - x0|^2;
    # the same forward process and sampler): with 10-30 demos in D = 400-5000, x0 leaves less noise behind
    prediction: str = "eps"

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.prediction not in ("eps", "x0"):
            raise MMFPError(f"ddpm: prediction must be 'eps' or 'x0', got {self.prediction!r}")
        check_net_sizes("ddpm", self.hidden, self.text_hidden, self.text_embed_dim, self.time_freqs, self.batch_size)
        if self.schedule not in SCHEDULES:
            raise MMFPError(f"ddpm: schedule {self.schedule!r} unknown; choose one of {SCHEDULES}")
        if self.variance not in VARIANCES:
            raise MMFPError(f"ddpm: variance {self.variance!r} unknown; choose one of {VARIANCES}")
        if self.diffusion_steps < 1:
            raise MMFPError("ddpm: diffusion_steps must be >= 1")
        if self.schedule == "linear" and not (0 < self.beta_start <= self.beta_end < 1):
            raise MMFPError("ddpm: need 0 < beta_start <= beta_end < 1")
        if self.clip_x0 < 0:
            raise MMFPError("ddpm: clip_x0 must be >= 0 (0 = off)")
        if self.sample_steps == 1 or self.sample_steps < 0:
            raise MMFPError(f"ddpm: sample_steps must be 0 (every diffusion step) or at least 2, got {self.sample_steps}")


class DDPM(MotionMethod):
    """Text-conditioned DDPM over whole trajectories (flat normalised coordinates)."""

    name = "ddpm"
    per_text_streams = True  # its draws go through mmfp.core.noise
    config_cls = DDPMConfig

    def __init__(self, config: DDPMConfig, spec: TaskSpec) -> None:
        super().__init__(config, spec)
        self.coords = FlatCoordinates(spec.space, spec.T, spec.q_shape)
        D = self.coords.dim
        self.eps_net = TextConditionedField(D, spec.text_dim, config.text_hidden, config.text_embed_dim,
                                            config.hidden, D, config.time_freqs)
        terms = schedule_terms(beta_schedule(config.schedule, config.diffusion_steps, config.beta_start, config.beta_end))
        for k, v in terms.items():
            self.register_buffer(k, v.float(), persistent=False)
        self._cache = FlatDataCache()

    @property
    def terms(self) -> dict[str, torch.Tensor]:
        return {k: getattr(self, k) for k in ("betas", "alphas", "abar", "abar_prev", "posterior_var", "coef_x0", "coef_xt")}

    def setup_data(self, data: dict[str, Any]) -> None:
        self.coords.fit(data["x"], self.config.standardize)
        self._cache = FlatDataCache()

    def _time(self, t: torch.Tensor) -> torch.Tensor:
        return (t.float() + 1) / self.config.diffusion_steps

    def compute_loss(self, batch: dict[str, Any]) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
        cfg: DDPMConfig = self.config
        gen = batch.get("generator")
        flat = self._cache.get(self.coords, batch["x"])
        demo, c = pick_pairs(batch, cfg.batch_size, gen)
        x0 = flat[demo]
        t = torch.randint(0, cfg.diffusion_steps, (cfg.batch_size,), generator=gen)
        eps = torch.randn(x0.shape, generator=gen)
        xt = q_sample(x0, t, eps, self.abar)
        target = x0 if cfg.prediction == "x0" else eps
        loss = ((self.eps_net(xt, c, self._time(t)) - target) ** 2).mean()
        return loss, {f"{cfg.prediction}_mse": loss.detach()}

    def sampling_chain(self) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
        """The timesteps (n,) the sampler visits and the chain's coefficients (n,) indexed by visit: all
        diffusion_steps with the trained schedule's terms, or ``sample_steps`` evenly spaced ones (when fewer) with
        the respaced chain's (:func:`respaced_betas`, computed in float64 like the schedule)."""
        cfg: DDPMConfig = self.config
        K, n = cfg.diffusion_steps, cfg.sample_steps
        if n == 0 or n >= K:
            return torch.arange(K), self.terms
        steps = torch.linspace(0, K - 1, n, dtype=torch.float64).round().long()
        full = schedule_terms(beta_schedule(cfg.schedule, K, cfg.beta_start, cfg.beta_end))
        return steps, {k: v.float() for k, v in schedule_terms(respaced_betas(full["abar"], steps)).items()}

    @torch.no_grad()
    def sample_flat(self, c: torch.Tensor, generator: noise.Noise = None) -> torch.Tensor:
        """c (B, c_dim) text vectors -> x_0 samples (B, D) in normalised flat coordinates."""
        cfg: DDPMConfig = self.config
        timesteps, terms = self.sampling_chain()
        B = c.shape[0]
        x = noise.randn((B, self.coords.dim), generator)
        # the posterior mean and the noise are applied in place on the step's one new tensor (the same operations in
        # the same order as posterior_mean, so the same numbers): one (B, D) tensor per step instead of five
        for k in reversed(range(len(timesteps))):
            t = torch.full((B,), int(timesteps[k]), dtype=torch.long)
            out = self.eps_net(x, c, self._time(t))
            x0 = out if cfg.prediction == "x0" else predict_x0(x, torch.full((B,), k, dtype=torch.long), out,
                                                                terms["abar"])
            if cfg.clip_x0 > 0:
                x0 = x0.clamp(-cfg.clip_x0, cfg.clip_x0)
            mean = torch.mul(x0, terms["coef_x0"][k])  # the net's output may be a view: not written to
            x = mean.add_(x.mul_(terms["coef_xt"][k]))  # coef_x0 x0 + coef_xt x_t; x is this loop's own tensor
            if k > 0:
                var = terms["posterior_var"][k] if cfg.variance == "posterior" else terms["betas"][k]
                x.add_(noise.randn(x.shape, generator).mul_(var.sqrt()))
        return x

    @torch.no_grad()
    def sample(self, texts: Sequence[str], n: int, generator: noise.Noise = None) -> torch.Tensor:
        c = self.text_vectors(texts).repeat_interleave(n, dim=0)
        x = self.coords.from_flat(self.sample_flat(c, generator))
        return x.reshape(len(texts), n, *x.shape[1:])
