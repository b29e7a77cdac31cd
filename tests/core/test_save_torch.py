"""Checkpoints have the same bytes for the same content, whatever their file name (DVC compares bytes)."""

from __future__ import annotations

import torch

from mmfp.core.files import save_torch


def test_same_object_same_bytes_under_any_name(tmp_path):
    blob = {"state_dict": {"w": torch.arange(12.0).reshape(3, 4)}, "meta": {"seed": 0}}
    a = save_torch(blob, tmp_path / "a" / "seed0.pt")
    b = save_torch(blob, tmp_path / "other-name.pt")
    assert a.read_bytes() == b.read_bytes()
    back = torch.load(a, weights_only=True)
    assert torch.equal(back["state_dict"]["w"], blob["state_dict"]["w"]) and back["meta"] == {"seed": 0}
    assert sorted(p.name for p in (tmp_path / "a").iterdir()) == ["seed0.pt"]  # no temporary file left
