"""Attribute classifiers: augmentation keeps shapes, the cache is keyed by config and data."""

from __future__ import annotations

import copy

import torch

from mmfp.evaluation.classifiers import ClassifierConfig, load_or_train, time_warp


def test_time_warp_keeps_ends_and_shape():
    seq = torch.linspace(0, 1, 50).reshape(1, 50, 1).repeat(8, 1, 2)
    out = time_warp(seq, 0.1, torch.Generator().manual_seed(0))
    assert out.shape == seq.shape
    assert torch.allclose(out[:, 0], seq[:, 0]) and torch.allclose(out[:, -1], seq[:, -1], atol=1e-6)
    assert (out[:, 1:, 0] >= out[:, :-1, 0] - 1e-6).all()  # monotone


def test_cache_is_reused_only_for_same_config_and_data(pouring, tmp_path):
    cfg = ClassifierConfig(steps=5, n_test=10, hidden=(8,))
    path = tmp_path / "clf.pt"
    load_or_train(pouring, cfg, path)
    stamp = path.stat().st_mtime_ns
    load_or_train(pouring, cfg, path)
    assert path.stat().st_mtime_ns == stamp  # reused
    other = copy.copy(pouring)
    other.trajectories = pouring.trajectories.clone()
    other.trajectories[0, :, :3, 3] += 0.01
    load_or_train(other, cfg, path)
    assert path.stat().st_mtime_ns != stamp  # other data: retrained


def test_initial_weights_come_from_the_config_seed_not_the_global_rng(pouring):
    from mmfp.evaluation.classifiers import AttributeClassifier

    def build(global_seed: int, seed: int = 0):
        torch.manual_seed(global_seed)  # as if the process had drawn other random numbers before
        cfg = ClassifierConfig(steps=1, n_test=4, seed=seed)
        return AttributeClassifier(pouring.space, pouring.horizon, tuple(pouring.trajectories.shape[2:]),
                                   pouring.attribute_values, cfg)

    a, b, c = build(1), build(2), build(1, seed=1)
    assert all(torch.equal(p, q) for p, q in zip(a.parameters(), b.parameters()))
    assert not all(torch.equal(p, q) for p, q in zip(a.parameters(), c.parameters()))
    torch.manual_seed(5)
    expected = torch.rand(3)
    torch.manual_seed(5)
    AttributeClassifier(pouring.space, pouring.horizon, tuple(pouring.trajectories.shape[2:]), pouring.attribute_values,
                        ClassifierConfig(steps=1, n_test=4))
    assert torch.equal(torch.rand(3), expected)  # the global RNG stream is left as it was


def test_corrupt_cached_classifier_is_retrained_not_used(pouring, tmp_path, capsys):
    cfg = ClassifierConfig(steps=5, n_test=10, hidden=(8,))
    path = tmp_path / "clf.pt"
    clf, _ = load_or_train(pouring, cfg, path)
    blob = torch.load(path, weights_only=True)
    assert blob["checksum"].startswith("sha256:")
    key = next(iter(blob["state_dict"]))
    flipped = blob["state_dict"][key].clone()
    flipped.view(-1)[:20] = flipped.view(-1)[:20] * -3.0 + 1.0  # corrupt weights, checksum left as it was
    blob["state_dict"][key] = flipped
    torch.save(blob, path)
    again, _ = load_or_train(pouring, cfg, path)
    assert "failed its checksum; retraining" in capsys.readouterr().err
    assert torch.equal(again.state_dict()[key], clf.state_dict()[key])  # retrained (same seed), not the flipped one
    fresh = torch.load(path, weights_only=True)
    assert torch.equal(fresh["state_dict"][key], clf.state_dict()[key])
