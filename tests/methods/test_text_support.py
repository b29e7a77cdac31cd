"""The text support: calibration, scores, projection, saving and loading (mmfp/methods/text_support.py)."""

import pytest
import torch

from mmfp.methods.text_support import TextSupport


def _fitted(quantile: float = 1.0) -> TextSupport:
    support = TextSupport(2)
    anchors = torch.tensor([[0.0, 0.0], [10.0, 0.0]])
    paras = torch.tensor([[0.5, 0.0], [0.0, 1.0], [10.0, 0.25]])
    support.fit(anchors, paras, torch.tensor([0, 0, 1]), quantile)
    return support


def test_radius_is_the_quantile_of_paraphrase_to_anchor_distances():
    assert torch.isclose(_fitted(1.0).radius, torch.tensor(1.0))
    assert _fitted(0.5).radius < 1.0


def test_score_is_distance_to_nearest_anchor_over_radius():
    support = _fitted()
    score = support.score(torch.tensor([[0.0, 0.5], [10.0, 3.0], [5.0, 0.0]]))
    assert torch.allclose(score, torch.tensor([0.5, 3.0, 5.0]))


def test_project_moves_only_outliers_onto_the_ball_of_their_nearest_anchor():
    support = _fitted()
    tau = torch.tensor([[0.0, 0.5], [10.0, 3.0], [4.0, 3.0]])
    out = support.project(tau)
    assert torch.equal(out[0], tau[0])  # inside: unchanged
    assert torch.allclose(out[1], torch.tensor([10.0, 1.0]))
    assert torch.allclose(out[2], torch.tensor([0.8, 0.6]))  # nearest anchor is (0, 0), distance 5 -> 1
    assert (support.score(out) <= 1.0 + 1e-6).all()


def test_project_to_the_anchor_moves_outliers_onto_the_anchor_itself():
    support = _fitted()
    tau = torch.tensor([[0.0, 0.5], [10.0, 3.0], [4.0, 3.0]])
    out = support.project(tau, target="anchor")
    assert torch.equal(out[0], tau[0])  # inside: unchanged, as under the boundary rule
    assert torch.equal(out[1], torch.tensor([10.0, 0.0]))
    assert torch.equal(out[2], torch.tensor([0.0, 0.0]))
    assert torch.equal(support.score(out[1:]), torch.zeros(2))


def test_project_refuses_an_unknown_target():
    with pytest.raises(ValueError, match="target 'centre' unknown; choose one of boundary, anchor"):
        _fitted().project(torch.zeros(1, 2), target="centre")


def test_unfitted_support_scores_zero_and_projects_nothing():
    support = TextSupport(3)
    tau = torch.randn(4, 3)
    assert not support.fitted
    assert torch.equal(support.score(tau), torch.zeros(4))
    assert torch.equal(support.project(tau), tau)
    support.fit(torch.randn(2, 3), torch.zeros(0, 3), torch.zeros(0, dtype=torch.long), 0.99)
    assert not support.fitted  # no paraphrases: nothing to calibrate the radius on


def test_state_dict_round_trip_and_checkpoints_without_a_support():
    support = _fitted()
    fresh = TextSupport(2)
    fresh.load_state_dict(support.state_dict())
    assert torch.equal(fresh.anchors, support.anchors) and torch.equal(fresh.radius, support.radius)
    holder = torch.nn.Module()
    holder.support = TextSupport(2)
    holder.load_state_dict({}, strict=True)  # an older checkpoint: loads, unfitted
    assert not holder.support.fitted


def _fitted_with_text_anchors() -> TextSupport:
    support = TextSupport(2)
    anchors = torch.tensor([[0.0, 0.0], [10.0, 0.0]])
    paras = torch.tensor([[0.5, 0.0], [0.0, 1.0], [10.0, 0.25]])
    c_texts = torch.tensor([[1.0, 0.0, 0.0], [0.0, 2.0, 0.0]])  # the texts' encoder vectors (any scale: cosine)
    support.fit(anchors, paras, torch.tensor([0, 0, 1]), 1.0, c_texts=c_texts)
    return support


def test_an_outlier_goes_to_the_text_whose_encoder_vector_is_nearest():
    support = _fitted_with_text_anchors()
    assert support.has_text_anchors
    tau = torch.tensor([[4.0, 3.0], [4.0, 3.0], [0.0, 0.5]])
    c = torch.tensor([[0.1, 1.0, 0.0], [1.0, 0.1, 0.0], [0.1, 1.0, 0.0]])
    out = support.project(tau, c)
    # nearest in tau space is anchor 0, but its encoder vector is nearest text 1: onto the ball around (10, 0)
    assert torch.allclose(out[0], torch.tensor([10.0, 0.0]) + torch.tensor([-6.0, 3.0]) / 45 ** 0.5)
    assert torch.allclose(out[1], torch.tensor([0.8, 0.6]))  # both agree on anchor 0
    assert torch.equal(out[2], tau[2])  # inside the support: unchanged, whatever its encoder vector says
    assert torch.allclose(support.project(tau), torch.stack([out[1], out[1], tau[2]]))  # no c: tau space
    assert torch.equal(support.anchor_index(tau, torch.zeros(3, 5) + 1), support.nearest(tau)[1])  # other width


def test_text_anchors_are_saved_and_older_checkpoints_pick_in_tau_space():
    support = _fitted_with_text_anchors()
    fresh = TextSupport(2)
    fresh.load_state_dict(support.state_dict())
    assert torch.equal(fresh.text_anchors, support.text_anchors) and fresh.has_text_anchors
    older = {k: v for k, v in support.state_dict().items() if k != "text_anchors"}
    legacy = TextSupport(2)
    legacy.load_state_dict(older, strict=True)
    assert legacy.fitted and not legacy.has_text_anchors
    tau, c = torch.tensor([[4.0, 3.0]]), torch.tensor([[0.1, 1.0, 0.0]])
    assert torch.allclose(legacy.project(tau, c), torch.tensor([[0.8, 0.6]]))


def test_attribute_contrast_pulls_same_sets_and_pushes_others_to_the_margin():
    from mmfp.methods.text_conditioning import attribute_contrast

    tau = torch.tensor([[0.0, 0.0], [0.0, 0.0], [3.0, 0.0]])
    assert float(attribute_contrast(tau, torch.tensor([0, 0, 1]), margin=1.0)) == 0.0  # same together, others far
    close = torch.tensor([[0.0, 0.0], [1.0, 0.0], [0.5, 0.0]])
    loss = attribute_contrast(close, torch.tensor([0, 0, 1]), margin=1.0)
    assert torch.isclose(loss, torch.tensor(1.0 + 0.25))  # pull |1|^2 + push (1 - 0.5)^2
    assert float(attribute_contrast(tau[:1], torch.tensor([0]), 1.0)) == 0.0


def test_densely_conditioned_net_feeds_the_condition_to_every_layer():
    from mmfp.core.nets import DenselyConditionedMLP

    torch.manual_seed(0)
    net = DenselyConditionedMLP(10, 3, (8, 8), 10, n_freq=2)
    x, s = torch.randn(4, 10), torch.rand(4)
    a, b = net(x, torch.zeros(4, 3), s), net(x, torch.ones(4, 3), s)
    assert a.shape == (4, 10) and not torch.allclose(a, b)
    assert all(layer.in_features == d + 3 + 1 + 4 for layer, d in zip(net.layers, (10, 8)))
    assert net.out.in_features == 8 + 8
