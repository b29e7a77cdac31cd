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
        return self.net(torch.cat([x, cond, s, torch.sin(ang), torch.cos(ang)], dim=-1))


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
        h = x
        for layer in self.layers:
            h = self.act(layer(torch.cat([h, c], dim=-1)))
        return self.out(torch.cat([h, c], dim=-1))
