"""The frozen Sentence-BERT encoder (real all-MiniLM-L6-v2, offline)."""

from __future__ import annotations

import pytest
import torch

from mmfp.errors import MMFPError
from mmfp.text.encoder import TextEncoder


@pytest.fixture(scope="module")
def encoder(tmp_path_factory):
    return TextEncoder(cache_dir=tmp_path_factory.mktemp("textcache"))


def test_dim_and_one_encoding_for_repeated_text(encoder):
    before = encoder.n_model_calls
    v = encoder.encode(["Give me some water, please."] * 100)
    assert v.shape == (100, 384)
    assert encoder.n_model_calls - before == 1
    assert torch.equal(v[0], v[99])


def test_disk_cache_is_reused(encoder):
    encoder.encode(["Wave toward the left."])
    fresh = TextEncoder(cache_dir=encoder.cache_dir.parent)
    v = fresh.encode(["Wave toward the left."])
    assert fresh.n_model_calls == 0
    assert torch.allclose(v, encoder.encode(["Wave toward the left."]))


def test_paraphrase_closer_than_other_attribute(encoder):
    anchor, para, other = encoder.encode(
        [
            "Give me some water, please, and pour it from the left side.",
            "Please pour me some water from the left side.",
            "Please pour me some wine from the right side.",
        ]
    )
    cos = torch.nn.functional.cosine_similarity
    # the "other" sentence shares the paraphrase's wording and differs in both attributes
    assert cos(anchor, para, dim=0) > cos(anchor, other, dim=0) + 0.05
    # MiniLM is sensitive to wording: a template-identical sentence with other attributes can be
    # closer than a reworded paraphrase. This is why h is trained with paraphrases (gamma term).
    a, reworded, same_template = encoder.encode(
        ["Give me some water, please.", "Could I have a glass of water?", "Give me some wine, please."]
    )
    assert cos(a, reworded, dim=0) < cos(a, same_template, dim=0)


@pytest.mark.parametrize("bad", ["", "   ", "\n\t"])
def test_empty_text_is_an_error(encoder, bad):
    with pytest.raises(MMFPError, match="empty text"):
        encoder.encode([bad])


def test_long_text_truncated_with_warning(encoder):
    with pytest.warns(UserWarning, match="truncated"):
        v = encoder.encode(["pour " * 400])
    assert torch.isfinite(v).all()


def test_non_ascii_text(encoder):
    v = encoder.encode(["Gießen Sie mir bitte Wein ein 🍷", "注いでください"])
    assert v.shape == (2, 384) and torch.isfinite(v).all()


def test_width_is_read_from_the_folder_without_loading_the_weights(tmp_path):
    """``dim`` comes from the folder's Pooling config where the modules keep that width; otherwise ``None`` (the
    loaded model decides)."""
    import json

    from mmfp.text.encoder import _load_model, folder_embedding_dim

    enc = TextEncoder()
    _load_model.cache_clear()
    assert enc.dim == folder_embedding_dim(enc.model_path) == 384
    assert _load_model.cache_info().currsize == 0  # no model was loaded for the width

    def folder(modules: list[str], modes: dict[str, bool]):
        f = tmp_path / f"m{len(list(tmp_path.iterdir()))}"
        (f / "1_Pooling").mkdir(parents=True)
        (f / "modules.json").write_text(json.dumps(
            [{"idx": i, "name": str(i), "path": "1_Pooling" if m == "Pooling" else f"{i}_{m}",
              "type": f"sentence_transformers.models.{m}"} for i, m in enumerate(modules)]))
        (f / "1_Pooling" / "config.json").write_text(json.dumps({"word_embedding_dimension": 768, **modes}))
        return str(f)

    mean = {"pooling_mode_mean_tokens": True, "pooling_mode_max_tokens": False}
    assert folder_embedding_dim(folder(["Transformer", "Pooling", "Normalize"], mean)) == 768
    assert folder_embedding_dim(folder(["Transformer", "Pooling", "Dense"], mean)) is None  # a Dense layer
    both = {"pooling_mode_mean_tokens": True, "pooling_mode_max_tokens": True}  # concatenated: 2 x 768
    assert folder_embedding_dim(folder(["Transformer", "Pooling"], both)) is None
    assert folder_embedding_dim(str(tmp_path / "missing")) is None


def test_a_vector_does_not_depend_on_the_texts_encoded_with_it():
    """Padded batches change a text's vector at float rounding; the encoder's vectors are each text's own."""
    texts = ["Wave.", "Pour me some water from the left.", "Pour it gently, please, from the right side of the table.",
             "Go through the upper gap.", "Please pour me some wine.", "Wave to the very right with a big motion.",
             "Pour water.", "Take the lower passage, then the goal."] * 3
    texts = [f"{t} ({k})" for k, t in enumerate(texts)]  # 24 distinct texts of several token counts
    together = TextEncoder(cache_dir=None, batch_size=5).encode(texts)
    alone = torch.cat([TextEncoder(cache_dir=None).encode([t]) for t in texts])
    shuffled_order = list(reversed(texts))
    other = TextEncoder(cache_dir=None, batch_size=64).encode(shuffled_order).flip(0)
    assert torch.equal(together, alone)
    assert torch.equal(together, other)
    threads = torch.get_num_threads()
    torch.set_num_threads(2)  # the encoder computes on one thread whatever the caller's setting
    try:
        assert torch.equal(TextEncoder(cache_dir=None).encode(texts), alone)
    finally:
        torch.set_num_threads(threads)


def test_batch_size_takes_numpy_integers_and_refuses_numpy_bools(tmp_path):
    """A library caller's NumPy integer is a batch size like a plain int; a NumPy bool is not one."""
    import numpy as np

    enc = TextEncoder(cache_dir=tmp_path, batch_size=np.int64(8))
    assert enc.batch_size == 8 and type(enc.batch_size) is int
    for bad in (np.bool_(True), np.int32(0), np.float64(4.0)):
        with pytest.raises(MMFPError, match="text.batch_size"):
            TextEncoder(cache_dir=tmp_path, batch_size=bad)
