"""Batched evaluation: many texts sampled in one call and scored in one pass give the per-text loop's numbers."""

from __future__ import annotations

import math

import pytest
import torch

from mmfp import tasks
from mmfp.core import noise
from mmfp.errors import MMFPError
from mmfp.evaluation.protocol import evaluate, protocol_texts, text_groups
from mmfp.methods.registry import get_method, method_names
from mmfp.pipeline.runner import fit_manifold, fit_method

# one case per sampling code path: latent ODE, latent diffusion, DDPM, FM, RFM on SE(3), TCVAE, MMP's GMM prior
CASES = [("mmfp", "toy2d"), ("mmp_diffusion_vp1", "toy2d"), ("ddpm", "waving"), ("fm", "toy2d"),
         ("rfm", "pouring"), ("tcvae", "pouring"), ("mmp", "toy2d")]
_models: dict = {}


def _model(tiny, encoder, method, task):
    if (method, task) not in _models:
        data = tasks.load(task, tiny)
        manifold = fit_manifold(tiny, data, seed=0, progress=False) if get_method(method).needs_manifold else None
        _models[method, task] = fit_method(tiny, method, data, encoder, seed=0, manifold=manifold, progress=False), data
    return _models[method, task]


def test_every_builtin_method_takes_text_streams():
    assert all(get_method(m).per_text_streams for m in method_names())


@pytest.mark.parametrize("method,task", CASES)
def test_texts_sampled_together_equal_texts_sampled_alone(tiny, encoder, method, task):
    model, data = _model(tiny, encoder, method, task)
    texts = [data.texts[0].text, data.texts[-1].text, data.paraphrases_heldout[data.texts[1].text][0]]
    seeds = [11, 12, 13]
    together = model.sample(texts, 5, noise.TextStreams.seeded(seeds, 5))
    for k, (text, seed) in enumerate(zip(texts, seeds)):
        alone = model.sample([text], 5, torch.Generator().manual_seed(seed))[0]
        torch.testing.assert_close(together[k], alone, rtol=1e-5, atol=1e-5)
    # the streams differ between texts: the same text twice in one call gets different samples
    twice = model.sample([texts[0], texts[0]], 5, noise.TextStreams.seeded([1, 2], 5))
    assert not torch.allclose(twice[0], twice[1])


def _assert_same_result(a, b):
    assert a.keys() == b.keys()
    for key in a:
        if key == "sample_ms":
            continue
        va, vb = a[key], b[key]
        if key == "per_text":
            assert [r["text"] for r in va] == [r["text"] for r in vb]
            for ra, rb in zip(va, vb):
                for col in ra:
                    if isinstance(ra[col], float):
                        assert math.isclose(ra[col], rb[col], rel_tol=1e-6, abs_tol=1e-9), (ra["text"], col)
                    else:
                        assert ra[col] == rb[col]
        elif isinstance(va, dict):
            assert va.keys() == vb.keys(), key
            for col in va:
                if va[col] is None:
                    assert vb[col] is None
                else:
                    assert math.isclose(va[col], vb[col], rel_tol=1e-6, abs_tol=1e-9), (key, col)
        elif isinstance(va, float):
            assert math.isclose(va, vb, rel_tol=1e-6, abs_tol=1e-12), key
        else:
            assert va == vb, key


@pytest.mark.parametrize("method,task", [("ddpm", "waving"), ("mmfp", "toy2d"), ("tcvae", "pouring")])
def test_batched_protocol_equals_per_text_loop(tiny, encoder, method, task):
    """Same seed, every grouping of the texts (one per call, a few per call, all in one call): same metrics."""
    model, data = _model(tiny, encoder, method, task)
    items = protocol_texts(data)
    if task == "pouring":  # its IK column is slow; a seen text of every level and their paraphrases suffice
        seen = [t for t in items if t.group == "seen"]
        keep = {seen[0].text, seen[len(seen) // 2].text, seen[-1].text}
        items = [t for t in seen if t.text in keep] + [t for t in items if t.group == "robust"][:6]
    n = 6
    loop = evaluate(model, data, tiny, items, n_samples=n, progress=False, batch_samples=0).to_json()
    few = evaluate(model, data, tiny, items, n_samples=n, progress=False, batch_samples=3 * n).to_json()
    one = evaluate(model, data, tiny, items, n_samples=n, progress=False, batch_samples=10_000).to_json()
    _assert_same_result(loop, few)
    _assert_same_result(loop, one)
    other_seed = evaluate(model, data, tiny, items, n_samples=n, seed=7, progress=False, batch_samples=0).to_json()
    assert other_seed["per_text"][0]["mmd"] != loop["per_text"][0]["mmd"]


def test_classifier_scores_many_texts_in_one_pass(tiny, pouring):
    from mmfp.evaluation.classifiers import ClassifierScorer

    data = tasks.load("pouring", tiny)
    scorer = data.task.scorer(data)
    assert isinstance(scorer, ClassifierScorer)
    xs = [data.trajectories[:3], data.trajectories[3:7], data.trajectories[7:]]
    attrs = [dict(data.texts[k].attributes) for k in (0, len(data.texts) // 2, -1)]
    many = scorer.correct_many(xs, attrs)
    for x, a, got in zip(xs, attrs, many):
        alone = scorer.correct(x, a)
        assert alone.keys() == got.keys()
        for col in alone:
            assert (alone[col] == got[col]).all()


def test_text_groups_cover_every_text_once():
    assert [list(g) for g in text_groups(5, 100, 250)] == [[0, 1], [2, 3], [4]]
    assert [list(g) for g in text_groups(3, 100, 0)] == [[0], [1], [2]]
    assert [list(g) for g in text_groups(3, 100, 50)] == [[0], [1], [2]]  # at least one text per call


def test_text_streams_draw_per_text_blocks():
    streams = noise.TextStreams.seeded([3, 4], 2)
    x = noise.randn((4, 5), streams)
    torch.testing.assert_close(x[:2], torch.randn((2, 5), generator=torch.Generator().manual_seed(3)), rtol=0, atol=0)
    torch.testing.assert_close(x[2:], torch.randn((2, 5), generator=torch.Generator().manual_seed(4)), rtol=0, atol=0)
    big = noise.randn((6, 7, 50), noise.TextStreams.seeded([5, 6, 7], 2))  # long blocks: torch's vectorised draw
    for k, seed in enumerate([5, 6, 7]):
        assert torch.equal(big[2 * k:2 * k + 2], torch.randn((2, 7, 50), generator=torch.Generator().manual_seed(seed)))
    w = torch.tensor([0.2, 0.3, 0.5], dtype=torch.float64)
    idx = noise.multinomial(w, 4, noise.TextStreams.seeded([3, 4], 2))
    expect = torch.multinomial(w, 2, replacement=True, generator=torch.Generator().manual_seed(4))
    assert torch.equal(idx[2:], expect)
    with pytest.raises(MMFPError, match="does not match 2 texts x 2 samples"):
        noise.randn((3, 5), streams)
