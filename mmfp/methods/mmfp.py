"""MMFP: a frozen motion manifold (g, f) plus a text-conditioned latent flow (h, v).

Registered as ``mmfp`` and ``mmfp_noreg`` (the same with gamma = 0).
"""

from __future__ import annotations

from dataclasses import asdict
from typing import Any, Sequence

import torch

from mmfp.core import noise
from mmfp.methods.base import MotionMethod, TaskSpec
from mmfp.methods.latent_flow import LatentFlow, LatentFlowConfig
from mmfp.methods.manifold import ManifoldConfig, MotionManifold
from mmfp.methods.text_support import TextSupport


class MMFP(MotionMethod):
    """Motion Manifold Flow Primitive. ``sample`` encodes each text once, integrates the latent ODE
    from N(0, I), un-normalises the latents and decodes them with f."""

    name = "mmfp"
    per_text_streams = True  # its draws go through mmfp.core.noise
    config_cls = LatentFlowConfig
    needs_manifold = True

    def __init__(self, config: LatentFlowConfig, spec: TaskSpec, manifold: MotionManifold) -> None:
        super().__init__(config, spec)
        self.manifold = manifold
        self.manifold.requires_grad_(False)
        m = manifold.config.latent_dim
        self.flow = LatentFlow(m, spec.text_dim, config)
        self.support = TextSupport(config.text_dim)
        self.register_buffer("z_mean", torch.zeros(m))
        self.register_buffer("z_std", torch.ones(m))

    @classmethod
    def adjust_config(cls, config: LatentFlowConfig) -> LatentFlowConfig:
        return config

    # ---- data --------------------------------------------------------------------------------
    def setup_data(self, data: dict[str, Any]) -> None:
        """data: x (N, T, *Q) demos; pairs (P, 2) [demo, text index]; text_vecs (K, c);
        para_vecs (Kp, c) and para_owner (Kp,) text index of each paraphrase."""
        with torch.no_grad():
            z = self.manifold.encode(data["x"])
            self.z_mean.copy_(z.mean(0))
            self.z_std.copy_(z.std(0).clamp_min(1e-4))
        self._codes_cache = None

    def train(self, mode: bool = True):
        super().train(mode)
        self.manifold.eval()  # frozen stage 1
        self._codes_cache = None  # recomputed after any change of mode (weights may have been loaded)
        return self

    def normalised_codes(self, x: torch.Tensor) -> torch.Tensor:
        """(N, T, *Q) -> (N, m) normalised codes of the frozen manifold. The training batch is the same tensor at
        every step, so its codes are computed once and reused (the manifold and z_mean / z_std are fixed after
        ``setup_data``); another tensor, or one changed in place, is encoded afresh."""
        cached = getattr(self, "_codes_cache", None)
        if cached is not None and cached[0] is x and cached[1] == x._version:
            return cached[2]
        with torch.no_grad():
            codes = (self.manifold.encode(x) - self.z_mean) / self.z_std
        self._codes_cache = (x, x._version, codes)  # holds x, so ``is`` cannot match a new tensor at its address
        return codes

    def compute_loss(self, batch: dict[str, Any]) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
        cfg: LatentFlowConfig = self.config
        gen = batch.get("generator")
        z_all = self.normalised_codes(batch["x"])
        pairs = batch["pairs"]
        pick = torch.randint(0, pairs.shape[0], (cfg.batch_size,), generator=gen)
        demo, text = pairs[pick, 0], pairs[pick, 1]
        c = batch["text_vecs"][text]
        owner, para = batch["para_owner"], batch["para_vecs"]
        if cfg.paraphrase_condition_prob > 0 and para.shape[0] > 0:
            # optionally swap the conditioning text for one of its training paraphrases
            swap = torch.rand(cfg.batch_size, generator=gen) < cfg.paraphrase_condition_prob
            counts = batch["para_count"][text]
            offs = batch["para_offset"][text]
            k = (torch.rand(cfg.batch_size, generator=gen) * counts).long().clamp_max(counts - 1)
            c = torch.where(swap[:, None] & (counts[:, None] > 0), para[(offs + k).clamp_max(para.shape[0] - 1)], c)
        kp = torch.randint(0, max(para.shape[0], 1), (cfg.paraphrase_batch,), generator=gen)
        c_anchor = batch["text_vecs"][owner[kp]] if para.shape[0] else para[:0]
        c_para = para[kp] if para.shape[0] else para[:0]
        groups = None
        if cfg.attribute_weight > 0 and "text_group" in batch:
            # texts and paraphrases alike, labelled by the attribute set of their text
            sentences = torch.cat([batch["text_vecs"], para])
            labels = torch.cat([batch["text_group"], batch["text_group"][owner]])
            pick_s = torch.randint(0, sentences.shape[0], (cfg.paraphrase_batch,), generator=gen)
            groups = (sentences[pick_s], labels[pick_s])
        return self.flow.loss(z_all[demo], c, c_anchor, c_para, generator=gen, c_groups=groups)

    @torch.no_grad()
    def after_fit(self, data: dict[str, Any]) -> None:
        """Calibrate the text support on the training texts and their training paraphrases (what the flow saw)."""
        if self.config.text_support == "off":
            return
        self.support.fit(self.flow.h(data["text_vecs"]), self.flow.h(data["para_vecs"]), data["para_owner"],
                         self.config.support_quantile, c_texts=data["text_vecs"])

    # ---- generation --------------------------------------------------------------------------
    def condition(self, tau: torch.Tensor, c: torch.Tensor | None = None) -> torch.Tensor:
        """The flow's condition for raw taus (B, p) of texts with encoder vectors c (B, c_dim): projected into the
        text support under ``text_support: project`` (an outlying tau onto the anchor of the training text whose
        encoder vector is nearest, under ``support_anchor: text`` and when c is given; onto the ball's boundary or
        the anchor itself, per ``support_target``), else tau itself."""
        if self.config.text_support != "project":
            return tau
        return self.support.project(tau, c if self.config.support_anchor == "text" else None,
                                    target=self.config.support_target)

    def text_embedding(self, texts: Sequence[str]) -> torch.Tensor:
        """The flow's condition for each text, (len(texts), p): tau = h(c) (each distinct text encoded once), kept
        inside the text support under ``text_support: project``."""
        with torch.no_grad():
            tau = self.text_vectors(texts, self.flow.h)
            if self.config.text_support != "project":
                return tau
            outside = self.support.fitted and bool((self.support.score(tau) > 1.0).any())
            c = self.text_vectors(texts) if outside and self.config.support_anchor == "text" else None
            return self.condition(tau, c)

    def text_ood_score(self, texts: Sequence[str]) -> torch.Tensor | None:
        if self.config.text_support == "off" or not self.support.fitted:
            return None
        with torch.no_grad():
            return self.support.score(self.text_vectors(texts, self.flow.h))

    def ood_score_of_vectors(self, c: torch.Tensor) -> torch.Tensor | None:
        """:meth:`text_ood_score` of Sentence-BERT vectors c (B, c_dim) already computed."""
        if self.config.text_support == "off" or not self.support.fitted:
            return None
        with torch.no_grad():
            return self.support.score(self.flow.h(c))

    @torch.no_grad()
    def sample_latent(self, texts: Sequence[str], n: int, generator: noise.Noise = None,
                      return_path: bool = False) -> torch.Tensor:
        """Un-normalised latent samples (len(texts), n, m) (or paths (steps + 1, len(texts), n, m))."""
        tau = self.text_embedding(texts)
        m = self.z_mean.shape[0]
        z0 = noise.randn((len(texts) * n, m), generator)
        tau_rep = tau.repeat_interleave(n, dim=0)
        z = self.flow.sample(tau_rep, z0, return_path=return_path)
        z = z * self.z_std + self.z_mean
        return z.reshape(*z.shape[:-2], len(texts), n, m)

    @torch.no_grad()
    def sample(self, texts: Sequence[str], n: int, generator: noise.Noise = None) -> torch.Tensor:
        z = self.sample_latent(texts, n, generator)
        x = self.manifold.decode(z.reshape(-1, z.shape[-1]))
        return x.reshape(len(texts), n, *x.shape[1:])

    def encode(self, x: torch.Tensor) -> torch.Tensor:
        return self.manifold.encode(x)

    def decode(self, z: torch.Tensor) -> torch.Tensor:
        return self.manifold.decode(z)

    # ---- checkpoints -------------------------------------------------------------------------
    def extra_state(self) -> dict[str, Any]:
        return {"manifold_config": asdict(self.manifold.config)}

    @classmethod
    def from_checkpoint_parts(cls, config: LatentFlowConfig, spec: TaskSpec, blob: dict[str, Any]) -> "MMFP":
        raw = {k: tuple(v) if isinstance(v, list) else v for k, v in blob["extra"]["manifold_config"].items()}
        manifold = MotionManifold(ManifoldConfig(**raw), spec)
        return cls(config, spec, manifold)


class MMFPNoReg(MMFP):
    """MMFP without the paraphrase robustness term (gamma = 0); it sees no paraphrases at all, so the
    paraphrase conditioning of the flow loss, the attribute contrast and the text support (all three use
    paraphrases) are off too."""

    name = "mmfp_noreg"
    params_section = "mmfp"

    def __init__(self, config: LatentFlowConfig, spec: TaskSpec, manifold: MotionManifold) -> None:
        from dataclasses import replace

        super().__init__(replace(config, gamma=0.0, paraphrase_condition_prob=0.0, text_support="off",
                                 attribute_weight=0.0), spec, manifold)
