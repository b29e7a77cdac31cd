"""Per-step work that does not change results: the logged curves and the frozen manifold's codes.

``LossModule.training_step`` calls ``self.log`` only on the steps Lightning's logger writes, and MMFP encodes the
(unchanging) training trajectories once per fit instead of every step. Both must leave the trained weights and
the logged values exactly as before."""

from __future__ import annotations

import copy

import pytest
import torch
from lightning.pytorch.loggers.logger import Logger

from mmfp import tasks
from mmfp.methods.base import LossModule
from mmfp.pipeline.runner import fit_manifold, fit_method


class RecordingLogger(Logger):
    """Keeps every (step, metrics) Lightning writes."""

    def __init__(self) -> None:
        super().__init__()
        self.records: list[tuple[int, dict[str, float]]] = []

    @property
    def name(self) -> str:
        return "recording"

    @property
    def version(self) -> str:
        return "0"

    def log_hyperparams(self, params, *args, **kwargs) -> None:
        pass

    def log_metrics(self, metrics, step=None) -> None:
        self.records.append((int(step), {k: float(v) for k, v in metrics.items() if k.startswith("train/")}))


def _params(tiny, steps: int, per_epoch: int) -> dict:
    p = copy.deepcopy(tiny)
    for method in ("fm", "mmfp"):
        p["methods"][method].setdefault("toy2d", {}).update(steps=steps, steps_per_epoch=per_epoch)
    return p


def _train(params, encoder, method, logger, manifold=None):
    data = tasks.load("toy2d", params)
    return fit_method(params, method, data, encoder, seed=0, manifold=manifold, logger=logger, progress=False)


@pytest.mark.parametrize("method", ["fm", "mmfp"])
def test_logging_only_written_steps_changes_nothing(tiny, encoder, method, monkeypatch):
    params = _params(tiny, steps=60, per_epoch=20)  # log_every_n_steps = min(50, 20) = 20
    data = tasks.load("toy2d", params)
    manifold = fit_manifold(params, data, seed=0, progress=False) if method == "mmfp" else None
    calls = {"n": 0}
    original_log = LossModule.log

    def counting_log(self, *args, **kwargs):
        calls["n"] += 1
        return original_log(self, *args, **kwargs)

    monkeypatch.setattr(LossModule, "log", counting_log)
    new_logger = RecordingLogger()
    new = _train(params, encoder, method, new_logger, copy.deepcopy(manifold))
    new_calls = calls["n"]

    calls["n"] = 0
    monkeypatch.setattr(LossModule, "_logger_writes_this_step", lambda self: True)  # every step, as before
    old_logger = RecordingLogger()
    old = _train(params, encoder, method, old_logger, copy.deepcopy(manifold))
    old_calls = calls["n"]

    for (k, a), (_, b) in zip(new.state_dict().items(), old.state_dict().items()):
        assert torch.equal(a, b), k
    new_train = [(s, m) for s, m in new_logger.records if m]
    old_train = [(s, m) for s, m in old_logger.records if m]
    assert [s for s, _ in new_train] == [19, 39, 59]
    assert new_train == old_train
    assert new_calls < old_calls / 10  # 3 logged steps of 60 (+ validation), not 60


def test_direct_training_step_logs(tiny, encoder):
    """Outside a trainer there is no logger connector: the step logs as before (no error)."""
    params = _params(tiny, steps=5, per_epoch=5)
    model = _train(params, encoder, "fm", None)
    model._trainer = None
    assert model._logger_writes_this_step() is True


def test_mmfp_codes_computed_once_per_tensor(tiny, encoder, monkeypatch):
    params = _params(tiny, steps=5, per_epoch=5)
    data = tasks.load("toy2d", params)
    model = _train(params, encoder, "mmfp", None, fit_manifold(params, data, seed=0, progress=False))
    x = data.trajectories.clone()
    expected = (model.manifold.encode(x) - model.z_mean) / model.z_std
    count = {"n": 0}
    encode = model.manifold.encode

    def counting_encode(t):
        count["n"] += 1
        return encode(t)

    monkeypatch.setattr(model.manifold, "encode", counting_encode)
    a = model.normalised_codes(x)
    b = model.normalised_codes(x)
    assert count["n"] == 1 and torch.equal(a, expected) and b is a
    x[0] += 1.0  # changed in place: encoded afresh
    c = model.normalised_codes(x)
    assert count["n"] == 2 and not torch.equal(c, a)
    model.normalised_codes(x.clone())  # another tensor with the same values
    assert count["n"] == 3
    y = x.clone()
    model.normalised_codes(y)
    model.train()  # a change of mode drops the cache (weights may have been loaded meanwhile)
    model.normalised_codes(y)
    assert count["n"] == 5
    model.eval()
