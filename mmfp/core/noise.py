"""Random draws of a sampling call, from one generator or from one generator per text.

``sample(texts, n, generator)`` draws its noise with leading dimension ``len(texts) * n`` (text-major). With a
plain ``torch.Generator`` that is one stream for the whole call. With :class:`TextStreams` every draw is split
into ``len(texts)`` blocks of ``n`` rows, block ``j`` drawn from text ``j``'s own generator: sampling many texts
in one call then gives each text exactly the numbers it gets when sampled alone with its generator (the
evaluation protocol's batched mode relies on this; ``tests/evaluation/test_batched.py``).
"""

from __future__ import annotations

from typing import Sequence, Union

import torch

from mmfp.errors import MMFPError


class TextStreams:
    """One ``torch.Generator`` per text of a sampling call of ``n`` samples per text."""

    def __init__(self, generators: Sequence[torch.Generator], n: int) -> None:
        if not generators or n < 1:
            raise MMFPError("TextStreams needs at least one generator and n >= 1")
        self.generators = list(generators)
        self.n = int(n)

    @classmethod
    def seeded(cls, seeds: Sequence[int], n: int) -> "TextStreams":
        return cls([torch.Generator().manual_seed(int(s)) for s in seeds], n)

    def _check(self, rows: int) -> None:
        if rows != len(self.generators) * self.n:
            raise MMFPError(f"a per-text draw of {rows} rows does not match {len(self.generators)} texts x {self.n} "
                            "samples; draw text-major blocks of len(texts) * n rows")


Noise = Union[torch.Generator, TextStreams, None]


def randn(shape: Sequence[int], generator: Noise = None) -> torch.Tensor:
    """Standard normal (shape); with :class:`TextStreams` shape[0] = len(texts) * n, drawn block by block."""
    shape = tuple(int(s) for s in shape)
    if not isinstance(generator, TextStreams):
        return torch.randn(shape, generator=generator)
    generator._check(shape[0])
    out = torch.empty(shape)
    for block, g in zip(out.split(generator.n), generator.generators):  # each text's draws in place: no concatenation
        block.normal_(generator=g)  # the values torch.randn((n, ...), generator=g) gives
    return out


def multinomial(weights: torch.Tensor, count: int, generator: Noise = None) -> torch.Tensor:
    """``count`` indices (count,) drawn with replacement by ``weights``; per text with :class:`TextStreams`."""
    if not isinstance(generator, TextStreams):
        return torch.multinomial(weights, count, replacement=True, generator=generator)
    generator._check(count)
    return torch.cat([torch.multinomial(weights, generator.n, replacement=True, generator=g)
                      for g in generator.generators])
