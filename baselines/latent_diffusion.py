"""MMP + latent diffusion: MMFP's frozen motion manifold with the latent model trained on Gaussian
diffusion probability paths instead of the straight (OT) path.

Flow matching with Gaussian conditional paths (Lipman et al. 2022, Sec. 4.1), s from noise (s = 0) to
data (s = 1), on normalised latents z1 (z_mean/z_std buffers as in MMFP):
    p_s(z | z1) = N(mu_s(z1), sigma_s^2 I),  mu_s = a_s z1,
    psi_s(x0) = sigma_s x0 + mu_s (x0 ~ N(0, I)),
    u_s(z | z1) = (sigma_s' / sigma_s) (z - mu_s) + mu_s'   (= d/ds psi_s(x0) at z = psi_s(x0)).
Paths (``s`` is clamped to [0, 1 - time_eps] and sigma to >= sigma_min):
- VE:   a_s = 1,                  sigma_s = 3 (1 - s)                (variance exploding, sigma_0 = 3);
- VP-1: a_s = exp(-5 (1 - s)^2),   sigma_s = sqrt(1 - a_s^2)         (a_0 = e^-5: sigma_0 ~ 1);
- VP-2: a_s = exp(-0.5 (1 - s)^2), sigma_s = sqrt(1 - a_s^2)         (a_0 = e^-0.5 = 0.61).
Sampling integrates dz/ds = v_s(z, tau) from z0 ~ N(0, sigma_0^2 I), as the authors did. For VE and
VP-1 this matches the path's s = 0 marginal (approximately: N(z1, 9 I) ~ N(0, 9 I), N(e^-5 z1, ~I));
for VP-2 it does NOT: the path's marginal at s = 0 is N(0.61 z1, 0.63 I), which still carries the data,
so the ODE starts from a distribution the field was never trained to transport — the reason VP-2
behaves differently (better spread at level 1, worse precision at level 2 in the paper).

Everything else is MMFP's latent stage: text embedding h (mmfp.methods.latent_flow.TextEmbedding), velocity
network v (mmfp.core.nets.TimeConditionedMLP), the paraphrase term gamma, solver and step budget. The path
kind is fixed by the registered class (mmp_diffusion_ve, mmp_diffusion_vp1, mmp_diffusion_vp2), which
share the params section ``methods.mmp_diffusion``.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch

from mmfp.errors import MMFPError
from mmfp.methods.solvers import integrate
from mmfp.methods.base import TaskSpec, register
from mmfp.methods.latent_flow import LatentFlow, LatentFlowConfig
from mmfp.methods.manifold import MotionManifold
from mmfp.methods.mmfp import MMFP


# ---- the paths: pure functions of s ------------------------------------------------------------
@dataclass(frozen=True)
class GaussianPath:
    """mu_s = a_s z1 and sigma_s with their s-derivatives, for ``kind`` "ve" or "vp".

    ve: a = 1, sigma = sigma_max (1 - s); vp: a = exp(-k (1 - s)^2), sigma = sqrt(1 - a^2).
    """

    kind: str
    sigma_max: float = 3.0  # ve
    k: float = 5.0  # vp: alpha_{1-s} = exp(-k (1 - s)^2)
    sigma_min: float = 1e-4
    time_eps: float = 1e-3

    def __post_init__(self) -> None:
        if self.kind not in ("ve", "vp"):
            raise MMFPError(f"unknown Gaussian path {self.kind!r}; choose 've' or 'vp'")
        if not (0 <= self.time_eps < 1 and self.sigma_min > 0):
            raise MMFPError("time_eps must be in [0, 1) and sigma_min > 0")

    def clamp(self, s: torch.Tensor) -> torch.Tensor:
        return s.clamp(0.0, 1.0 - self.time_eps)

    def coefficients(self, s: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
        """(a_s, sigma_s, a_s', sigma_s'), each shaped like s (derivatives w.r.t. s)."""
        s = torch.as_tensor(s)
        s = self.clamp(s if s.is_floating_point() else s.to(torch.get_default_dtype()))
        if self.kind == "ve":
            raw = self.sigma_max * (1 - s)
            sigma = raw.clamp_min(self.sigma_min)
            dsigma = torch.where(raw > self.sigma_min, torch.full_like(s, -self.sigma_max), torch.zeros_like(s))
            return torch.ones_like(s), sigma, torch.zeros_like(s), dsigma
        a = torch.exp(-self.k * (1 - s) ** 2)
        da = 2 * self.k * (1 - s) * a
        sigma = torch.sqrt((1 - a**2).clamp_min(self.sigma_min**2))
        dsigma = -a * da / sigma
        return a, sigma, da, dsigma

    def _bc(self, s: torch.Tensor, like: torch.Tensor):
        return [c.reshape(-1, *([1] * (like.dim() - 1))) if c.dim() else c for c in self.coefficients(s)]

    def mean(self, z1: torch.Tensor, s: torch.Tensor) -> torch.Tensor:
        """mu_s(z1): z1 (B, m), s (B,) or scalar -> (B, m)."""
        a, _, _, _ = self._bc(s, z1)
        return a * z1

    def sigma(self, s: torch.Tensor) -> torch.Tensor:
        return self.coefficients(s)[1]

    def conditional_flow(self, x0: torch.Tensor, z1: torch.Tensor, s: torch.Tensor) -> torch.Tensor:
        """psi_s(x0) = sigma_s x0 + mu_s(z1)."""
        a, sigma, _, _ = self._bc(s, z1)
        return sigma * x0 + a * z1

    def target_velocity(self, z: torch.Tensor, z1: torch.Tensor, s: torch.Tensor) -> torch.Tensor:
        """u_s(z | z1) = (sigma_s' / sigma_s) (z - mu_s) + mu_s'."""
        a, sigma, da, dsigma = self._bc(s, z1)
        return dsigma / sigma * (z - a * z1) + da * z1

    @property
    def sigma0(self) -> float:
        """sigma at s = 0: the std of the ODE's initial distribution N(0, sigma_0^2 I)."""
        return float(self.coefficients(torch.zeros(()))[1])

    def sample_start(self, shape, generator: torch.Generator | None = None) -> torch.Tensor:
        """z0 ~ N(0, sigma_0^2 I) (shape (B, m))."""
        return self.sigma0 * torch.randn(shape, generator=generator)


PATHS = {
    "ve": dict(kind="ve", sigma_max=3.0),
    "vp1": dict(kind="vp", k=5.0),
    "vp2": dict(kind="vp", k=0.5),
}


def make_path(name: str, sigma_min: float = 1e-4, time_eps: float = 1e-3) -> GaussianPath:
    if name not in PATHS:
        raise MMFPError(f"unknown diffusion path {name!r}; choose one of {sorted(PATHS)}")
    return GaussianPath(**PATHS[name], sigma_min=sigma_min, time_eps=time_eps)


# ---- the latent model --------------------------------------------------------------------------
@dataclass
class LatentDiffusionConfig(LatentFlowConfig):
    sigma_min: float = 1e-4  # floor of sigma_s near s = 1
    time_eps: float = 1e-3  # training times s ~ U[0, 1 - time_eps]

    def __post_init__(self) -> None:
        super().__post_init__()
        if not (0 <= self.time_eps < 1 and self.sigma_min > 0):
            raise MMFPError("mmp_diffusion: time_eps must be in [0, 1) and sigma_min > 0")


class DiffusionLatentFlow(LatentFlow):
    """MMFP's h and v, trained with flow matching on a Gaussian diffusion path.

    ``sample(tau, z0)`` takes z0 ~ N(0, I) (as MMFP draws it) and starts the ODE at sigma_0 * z0.
    """

    def __init__(self, latent_dim: int, text_in_dim: int, cfg: LatentDiffusionConfig, path: GaussianPath) -> None:
        super().__init__(latent_dim, text_in_dim, cfg)
        self.path = path

    def loss(self, z, c, c_anchor, c_para, generator=None):
        x0 = torch.randn(z.shape, generator=generator)
        s = torch.rand(z.shape[0], generator=generator) * (1 - self.path.time_eps)
        z_s = self.path.conditional_flow(x0, z, s)
        target = self.path.target_velocity(z_s, z, s)
        fm = ((self.v(z_s, self.h(c), s) - target) ** 2).sum(-1).mean()
        if self.cfg.gamma > 0 and c_para.shape[0] > 0:
            reg = ((self.h(c_anchor) - self.h(c_para)) ** 2).sum(-1).mean()
        else:
            reg = torch.zeros(())
        return fm + self.cfg.gamma * reg, {"flow_matching": fm.detach(), "text_reg": reg.detach()}

    @torch.no_grad()
    def sample(self, tau: torch.Tensor, z0: torch.Tensor, return_path: bool = False) -> torch.Tensor:
        return integrate(lambda z, s: self.v(z, tau, s), self.path.sigma0 * z0, method=self.cfg.solver,
                         steps=self.cfg.ode_steps, rtol=self.cfg.rtol, atol=self.cfg.atol, return_path=return_path)


class LatentDiffusion(MMFP):
    """MMFP with the latent flow replaced by a latent diffusion path (``path_name`` set by subclasses)."""

    name = ""
    params_section = "mmp_diffusion"
    config_cls = LatentDiffusionConfig
    tasks = ("toy2d", "pouring", "waving")
    path_name: str = ""

    def __init__(self, config: LatentDiffusionConfig, spec: TaskSpec, manifold: MotionManifold) -> None:
        super().__init__(config, spec, manifold)
        path = make_path(self.path_name, config.sigma_min, config.time_eps)
        self.flow = DiffusionLatentFlow(manifold.config.latent_dim, spec.text_dim, config, path)


@register
class LatentDiffusionVE(LatentDiffusion):
    name = "mmp_diffusion_ve"
    path_name = "ve"


@register
class LatentDiffusionVP1(LatentDiffusion):
    name = "mmp_diffusion_vp1"
    path_name = "vp1"


@register
class LatentDiffusionVP2(LatentDiffusion):
    name = "mmp_diffusion_vp2"
    path_name = "vp2"
