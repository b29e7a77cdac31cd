"""The first layer of the conditioned nets: the same outputs and gradients as the concatenated nn.Linear, without
the input gradient of the data part when it needs none."""

from __future__ import annotations

import pytest
import torch
from torch import nn

from mmfp.core.nets import DenselyConditionedMLP, TimeConditionedMLP, data_condition_linear


def _plain_and_split(x_grad: bool):
    torch.manual_seed(0)
    layer = nn.Linear(40 + 6, 16)
    x = torch.randn(8, 40, requires_grad=x_grad)
    cond_src = torch.randn(8, 6, requires_grad=True)
    out = {}
    for name, fn in (("plain", lambda c: layer(torch.cat([x, c], -1))),
                     ("split", lambda c: data_condition_linear(layer, x, c))):
        layer.zero_grad()
        x.grad = cond_src.grad = None
        y = fn(cond_src * 2.0)
        (y.sin() * torch.arange(16.0)).sum().backward()
        out[name] = (y.detach(), layer.weight.grad.clone(), layer.bias.grad.clone(), cond_src.grad.clone(),
                     None if x.grad is None else x.grad.clone())
    return out


@pytest.mark.parametrize("x_grad", [False, True])
def test_data_condition_linear_matches_the_concatenated_layer(x_grad):
    out = _plain_and_split(x_grad)
    plain, split = out["plain"], out["split"]
    assert torch.equal(split[0], plain[0])  # the forward is the same product
    for a, b in zip(split[1:4], plain[1:4]):
        torch.testing.assert_close(a, b, rtol=1e-6, atol=1e-6)
    if x_grad:
        torch.testing.assert_close(split[4], plain[4], rtol=1e-6, atol=1e-6)
    else:
        assert split[4] is None and plain[4] is None


def _input_gradient_products(fn) -> list:
    """The (grad, weight) matrix products of a backward: those that give an input gradient, as input shapes."""
    with torch.profiler.profile(record_shapes=True) as prof:
        fn().sum().backward()
    return [e.input_shapes for e in prof.events() if e.name == "aten::mm" and e.input_shapes[:1] == [[4, 32]]]


def test_data_condition_linear_skips_the_data_gradient():
    """No gradient is computed for x when x needs none: the input-gradient product covers only the condition's
    columns of the weight; the concatenated layer's covers all of them (counted with the profiler)."""
    layer = nn.Linear(300 + 5, 32)
    x, c = torch.randn(4, 300), torch.randn(4, 5, requires_grad=True)
    assert _input_gradient_products(lambda: layer(torch.cat([x, c], -1))) == [[[4, 32], [32, 305]]]
    assert _input_gradient_products(lambda: data_condition_linear(layer, x, c)) == [[[4, 32], [32, 5]]]


@pytest.mark.parametrize("net_cls", [TimeConditionedMLP, DenselyConditionedMLP])
def test_conditioned_nets_give_the_outputs_of_the_concatenated_layers(net_cls):
    torch.manual_seed(1)
    net = net_cls(30, 4, (12, 12), 30, n_freq=2)
    x, c, s = torch.randn(5, 30), torch.randn(5, 4), torch.rand(5)
    ang = s[:, None] * net.freqs
    cond = torch.cat([c, s[:, None], torch.sin(ang), torch.cos(ang)], -1)
    if net_cls is TimeConditionedMLP:
        ref = net.net(torch.cat([x, cond], -1))
    else:
        h = x
        for layer in net.layers:
            h = net.act(layer(torch.cat([h, cond], -1)))
        ref = net.out(torch.cat([h, cond], -1))
    assert torch.equal(net(x, c, s), ref)
