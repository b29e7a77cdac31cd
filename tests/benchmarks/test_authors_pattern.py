"""benchmarks/authors_pattern.py re-implements the authors' sampling pattern faithfully: with guidance 1 its samples
are our Euler 10-step samples (same noise), and it does re-encode the text at every ODE step."""

from __future__ import annotations

import torch

from mmfp import tasks
from mmfp.pipeline.runner import fit_manifold, fit_method

from _scripts import load_script


def test_authors_pattern_equals_euler_and_reencodes_each_step(tiny, encoder, monkeypatch):
    authors = load_script("authors_pattern")
    data = tasks.load("toy2d", tiny)
    model = fit_method(tiny, "mmfp", data, encoder, seed=0, manifold=fit_manifold(tiny, data, seed=0, progress=False),
                       progress=False)
    text = data.texts[0].text
    model.flow.cfg.solver, model.flow.cfg.ode_steps = "euler", 10
    ours = model.sample([text], 6, torch.Generator().manual_seed(4))[0]
    st = model._text_encoder.model
    calls: list[int] = []
    real_encode = st.encode
    monkeypatch.setattr(st, "encode", lambda texts, *a, **k: calls.append(len(texts)) or real_encode(texts, *a, **k))
    theirs = authors.authors_sample(model, text, 6, torch.Generator().manual_seed(4))
    assert theirs.shape == ours.shape
    assert torch.allclose(theirs, ours, atol=1e-5), (theirs - ours).abs().max()
    assert calls == [6] * 20  # 10 Euler steps x (core text, text), 6 copies each
    other = authors.authors_sample(model, text, 6, torch.Generator().manual_seed(4), guidance=2.0)
    assert (other - ours).abs().max() > 1e-5  # guidance really mixes in the core text's velocity
