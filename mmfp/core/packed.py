"""Inference-only linear algebra for small batches on the CPU: pre-packed weights, bfloat16 matrix units, a
vectorised ELU.

Why: drawing 100 trajectories runs matrix products of 15-100 rows, where PyTorch's default ``F.linear`` reaches a
fraction of the core's matmul rate (it re-lays out the weight on every call, and float32 weights of a few MB do
not fit the core's L2 cache). oneDNN's linear with a weight packed once for the batch size (the op PyTorch's own
CPU compiler emits) and bfloat16 operands, which CPUs with AMX / AVX512-BF16 multiply several times faster than
float32 (accumulating in float32), close most of that gap. ``benchmarks/latency.py`` times each step;
``benchmarks/limits.py`` gives the core's float32 and bfloat16 matmul limits.

:class:`PackedLinear` in bfloat16 keeps about 3 significant digits (relative error ~4e-3 per product): harmless
where the result is a text vector (cosine >= 0.9999) or a latent velocity (the ODE's endpoint moves far less than
the samples' spread), but not in the decoder, whose output is differentiated three times by the jerk metric:
even a three-term bfloat16 split (~1e-5 relative) quadrupled toy2d's jerk, so the decoder stays float32.

When the CPU lacks native bfloat16 matrix instructions (:func:`bf16_matmul_supported` is false), callers fall back
to float32; the results are then the plain float32 ones.
"""

from __future__ import annotations

import copy
from functools import lru_cache

import torch
from torch import nn


@lru_cache(maxsize=1)
def bf16_matmul_supported() -> bool:
    """Whether this CPU multiplies bfloat16 matrices natively (oneDNN's check: AVX512-BF16 or AMX)."""
    try:
        return bool(torch.backends.mkldnn.is_available() and torch.ops.mkldnn._is_mkldnn_bf16_supported())
    except (AttributeError, RuntimeError):
        return False


def _packed_ops_available() -> bool:
    return hasattr(torch.ops.mkldnn, "_reorder_linear_weight") and torch.backends.mkldnn.is_available()


def fast_elu(x: torch.Tensor) -> torch.Tensor:
    """ELU(alpha=1) as min(exp(x) - 1, max(x, 0)): torch's ``exp`` is vectorised, its ``expm1`` (inside ``F.elu``) is
    not, so this is 2x faster; the result differs from ``F.elu`` by at most one float32 ulp of 1 (~1.2e-7)."""
    return torch.minimum(torch.exp(x).sub_(1.0), x.clamp_min(0.0))


class PackedLinear:
    """``x (..., K) -> x W^T + b (..., N)`` with W packed once for ``dtype`` and a typical batch of ``rows``.

    The input is cast to ``dtype``; the output is in ``dtype``. Without oneDNN's packed ops (or, for bfloat16, on
    a CPU without bfloat16 matrix instructions), a plain ``F.linear`` in ``dtype`` gives the same numbers."""

    def __init__(self, weight: torch.Tensor, bias: torch.Tensor | None, dtype: torch.dtype = torch.bfloat16,
                 rows: int = 100) -> None:
        weight = weight.detach().to(dtype).contiguous()
        self.dtype = dtype
        self.bias = None if bias is None else bias.detach().to(dtype).contiguous()
        self.in_features, self.out_features = weight.shape[1], weight.shape[0]
        # oneDNN packs bfloat16 weights only where the CPU multiplies them (else it raises): plain F.linear there
        self._packed = _packed_ops_available() and (dtype != torch.bfloat16 or bf16_matmul_supported())
        self.weight = torch.ops.mkldnn._reorder_linear_weight(weight, rows) if self._packed else weight

    @classmethod
    def from_linear(cls, layer: nn.Linear, dtype: torch.dtype = torch.bfloat16, rows: int = 100) -> "PackedLinear":
        return cls(layer.weight, layer.bias, dtype, rows)

    def __call__(self, x: torch.Tensor) -> torch.Tensor:
        x = x.to(self.dtype)
        if self._packed:
            return torch.ops.mkldnn._linear_pointwise(x, self.weight, self.bias, "none", [], "")
        return nn.functional.linear(x, self.weight, self.bias)


class _PackedLinearModule(nn.Module):
    """An ``nn.Module`` face for :class:`PackedLinear`, to stand in for ``nn.Linear`` inside a model's forward."""

    def __init__(self, layer: nn.Linear, dtype: torch.dtype, rows: int) -> None:
        super().__init__()
        self.linear = PackedLinear.from_linear(layer, dtype, rows)
        self.in_features, self.out_features = layer.in_features, layer.out_features

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.linear(x)


def pack_linear_layers(module: nn.Module, dtype: torch.dtype, rows: int = 16, in_place: bool = False) -> nn.Module:
    """``module`` (a deep copy unless ``in_place``) in ``dtype`` with its ``nn.Linear`` layers replaced by packed ones
    (inference only). ``rows``: the typical number of rows of their inputs (e.g. the tokens of one sentence)."""
    module = (module if in_place else copy.deepcopy(module)).to(dtype)
    named = dict(module.named_modules())
    for name, sub in list(named.items()):
        if isinstance(sub, nn.Linear) and name:
            parent, _, attr = name.rpartition(".")
            setattr(named[parent] if parent else module, attr, _PackedLinearModule(sub, dtype, rows))
    return module
