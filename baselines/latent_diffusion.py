"""MMP + latent diffusion: MMFP's frozen motion manifold with the latent model trained on Gaussian
diffusion probability paths instead of the straight (OT) path.

Flow matching with Gaussian conditional paths (Lipman et al. 2022, Sec. 4.1), s from noise (s = 0) to
data (s = 1), on normalised latents z1 (z_mean/z_std buffers as in MMFP):
    p_s(z | z1) = N(mu_s(z1), sigma_s^2 I),  mu_s = a_s z1,
    psi_s(x0) = sigma_s x0 + mu_s (x0 ~ N(0, I)),
    u_s(z | z1) = (sigma_s' / sigma_s) (z - mu_s) + mu_s'   (= d/ds psi_s(x0) at z = psi_s(x0)),
i.e. :class:`mmfp.methods.paths.AffineProbPath` with alpha_s = a_s. Paths (``s`` is clamped to
[0, 1 - time_eps] and sigma to >= sigma_min; training times s ~ U[0, 1 - time_eps)):
- VE:   a_s = 1,                  sigma_s = 3 (1 - s)                (variance exploding, sigma_0 = 3);
- VP-1: a_s = exp(-5 (1 - s)^2),   sigma_s = sqrt(1 - a_s^2)         (a_0 = e^-5: sigma_0 ~ 1);
- VP-2: a_s = exp(-0.5 (1 - s)^2), sigma_s = sqrt(1 - a_s^2)         (a_0 = e^-0.5 = 0.61).
Sampling integrates dz/ds = v_s(z, tau) from z0 ~ N(0, sigma_0^2 I), as the authors did. For VE and
VP-1 this matches the path's s = 0 marginal (approximately: N(z1, 9 I) ~ N(0, 9 I), N(e^-5 z1, ~I));
for VP-2 it does NOT: the path's marginal at s = 0 is N(0.61 z1, 0.63 I), which still carries the data,
so the ODE starts from a distribution the field was never trained to transport — the reason VP-2
behaves differently (better spread at level 1, worse precision at level 2 in the paper).

Everything else is MMFP's latent stage (:class:`mmfp.methods.latent_flow.LatentFlow`, given the path): text
embedding h, velocity network v, the paraphrase term gamma, solver and step budget. The path kind is fixed
by the registered class (mmp_diffusion_ve, mmp_diffusion_vp1, mmp_diffusion_vp2), which share the params
section ``methods.mmp_diffusion``.
"""

from __future__ import annotations

from dataclasses import dataclass

from mmfp.errors import MMFPError
from mmfp.methods.base import TaskSpec
from mmfp.methods.latent_flow import LatentFlow, LatentFlowConfig
from mmfp.methods.manifold import MotionManifold
from mmfp.methods.mmfp import MMFP
from mmfp.methods.paths import AffineProbPath, GaussianScheduler, VEScheduler, VPScheduler

PATHS: dict[str, tuple[type[GaussianScheduler], dict[str, float]]] = {
    "ve": (VEScheduler, {"sigma_max": 3.0}),
    "vp1": (VPScheduler, {"k": 5.0}),
    "vp2": (VPScheduler, {"k": 0.5}),
}


def make_path(name: str, sigma_min: float = 1e-4, time_eps: float = 1e-3) -> AffineProbPath:
    if name not in PATHS:
        raise MMFPError(f"unknown diffusion path {name!r}; choose one of {sorted(PATHS)}")
    scheduler, kwargs = PATHS[name]
    return AffineProbPath(scheduler(**kwargs, sigma_min=sigma_min, time_eps=time_eps))


@dataclass
class LatentDiffusionConfig(LatentFlowConfig):
    sigma_min: float = 1e-4  # floor of sigma_s near s = 1
    time_eps: float = 1e-3  # training times s ~ U[0, 1 - time_eps]

    def __post_init__(self) -> None:
        super().__post_init__()
        if not (0 <= self.time_eps < 1 and self.sigma_min > 0):
            raise MMFPError("mmp_diffusion: time_eps must be in [0, 1) and sigma_min > 0")


class LatentDiffusion(MMFP):
    """MMFP with the latent flow on a diffusion path (``path_name`` set by subclasses)."""

    name = ""
    params_section = "mmp_diffusion"
    config_cls = LatentDiffusionConfig
    path_name: str = ""

    def __init__(self, config: LatentDiffusionConfig, spec: TaskSpec, manifold: MotionManifold) -> None:
        super().__init__(config, spec, manifold)
        # replaces MMFP's straight-path flow; its fresh weights are drawn after that flow's, as in the
        # published runs (building the flow once would draw different initial weights)
        path = make_path(self.path_name, config.sigma_min, config.time_eps)
        self.flow = LatentFlow(manifold.config.latent_dim, spec.text_dim, config, path)


class LatentDiffusionVE(LatentDiffusion):
    name = "mmp_diffusion_ve"
    path_name = "ve"


class LatentDiffusionVP1(LatentDiffusion):
    name = "mmp_diffusion_vp1"
    path_name = "vp1"


class LatentDiffusionVP2(LatentDiffusion):
    name = "mmp_diffusion_vp2"
    path_name = "vp2"
