"""mmfp.core.packed: packed bfloat16 linear layers and the vectorised ELU give the numbers they promise."""

from __future__ import annotations

import torch
from torch import nn
from torch.nn import functional as F

from mmfp.core.packed import PackedLinear, fast_elu, pack_linear_layers


def test_fast_elu_equals_elu_to_an_ulp():
    x = torch.cat([torch.randn(10_000) * 5, torch.tensor([0.0, -0.0, 1e-9, -1e-9, 80.0, -80.0, 1e4])])
    assert (fast_elu(x) - F.elu(x)).abs().max() <= 2.4e-7
    assert torch.equal(fast_elu(torch.tensor([3.0, 1e4])), torch.tensor([3.0, 1e4]))  # the identity above 0, no inf


def test_packed_linear_matches_linear_in_its_dtype():
    torch.manual_seed(0)
    layer = nn.Linear(384, 1536)
    x = torch.randn(15, 384)
    exact = layer(x)
    low = PackedLinear.from_linear(layer, torch.bfloat16, rows=15)(x)
    assert low.dtype == torch.bfloat16 and low.shape == exact.shape
    assert (low.float() - exact).abs().max() < 2e-2 * exact.abs().max()
    full = PackedLinear.from_linear(layer, torch.float32, rows=15)(x)
    assert torch.allclose(full, exact, atol=1e-5)
    for rows in (1, 100):  # the packing's row hint is a hint: any number of rows works
        assert PackedLinear.from_linear(layer, torch.float32, rows=15)(torch.randn(rows, 384)).shape == (rows, 1536)


def test_pack_linear_layers_copies_unless_in_place():
    torch.manual_seed(0)
    net = nn.Sequential(nn.Linear(8, 16), nn.ELU(), nn.Linear(16, 4))
    x = torch.randn(5, 8)
    packed = pack_linear_layers(net, torch.float32)
    assert isinstance(net[0], nn.Linear)  # the original is untouched
    assert not isinstance(packed[0], nn.Linear)
    assert torch.allclose(packed(x), net(x), atol=1e-6)
