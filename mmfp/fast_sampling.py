"""Inference path for a trained MMFP (or MMFP w/o reg): the same samples as ``MMFP.sample``, in fewer ops.

Why a separate path: ``MMFP.sample`` is written for clarity and is what training, evaluation and the tables
use. Drawing 100 trajectories for one new sentence is dominated by fixed per-op costs, so this module
(1) runs the Sentence-BERT modules directly on the tokenised text (``SentenceTransformer.encode`` adds
batching, sorting and conversions around the same forward pass), (2) folds the text- and time-dependent
part of the velocity net's first layer into one bias per ODE stage, precomputed once per text (the solver's
stage times are fixed), and (3) decodes SE(3) poses with a closed-form Rodrigues formula applied elementwise
instead of stacked 3 x 3 matrix products. ``tests/test_fast_sampling.py`` checks it against ``MMFP.sample``
(same generator seed, same numbers to float tolerance).
"""

from __future__ import annotations

from typing import Sequence

import torch
from torch import nn
from torch.nn import functional as F

from mmfp.flow import integrate
from mmfp.text import check_text

FIXED_STEP_SOLVERS = ("euler", "midpoint", "rk4")


def _linear_layers(net: nn.Sequential) -> list[nn.Linear]:
    layers = [m for m in net if isinstance(m, nn.Linear)]
    acts = [m for m in net if not isinstance(m, nn.Linear)]
    if not all(isinstance(a, nn.ELU) and a.alpha == 1.0 for a in acts) or len(acts) != len(layers) - 1:
        raise TypeError("fast sampling expects Linear-ELU-...-Linear networks (mmfp.nets.mlp)")
    return layers


def _mlp_tail(x: torch.Tensor, layers: list[nn.Linear]) -> torch.Tensor:
    """ELU then the remaining Linear layers (x is the first layer's pre-activation)."""
    for layer in layers:
        x = torch.addmm(layer.bias, F.elu(x), layer.weight.t())
    return x


def so3_exp_elementwise(w: torch.Tensor) -> torch.Tensor:
    """Rodrigues (..., 3) -> (..., 3, 3) as R = (1 - b theta^2) I + a [w]x + b w w^T, elementwise."""
    theta2 = (w * w).sum(-1)
    theta = torch.sqrt(theta2 + 1e-20)
    small = theta2 < 1e-8
    a = torch.where(small, 1 - theta2 / 6, torch.sin(theta) / theta)
    b = torch.where(small, 0.5 - theta2 / 24, (1 - torch.cos(theta)) / (theta2 + 1e-20))
    wx, wy, wz = w.unbind(-1)
    c = 1 - b * theta2
    bxy, bxz, byz = b * wx * wy, b * wx * wz, b * wy * wz
    rows = (
        (c + b * wx * wx, bxy - a * wz, bxz + a * wy),
        (bxy + a * wz, c + b * wy * wy, byz - a * wx),
        (bxz - a * wy, byz + a * wx, c + b * wz * wz),
    )
    return torch.stack([torch.stack(r, -1) for r in rows], -2)


class FastSampler:
    """``sample(texts, n, generator)`` -> (len(texts), n, T, *Q) for a trained MMFP, as ``MMFP.sample`` does.

    ``benchmarks/sample_speed.py`` times its three parts: :meth:`text_vector`, :meth:`latent`, :meth:`decode`.
    """

    def __init__(self, model) -> None:
        cfg = model.flow.cfg
        self.model = model
        self.solver = cfg.solver
        self.steps = int(cfg.ode_steps)
        self.m = int(model.z_mean.shape[0])
        v = model.flow.v
        self._v_layers = _linear_layers(v.net)
        first = self._v_layers[0]
        p = int(cfg.text_dim)
        self._w_z = first.weight[:, : self.m].t().contiguous()  # (m, H)
        self._w_tau = first.weight[:, self.m : self.m + p]  # (H, p)
        self._w_time = first.weight[:, self.m + p :]  # (H, 1 + 2F)
        self._freqs = v.freqs
        self._dec_layers = _linear_layers(model.manifold.decoder)
        self.coords = model.manifold.coords
        if self.coords.space == "SE3":
            w = self.coords._weights()
            self._inv_w = (self.coords.scale / w).reshape(1, 1, 6)
        self._st = None

    # ---- text -------------------------------------------------------------------------------
    def text_vector(self, text: str) -> torch.Tensor:
        """Sentence-BERT vector (dim,) of one text: the encoder's cache if it has it, else one forward pass."""
        encoder = self.model._text_encoder
        text = check_text(text)
        cached = encoder._memory.get(text)
        if cached is not None:
            return torch.from_numpy(cached)
        if self._st is None:
            self._st = encoder.model
        st = self._st
        with torch.inference_mode():
            features = st.preprocess([text]) if hasattr(st, "preprocess") else st.tokenize([text])
            vec = st(dict(features))["sentence_embedding"][0]
        return vec.clone()

    # ---- latent ODE --------------------------------------------------------------------------
    def _biases(self, tau: torch.Tensor) -> torch.Tensor:
        """First-layer bias b + W_tau tau + W_time [s, sin(f s), cos(f s)] on the half-step grid
        s_j = j h / 2, j = 0..2 steps (every stage time of euler, midpoint and rk4): (2 steps + 1, H)."""
        first = self._v_layers[0]
        s = torch.linspace(0.0, 1.0, 2 * self.steps + 1, dtype=tau.dtype).reshape(-1, 1)
        ang = s * self._freqs
        feats = torch.cat([s, torch.sin(ang), torch.cos(ang)], dim=-1)  # (S, 1 + 2F)
        return first.bias + self._w_tau @ tau + feats @ self._w_time.t()

    def latent(self, tau: torch.Tensor, z0: torch.Tensor) -> torch.Tensor:
        """tau (p,), noise z0 (n, m) ~ N(0, I) -> un-normalised latent samples (n, m), integrated as the model does."""
        with torch.inference_mode():
            if self.solver not in FIXED_STEP_SOLVERS:  # adaptive: the model's own integrator
                z = self.model.flow.sample(tau.expand(z0.shape[0], -1), z0)
            else:
                bias, tail, w_z, grid = self._biases(tau), self._v_layers[1:], self._w_z, 2 * self.steps

                def v(x: torch.Tensor, s: torch.Tensor) -> torch.Tensor:
                    return _mlp_tail(torch.addmm(bias[round(float(s) * grid)], x, w_z), tail)

                z = integrate(v, z0, method=self.solver, steps=self.steps)
            return z * self.model.z_std + self.model.z_mean

    # ---- decoding ----------------------------------------------------------------------------
    def decode(self, z: torch.Tensor) -> torch.Tensor:
        """z (N, m) -> trajectories (N, T, *Q) in data units."""
        with torch.inference_mode():
            layers = self._dec_layers
            flat = _mlp_tail(torch.addmm(layers[0].bias, z, layers[0].weight.t()), layers[1:])
            coords = self.coords
            if coords.space != "SE3":
                return flat.reshape(z.shape[0], coords.T, coords.step_dim) * coords.scale + coords.mean
            local = flat.reshape(z.shape[0], coords.T, 6) * self._inv_w
            R = torch.einsum("tij,ntjk->ntik", coords.ref_rot, so3_exp_elementwise(local[..., :3]))  # 4x matmul's speed here
            out = torch.zeros(z.shape[0], coords.T, 4, 4, dtype=z.dtype)
            out[..., :3, :3] = R
            out[..., :3, 3] = local[..., 3:] + coords.ref_pos
            out[..., 3, 3] = 1.0
            return out

    # ---- all of it ---------------------------------------------------------------------------
    def sample(self, texts: Sequence[str], n: int, generator: torch.Generator | None = None) -> torch.Tensor:
        """(len(texts), n, T, *Q); consumes the generator as ``MMFP.sample`` does (all noise, then decoding)."""
        with torch.inference_mode():
            taus = [self.model.flow.h(self.text_vector(t)[None])[0] for t in texts]
            z0 = torch.randn(len(texts) * n, self.m, generator=generator)
            z = torch.cat([self.latent(tau, z0[i * n : (i + 1) * n]) for i, tau in enumerate(taus)])
            x = self.decode(z)
        return x.reshape(len(texts), n, *x.shape[1:])

