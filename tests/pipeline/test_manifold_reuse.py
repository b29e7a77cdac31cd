"""A trained manifold is reused only where training it again would give the same one: same params, seed,
demonstrations and code (a workspace's MLflow store must not hand back a manifold a clean clone would not train)."""

from __future__ import annotations

import dataclasses

from mmfp import tasks
from mmfp.config import load_params
from mmfp.pipeline import code_deps, runner, tracking


def test_reused_only_for_the_same_code_and_data(tiny_params, monkeypatch, tmp_path):
    params = load_params(tiny_params)
    tracking.setup(params)
    data = tasks.load("toy2d", params)
    _, first = runner.get_or_train_manifold(params, data, 0, progress=False)
    _, again = runner.get_or_train_manifold(params, data, 0, progress=False)
    assert again == first  # same params, seed, data and code: the finished run is reused

    real = code_deps.code_fingerprint
    with monkeypatch.context() as mp:  # as after an edit of the manifold's code
        mp.setattr(code_deps, "code_fingerprint", lambda *a, **k: {**real(*a, **k), "sha256": "0" * 64})
        _, new_code = runner.get_or_train_manifold(params, data, 0, progress=False)
    assert new_code != first

    other = dataclasses.replace(data, trajectories=data.trajectories * 1.01)  # other demos, same params
    _, new_data = runner.get_or_train_manifold(params, other, 0, progress=False)
    assert new_data not in (first, new_code)
    runs = tracking.find_runs(params, "toy2d", {"stage": "manifold"})
    assert len(runs) == 3 and len({r.data.tags["reuse_key"] for r in runs}) == 3

    out = tmp_path / "manifold.pt"  # a checkpoint file is reused under the same rule
    m, rid = runner.get_or_train_manifold(params, data, 0, progress=False, out=out)
    assert rid == first and m.meta["reuse_key"] == runner.manifold_reuse_key(params, data, 0)
    _, from_file = runner.get_or_train_manifold(params, data, 0, progress=False, out=out)
    assert from_file == first
    _, other_file = runner.get_or_train_manifold(params, other, 0, progress=False, out=out)
    assert other_file == new_data
