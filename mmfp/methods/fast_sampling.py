"""Inference path for a trained MMFP (or MMFP w/o reg): the same samples as ``MMFP.sample``, in fewer ops.

Why a separate path: ``MMFP.sample`` is written for clarity and is what training, evaluation and the tables
use. Drawing 100 trajectories for one new sentence is dominated by fixed per-op costs, so this module
(1) runs the Sentence-BERT modules directly on the tokenised text (``SentenceTransformer.encode`` adds
batching, sorting and conversions around the same forward pass), (2) folds the text- and time-dependent
part of the velocity net's first layer into one bias per ODE stage, precomputed once per text (the solver's
stage times are fixed), and (3) decodes SE(3) poses with a closed-form Rodrigues formula applied elementwise
instead of stacked 3 x 3 matrix products. ``tests/methods/test_fast_sampling.py`` checks it against ``MMFP.sample``
(same generator seed, same numbers to float tolerance).

Optionally (``sampling`` in params.yaml; the defaults of ``mmfp sample``), parts run on the CPU's bfloat16 matrix
units through pre-packed oneDNN weights (:mod:`mmfp.core.packed`):

* ``text_dtype: bfloat16``: Sentence-BERT's transformer (pooling and everything after it stay float32); cosine
  similarity >= 0.9999 to the float32 vector (tested).
* ``ode_dtype: bfloat16``: the latent velocity net (the ODE state, its updates and the text network stay float32).

The decoder always runs in float32: jerk differentiates its output three times, and bfloat16 rounding there shows.

``float32`` everywhere gives ``MMFP.sample``'s numbers (to float tolerance); evaluation and the tables always use
``MMFP.sample``. On a CPU without native bfloat16 matrix instructions every part runs in float32.
``benchmarks/fast_path_accuracy.py`` scores the bfloat16 path with the evaluation protocol.
"""

from __future__ import annotations

import copy
from typing import Sequence

import torch
from torch import nn

from mmfp.core import noise
from mmfp.core.nets import TemporalBasis
from mmfp.core.packed import PackedLinear, bf16_matmul_supported, fast_elu, pack_linear_layers
from mmfp.methods.solvers import ODESolver
from mmfp.text.encoder import check_text

FIXED_STEP_SOLVERS = ("euler", "midpoint", "rk4")
TEXT_DTYPES = {"float32": torch.float32, "bfloat16": torch.bfloat16}
ODE_DTYPES = TEXT_DTYPES


def _float32_token_embeddings(module: nn.Module, inputs, features: dict) -> dict:
    """Forward hook on a low-precision transformer module: pooling sees float32 token embeddings."""
    return {**features, "token_embeddings": features["token_embeddings"].float()}


def reduced_precision_copy(st: nn.Module, dtype: torch.dtype, packed: bool = False) -> nn.Module:
    """A copy of a SentenceTransformer whose first (transformer) module computes in ``dtype`` (``packed``: with its
    linear layers' weights pre-packed for one sentence's tokens, :func:`mmfp.core.packed.pack_linear_layers`)."""
    st = copy.deepcopy(st)
    st[0].to(dtype)
    if packed:
        pack_linear_layers(st[0], dtype, in_place=True)
    st[0].register_forward_hook(_float32_token_embeddings)
    return st


def _linear_layers(net: nn.Sequential) -> list[nn.Linear]:
    layers = [m for m in net if isinstance(m, nn.Linear)]
    acts = [m for m in net if not isinstance(m, nn.Linear)]
    if not all(isinstance(a, nn.ELU) and a.alpha == 1.0 for a in acts) or len(acts) != len(layers) - 1:
        raise TypeError("fast sampling expects Linear-ELU-...-Linear networks (mmfp.core.nets.mlp)")
    return layers


def _mlp_tail(x: torch.Tensor, layers: list) -> torch.Tensor:
    """ELU then the remaining layers (x is the first layer's pre-activation): ``nn.Linear`` (float32 addmm) or
    packed layers (:mod:`mmfp.core.packed`), which take and give their own dtype."""
    for layer in layers:
        if isinstance(layer, nn.Linear):
            x = torch.addmm(layer.bias, fast_elu(x.float()), layer.weight.t())
        else:
            x = layer(fast_elu(x.float()))  # the activation in float32: vectorised, and exact
    return x


def _so3_exp_planes(wx: torch.Tensor, wy: torch.Tensor, wz: torch.Tensor) -> torch.Tensor:
    """Rodrigues on contiguous component planes (S,) x 3 -> (3, 3, S): R = c I + a [w]x + b w w^T,
    a = sin(theta) / theta, b = (1 - cos(theta)) / theta^2, c = 1 - b theta^2 (series near 0)."""
    theta2 = wx * wx + wy * wy + wz * wz
    theta = theta2.sqrt()
    small = theta2 < 1e-8
    a = torch.where(small, 1 - theta2 / 6, torch.sin(theta) / theta)
    b = torch.where(small, 0.5 - theta2 / 24, (1 - torch.cos(theta)) / theta2)
    c = 1 - b * theta2
    bx, by, bz = b * wx, b * wy, b * wz
    ax, ay, az = a * wx, a * wy, a * wz
    bxy, bxz, byz = bx * wy, bx * wz, by * wz
    rows = [c + bx * wx, bxy - az, bxz + ay, bxy + az, c + by * wy, byz - ax, bxz - ay, byz + ax, c + bz * wz]
    return torch.stack(rows).view(3, 3, *wx.shape)


def so3_exp_elementwise(w: torch.Tensor) -> torch.Tensor:
    """Rodrigues (..., 3) -> (..., 3, 3), elementwise on contiguous planes (3x faster than strided components)."""
    planes = _so3_exp_planes(*w.movedim(-1, 0).contiguous())
    return planes.movedim(0, -1).movedim(0, -1)


class FastSampler:
    """``sample(texts, n, generator)`` -> (len(texts), n, T, *Q) for a trained MMFP, as ``MMFP.sample`` does.

    ``benchmarks/latency.py`` times its three parts: :meth:`text_vector`, :meth:`latent`, :meth:`decode`.
    """

    def __init__(self, model, text_dtype: str = "float32", ode_dtype: str = "float32") -> None:
        from mmfp.errors import MMFPError

        for key, value, allowed in (("text_dtype", text_dtype, TEXT_DTYPES), ("ode_dtype", ode_dtype, ODE_DTYPES)):
            if value not in allowed:
                raise MMFPError(f"sampling.{key} {value!r} unknown; choose one of {', '.join(allowed)}")
        native = bf16_matmul_supported()  # else bfloat16 would be emulated, slower than float32: use float32
        self.text_dtype = TEXT_DTYPES[text_dtype] if native else torch.float32
        self.ode_dtype = ODE_DTYPES[ode_dtype] if native else torch.float32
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
        decoder = model.manifold.decoder
        # a low-pass decoder (manifold.decoder_basis) is an mlp followed by a fixed TemporalBasis
        self._dec_basis: TemporalBasis | None = decoder[-1] if isinstance(decoder[-1], TemporalBasis) else None
        self._dec_layers: list = _linear_layers(decoder[0] if self._dec_basis is not None else decoder)
        if self.ode_dtype != torch.float32:  # the velocity net's products in bfloat16, weights packed once
            self._w_z_packed = PackedLinear(first.weight[:, : self.m], None, self.ode_dtype)
            self._v_tail_packed = [PackedLinear.from_linear(layer, self.ode_dtype) for layer in self._v_layers[1:]]
        self.coords = model.manifold.coords
        if self.coords.space == "SE3":
            w = self.coords._weights()
            self._inv_w = (self.coords.scale / w).reshape(1, 1, 6)
        self._st = None
        self._vectors: dict[str, torch.Tensor] = {}  # texts encoded by this sampler (one sample call may ask twice)

    # ---- text -------------------------------------------------------------------------------
    def text_vector(self, text: str) -> torch.Tensor:
        """Sentence-BERT vector (dim,) of one text: the encoder's cache if it has it, else one forward pass."""
        encoder = self.model._text_encoder
        text = check_text(text)
        if text in self._vectors:
            return self._vectors[text]
        if not hasattr(encoder, "_memory"):  # an ensemble of encoders: each member's own (cached) path
            return encoder.encode([text])[0]
        cached = encoder._memory.get(text)
        if cached is not None:
            return torch.from_numpy(cached)
        encoder.warn_long([text])  # as TextEncoder.encode does: once per text, if the model truncates it
        if self._st is None:
            self._st = (encoder.model if self.text_dtype == torch.float32
                        else reduced_precision_copy(encoder.model, self.text_dtype, packed=True))
        st = self._st
        with torch.inference_mode():
            features = st.preprocess([text]) if hasattr(st, "preprocess") else st.tokenize([text])
            vec = st(dict(features))["sentence_embedding"][0]
        self._vectors[text] = vec.clone()
        return self._vectors[text]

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
        """tau (p,), noise z0 (n, m) ~ N(0, I) -> un-normalised latent samples (n, m), integrated as the model does
        (from sigma_0 z0, sigma_0 the path's initial std)."""
        with torch.inference_mode():
            if self.solver not in FIXED_STEP_SOLVERS:  # adaptive: the model's own integrator
                z = self.model.flow.sample(tau.expand(z0.shape[0], -1), z0)
            elif self.ode_dtype != torch.float32:
                bias, grid = self._biases(tau).to(self.ode_dtype), 2 * self.steps
                w_z, tail = self._w_z_packed, self._v_tail_packed

                def v(x: torch.Tensor, s: torch.Tensor) -> torch.Tensor:
                    return _mlp_tail(w_z(x) + bias[round(float(s) * grid)], tail).float()

                z = ODESolver(v).sample(self.model.flow.path.sigma0 * z0, method=self.solver, steps=self.steps)
            else:
                bias, tail, w_z, grid = self._biases(tau), self._v_layers[1:], self._w_z, 2 * self.steps

                def v(x: torch.Tensor, s: torch.Tensor) -> torch.Tensor:
                    return _mlp_tail(torch.addmm(bias[round(float(s) * grid)], x, w_z), tail)

                z = ODESolver(v).sample(self.model.flow.path.sigma0 * z0, method=self.solver, steps=self.steps)
            return z * self.model.z_std + self.model.z_mean

    # ---- decoding ----------------------------------------------------------------------------
    def decode(self, z: torch.Tensor) -> torch.Tensor:
        """z (N, m) -> trajectories (N, T, *Q) in data units."""
        with torch.inference_mode():
            layers = self._dec_layers
            flat = _mlp_tail(torch.addmm(layers[0].bias, z, layers[0].weight.t()), layers[1:])
            if self._dec_basis is not None:
                flat = self._dec_basis(flat)
            coords = self.coords
            if coords.space != "SE3":
                return flat.reshape(z.shape[0], coords.T, coords.step_dim) * coords.scale + coords.mean
            local = flat.reshape(z.shape[0], coords.T, 6) * self._inv_w
            E = _so3_exp_planes(*local[..., :3].movedim(-1, 0).contiguous())  # (3, 3, N, T)
            R = torch.einsum("tij,jknt->ntik", coords.ref_rot, E)  # R_ref(t) exp(w): 4x stacked matmuls' speed
            poses = torch.zeros(z.shape[0], coords.T, 4, 4, dtype=z.dtype)  # filled in place: no concatenations
            poses[..., :3, :3] = R
            torch.add(local[..., 3:], coords.ref_pos, out=poses[..., :3, 3])
            poses[..., 3, 3] = 1.0
            return poses

    # ---- all of it ---------------------------------------------------------------------------
    def sample(self, texts: Sequence[str], n: int, generator: noise.Noise = None) -> torch.Tensor:
        """(len(texts), n, T, *Q); consumes the generator as ``MMFP.sample`` does (all noise, then decoding)."""
        with torch.inference_mode():
            cs = [self.text_vector(t)[None] for t in texts]
            taus = [self.model.condition(self.model.flow.h(c), c)[0] for c in cs]
            z0 = noise.randn((len(texts) * n, self.m), generator)
            z = torch.cat([self.latent(tau, z0[i * n : (i + 1) * n]) for i, tau in enumerate(taus)])
            x = self.decode(z)
        return x.reshape(len(texts), n, *x.shape[1:])

