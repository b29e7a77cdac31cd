"""Stage 2 of MMFP: a text embedding network h and a latent velocity field v, trained jointly.

Loss over pairs (z_i, c_i) of demo codes and text vectors:
    E_{s, z_0} |v_s(z_s, h(c_i)) - (z_i - z_0)|^2 + gamma * |h(c_i) - h(c~_ik)|^2,
z_s = (1 - s) z_0 + s z_i (:class:`mmfp.methods.paths.CondOTProbPath`), over training paraphrases c~_ik
of c_i (:func:`mmfp.methods.text_conditioning.paraphrase_regulariser`). Pure maths on tensors; the
Lightning method that owns these networks is :class:`mmfp.methods.mmfp.MMFP`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import torch
from torch import nn

from mmfp.errors import MMFPError
from mmfp.core.nets import TimeConditionedMLP
from mmfp.methods.base import MethodConfig
from mmfp.methods.paths import AffineProbPath, CondOTProbPath
from mmfp.methods.solvers import SOLVERS, ODESolver
from mmfp.methods.text_conditioning import TextEmbedding, attribute_contrast, paraphrase_regulariser
from mmfp.methods.text_support import PROJECTION_TARGETS


TEXT_SUPPORT_MODES = ("off", "score", "project")
SUPPORT_ANCHORS = ("text", "tau")
SUPPORT_TARGETS = PROJECTION_TARGETS


@dataclass
class LatentFlowConfig(MethodConfig):
    text_dim: int = 3  # p: size of tau = h(c)
    text_hidden: tuple[int, ...] = (128, 64)
    velocity_hidden: tuple[int, ...] = (256, 256, 256)
    gamma: float = 1.0
    batch_size: int = 256
    paraphrase_batch: int = 128
    paraphrase_condition_prob: float = 0.0  # also condition the flow loss on paraphrases (0 = paper)
    text_norm: str = "none"  # "none" (paper) or "sphere": tau / |tau|
    # beyond the paper (mmfp/methods/text_support.py): "off", "score" (measure how far a text lies outside the
    # training texts' region of tau space) or "project" (also move an outlying tau back inside it before the ODE)
    text_support: str = "off"
    support_quantile: float = 0.99  # the region's radius: this quantile of training paraphrase-to-text distances
    # which training text an out-of-distribution tau is moved to: "text" (the one whose encoder vector is nearest,
    # cosine) or "tau" (the nearest in tau space)
    support_anchor: str = "text"
    # where that tau is moved: "boundary" (the nearest point of the ball of radius r around the anchor) or "anchor"
    # (the anchor itself: the outlying text is treated as that training text)
    support_target: str = "boundary"
    # beyond the paper: weight of a supervised contrast on tau over training texts and paraphrases grouped by the
    # attribute values they name (mmfp.methods.text_conditioning.attribute_contrast; 0 = off), and its margin
    attribute_weight: float = 0.0
    attribute_margin: float = 1.0
    solver: str = "midpoint"
    ode_steps: int = 20
    rtol: float = 1e-5
    atol: float = 1e-5
    sampling_fields: ClassVar[tuple[str, ...]] = ("solver", "ode_steps", "rtol", "atol", "support_anchor",
                                                  "support_target")

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.solver not in SOLVERS:
            raise MMFPError(f"latent flow solver {self.solver!r} unknown; choose one of {SOLVERS}")
        if self.text_norm not in ("none", "sphere"):
            raise MMFPError("text_norm must be 'none' or 'sphere'")
        if self.text_support is False:  # YAML 1.1 reads an unquoted off as false
            self.text_support = "off"
        if self.text_support not in TEXT_SUPPORT_MODES:
            raise MMFPError(f"text_support {self.text_support!r} unknown; choose one of {', '.join(TEXT_SUPPORT_MODES)}")
        if self.support_anchor not in SUPPORT_ANCHORS:
            raise MMFPError(f"support_anchor {self.support_anchor!r} unknown; choose one of {', '.join(SUPPORT_ANCHORS)}")
        if self.support_target not in SUPPORT_TARGETS:
            raise MMFPError(f"support_target {self.support_target!r} unknown; choose one of {', '.join(SUPPORT_TARGETS)}")
        if not 0.0 < self.support_quantile <= 1.0:
            raise MMFPError(f"support_quantile must be in (0, 1], got {self.support_quantile}")
        if self.attribute_weight < 0 or self.attribute_margin <= 0:
            raise MMFPError("attribute_weight must be >= 0 and attribute_margin > 0")
        if self.gamma < 0 or self.text_dim < 1 or self.ode_steps < 1:
            raise MMFPError("gamma must be >= 0, text_dim and ode_steps >= 1")


class LatentFlow(nn.Module):
    """h and v_s(z, tau) with the flow matching loss on ``path`` and ODE sampling, on normalised latents.

    The path is MMFP's straight path by default; the latent diffusion baselines pass a Gaussian one
    (:mod:`baselines.latent_diffusion`). ``sample`` takes z0 ~ N(0, I) and starts the ODE at sigma_0 z0.
    """

    def __init__(self, latent_dim: int, text_in_dim: int, cfg: LatentFlowConfig,
                 path: AffineProbPath | None = None) -> None:
        super().__init__()
        self.cfg = cfg
        self.latent_dim = latent_dim
        self.path = path if path is not None else CondOTProbPath()
        self.h = TextEmbedding(text_in_dim, cfg.text_hidden, cfg.text_dim, cfg.text_norm)
        self.v = TimeConditionedMLP(latent_dim, cfg.text_dim, cfg.velocity_hidden, latent_dim)

    def loss(
        self,
        z: torch.Tensor,
        c: torch.Tensor,
        c_anchor: torch.Tensor,
        c_para: torch.Tensor,
        generator: torch.Generator | None = None,
        c_groups: tuple[torch.Tensor, torch.Tensor] | None = None,
    ) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
        """z (B, m) target codes, c (B, c_dim) their texts; c_anchor, c_para (K, c_dim) text/paraphrase pairs;
        c_groups: sentences (S, c_dim) and the index of the attribute set each names (S,), for the attribute term."""
        z0 = torch.randn(z.shape, generator=generator)
        s = self.path.sample_times(z.shape[0], generator)
        sample = self.path.sample(z0, z, s)
        fm = ((self.v(sample.x_s, self.h(c), s) - sample.dx_s) ** 2).sum(-1).mean()
        reg = paraphrase_regulariser(self.h, c_anchor, c_para) if self.cfg.gamma > 0 else torch.zeros(())
        loss, logs = fm + self.cfg.gamma * reg, {"flow_matching": fm.detach(), "text_reg": reg.detach()}
        if self.cfg.attribute_weight > 0 and c_groups is not None:
            attr = attribute_contrast(self.h(c_groups[0]), c_groups[1], self.cfg.attribute_margin)
            loss = loss + self.cfg.attribute_weight * attr
            logs["attribute_contrast"] = attr.detach()
        return loss, logs

    @torch.no_grad()
    def sample(self, tau: torch.Tensor, z0: torch.Tensor, return_path: bool = False) -> torch.Tensor:
        """tau (B, p), z0 (B, m) ~ N(0, I) -> z1 (B, m) (or the path (steps + 1, B, m))."""
        solver = ODESolver(lambda z, s: self.v(z, tau, s))
        return solver.sample(self.path.sigma0 * z0, method=self.cfg.solver, steps=self.cfg.ode_steps,
                             return_path=return_path, rtol=self.cfg.rtol, atol=self.cfg.atol)
