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


def test_bytes_do_not_depend_on_which_strings_are_one_object(tmp_path):
    """Equal content, equal bytes: strings that are literals of the code (one interned object each) and the same
    strings built at run time or unpickled from a checkpoint (separate objects) pickle alike."""
    def blob(method: str, name: str) -> dict:
        return {"method": name, "state_dict": {"w": torch.arange(3.0)},
                "meta": {method: name, "stage_hash": "".join(["0ef1", "deb35abe"]), "params": [1, (2, 3)]}}

    literal = save_torch(blob("method", "manifold"), tmp_path / "literal.pt")
    built = save_torch(blob("".join(["meth", "od"]), "".join(["mani", "fold"])), tmp_path / "built.pt")
    assert built.read_bytes() == literal.read_bytes()
    again = save_torch(torch.load(literal, weights_only=True), tmp_path / "again.pt")  # loaded, saved again
    assert again.read_bytes() == literal.read_bytes()
