"""Small network builders: fully connected with ELU, as in the paper."""

from __future__ import annotations

from typing import Sequence

import torch
from torch import nn


def mlp(in_dim: int, hidden: Sequence[int], out_dim: int, activation: type[nn.Module] = nn.ELU) -> nn.Sequential:
    """Linear-ELU-...-Linear: (..., in_dim) -> (..., out_dim)."""
    layers: list[nn.Module] = []
    d = in_dim
    for h in hidden:
        layers += [nn.Linear(d, int(h)), activation()]
        d = int(h)
    layers.append(nn.Linear(d, out_dim))
    return nn.Sequential(*layers)


class _DataConditionLinear(torch.autograd.Function):
    """``addmm(b, [x, cond], W^T)`` whose backward computes the input gradient only for the parts that need one.

    The first layer of a trajectory-space net reads a data vector x (thousands wide, no gradient: a noisy or
    interpolated trajectory) beside a condition (a few dozen wide, with a gradient into the text net). Autograd's
    backward of the concatenated layer computes the input gradient for all of [x, cond] and throws x's part away:
    a third of that layer's backward arithmetic (4 of a 34 ms waving FM step). The forward is the same product."""

    @staticmethod
    def forward(ctx, x: torch.Tensor, cond: torch.Tensor, weight: torch.Tensor, bias: torch.Tensor) -> torch.Tensor:
        inp = torch.cat([x, cond], dim=-1)
        ctx.save_for_backward(inp, weight)
        ctx.x_dim = x.shape[-1]
        return torch.addmm(bias, inp, weight.t())

    @staticmethod
    def backward(ctx, grad: torch.Tensor):
        inp, weight = ctx.saved_tensors
        d = ctx.x_dim
        need_x, need_cond, need_w, need_b = ctx.needs_input_grad
        grad_x = grad.mm(weight[:, :d]) if need_x else None
        grad_cond = grad.mm(weight[:, d:]) if need_cond else None
        grad_w = grad.t().mm(inp) if need_w else None
        grad_b = grad.sum(0) if need_b else None
        return grad_x, grad_cond, grad_w, grad_b


def data_condition_linear(layer: nn.Linear, x: torch.Tensor, cond: torch.Tensor) -> torch.Tensor:
    """``layer(torch.cat([x, cond], -1))`` for x (B, d) and cond (B, c) (see :class:`_DataConditionLinear`)."""
    if x.dim() != 2 or cond.dim() != 2 or layer.bias is None:
        return layer(torch.cat([x, cond], dim=-1))
    return _DataConditionLinear.apply(x, cond, layer.weight, layer.bias)


class TimeConditionedMLP(nn.Module):
    """v(x, cond, s): concatenates x (B, d), a condition (B, c) and s (B, 1) -> (B, d_out).

    The scalar time is fed with a few Fourier features so that the net can resolve fast changes in s.
    """

    def __init__(self, x_dim: int, cond_dim: int, hidden: Sequence[int], out_dim: int, n_freq: int = 4) -> None:
        super().__init__()
        self.register_buffer("freqs", torch.pi * 2.0 ** torch.arange(n_freq, dtype=torch.float32), persistent=False)
        self.net = mlp(x_dim + cond_dim + 1 + 2 * n_freq, hidden, out_dim)

    def forward(self, x: torch.Tensor, cond: torch.Tensor, s: torch.Tensor) -> torch.Tensor:
        s = s.reshape(-1, 1).expand(x.shape[0], 1)
        ang = s * self.freqs
        layers = list(self.net)
        h = data_condition_linear(layers[0], x, torch.cat([cond, s, torch.sin(ang), torch.cos(ang)], dim=-1))
        for layer in layers[1:]:
            h = layer(h)
        return h


class DenselyConditionedMLP(nn.Module):
    """v(x, cond, s) with the condition fed to every layer: each Linear sees [its input, cond, s, Fourier(s)].

    x (B, d), cond (B, c), s (B,) or scalar -> (B, d_out). For a wide x (a whole trajectory, d in the thousands)
    a condition concatenated to the first layer alone is a few dozen of several thousand inputs; repeating it at
    every layer keeps the text's say in the output.
    """

    def __init__(self, x_dim: int, cond_dim: int, hidden: Sequence[int], out_dim: int, n_freq: int = 4) -> None:
        super().__init__()
        self.register_buffer("freqs", torch.pi * 2.0 ** torch.arange(n_freq, dtype=torch.float32), persistent=False)
        c = cond_dim + 1 + 2 * n_freq
        dims = [x_dim, *map(int, hidden)]
        self.layers = nn.ModuleList([nn.Linear(d + c, h) for d, h in zip(dims[:-1], dims[1:])])
        self.out = nn.Linear(dims[-1] + c, out_dim)
        self.act = nn.ELU()

    def forward(self, x: torch.Tensor, cond: torch.Tensor, s: torch.Tensor) -> torch.Tensor:
        s = s.reshape(-1, 1).expand(x.shape[0], 1)
        ang = s * self.freqs
        c = torch.cat([cond, s, torch.sin(ang), torch.cos(ang)], dim=-1)
        h = self.act(data_condition_linear(self.layers[0], x, c))
        for layer in self.layers[1:]:
            h = self.act(layer(torch.cat([h, c], dim=-1)))
        return self.out(torch.cat([h, c], dim=-1))


def dct_basis(T: int, K: int) -> torch.Tensor:
    """The first K orthonormal DCT-II vectors over T steps, as columns: (T, K), B^T B = I_K.

    B[t, 0] = sqrt(1/T), B[t, k] = sqrt(2/T) cos(pi k (t + 1/2) / T): column k oscillates k/2 times over the horizon.
    """
    if not 1 <= K <= T:
        raise ValueError(f"a DCT basis over {T} steps has 1 to {T} vectors, not {K}")
    t = (torch.arange(T, dtype=torch.float64) + 0.5) / T
    k = torch.arange(K, dtype=torch.float64)
    basis = torch.cos(torch.pi * t[:, None] * k[None, :]) * (2.0 / T) ** 0.5
    basis[:, 0] = (1.0 / T) ** 0.5
    return basis.float()


class TemporalBasis(nn.Module):
    """A fixed low-pass output layer: K coefficients per channel -> T time steps, by the first K DCT vectors.

    (N, K * s) coefficients, laid out (K, s) -> (N, T * s) flat coordinates, laid out (T, s):
    v[n, t, j] = sum_k B[t, k] c[n, k, j]. Every output is a sum of the K slowest cosines over the horizon, so a
    network ending in this layer cannot put energy above frequency K / 2T into the trajectory (no step-to-step
    jitter), whatever its input. The basis is a buffer rebuilt from (T, K), so it is not part of the state dict.
    """

    def __init__(self, T: int, K: int, channels: int) -> None:
        super().__init__()
        self.T, self.K, self.channels = int(T), int(K), int(channels)
        self.register_buffer("basis", dct_basis(self.T, self.K), persistent=False)

    def forward(self, coefficients: torch.Tensor) -> torch.Tensor:
        c = coefficients.reshape(coefficients.shape[0], self.K, self.channels)
        return torch.matmul(self.basis, c).reshape(coefficients.shape[0], self.T * self.channels)

    def extra_repr(self) -> str:
        return f"T={self.T}, K={self.K}, channels={self.channels}"
