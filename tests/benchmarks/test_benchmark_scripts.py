"""The non-timing logic of benchmarks/limits.py and benchmarks/scaling.py: time resampling, demo replication,
log-log slopes, FLOP counting of a training step, the optimiser lookup and the gap selection."""

from __future__ import annotations

from types import ModuleType

import pytest
import torch

from mmfp.core.geometry import so3_exp
from mmfp.tasks.base import TaskData, TextSpec, annotate

from _scripts import load_script


@pytest.fixture(scope="module")
def limits() -> ModuleType:
    return load_script("limits")


@pytest.fixture(scope="module")
def scaling() -> ModuleType:
    return load_script("scaling")


def _se3_trajectories(n: int, T: int, seed: int = 0) -> torch.Tensor:
    """(n, T, 4, 4) smooth random poses."""
    g = torch.Generator().manual_seed(seed)
    t = torch.linspace(0, 1, T)[None, :, None]
    w = torch.randn(n, 1, 3, generator=g) * t * 2.0 + torch.randn(n, 1, 3, generator=g) * 0.3
    x = torch.zeros(n, T, 4, 4)
    x[..., :3, :3] = so3_exp(w)
    x[..., :3, 3] = torch.randn(n, 1, 3, generator=g) + t * torch.randn(n, 1, 3, generator=g)
    x[..., 3, 3] = 1.0
    return x


def _task_data(x: torch.Tensor, space: str) -> TaskData:
    attributes = [{"c": "a"}, {"c": "b"}, {"c": "a"}][: x.shape[0]]
    texts = [TextSpec("any", {}), TextSpec("an a", {"c": "a"}), TextSpec("a b", {"c": "b"})]
    return TaskData(name="synthetic", trajectories=x, annotations=annotate(attributes, texts), attributes=attributes,
                    attribute_values={"c": ["a", "b"]}, texts=texts, paraphrases_train={}, paraphrases_heldout={},
                    space=space)


# ---- time resampling -----------------------------------------------------------------------------------------
def test_resample_rn_is_exact_on_linear_motion(scaling):
    T, T_new = 11, 37
    s = torch.linspace(0, 1, T, dtype=torch.float64)
    a, b = torch.randn(4, 1, 3, dtype=torch.float64), torch.randn(4, 1, 3, dtype=torch.float64)
    x = (a + b * s[None, :, None]).float()
    y = scaling.resample_time(x, T_new, "R3")
    assert y.shape == (4, T_new, 3)
    s_new = torch.linspace(0, 1, T_new, dtype=torch.float64)
    torch.testing.assert_close(y, (a + b * s_new[None, :, None]).float(), atol=1e-5, rtol=0)
    assert torch.equal(y[:, 0], x[:, 0]) and torch.equal(y[:, -1], x[:, -1])


def test_resample_se3_keeps_valid_rotations_and_original_steps(scaling):
    T = 9
    x = _se3_trajectories(3, T)
    y = scaling.resample_time(x, 2 * T - 1, "SE3")  # every other new step is an original one
    assert y.shape == (3, 2 * T - 1, 4, 4)
    R = y[..., :3, :3]
    eye = torch.eye(3).expand_as(R)
    torch.testing.assert_close(R.transpose(-1, -2) @ R, eye, atol=1e-5, rtol=0)
    torch.testing.assert_close(torch.linalg.det(R), torch.ones(R.shape[:-2]), atol=1e-5, rtol=0)
    torch.testing.assert_close(y[:, ::2], x, atol=1e-5, rtol=0)
    torch.testing.assert_close(y[..., 3, :], torch.tensor([0.0, 0.0, 0.0, 1.0]).expand(3, 2 * T - 1, 4))
    # a new step lies between its neighbours: the geodesic midpoint is equally far from both in angle
    from mmfp.core.geometry import so3_log

    left = so3_log(x[:, :-1, :3, :3].transpose(-1, -2) @ R[:, 1::2]).norm(dim=-1)
    right = so3_log(R[:, 1::2].transpose(-1, -2) @ x[:, 1:, :3, :3]).norm(dim=-1)
    torch.testing.assert_close(left, right, atol=1e-4, rtol=0)


def test_resample_task_follows_the_new_horizon(scaling):
    data = _task_data(torch.randn(3, 10, 2), "R2")
    out = scaling.resample_task(data, 25)
    assert out.horizon == 25 and out.annotations == data.annotations and data.horizon == 10


# ---- demo replication ----------------------------------------------------------------------------------------
@pytest.mark.parametrize("space", ["R2", "SE3"])
def test_replicate_demos_keeps_annotations_and_attributes_consistent(scaling, space):
    x = torch.randn(3, 6, 2) if space == "R2" else _se3_trajectories(3, 6)
    data = _task_data(x, space)
    out = scaling.replicate_demos(data, 8, noise=0.05)
    assert out.n_demos == 8 and len(out.attributes) == 8
    assert out.attributes == [data.attributes[k % 3] for k in range(8)]
    assert sorted(out.annotations) == sorted(annotate(out.attributes, data.texts))
    assert torch.equal(out.trajectories[:3], x)  # the originals are kept as they are
    copies, sources = out.trajectories[3:], x[torch.arange(3, 8) % 3]
    assert not torch.equal(copies, sources)  # jittered
    assert (copies - sources).abs().max() < 1.0
    if space == "SE3":  # only translations are jittered
        assert torch.equal(copies[..., :3, :3], sources[..., :3, :3])
        assert torch.equal(copies[..., 3, :], sources[..., 3, :])
    fewer = scaling.replicate_demos(data, 2)
    assert torch.equal(fewer.trajectories, x[:2]) and {i for i, _, _ in fewer.annotations} == {0, 1}


# ---- slopes --------------------------------------------------------------------------------------------------
@pytest.mark.parametrize("k", [0.5, 1.0, 1.5, 2.0])
def test_loglog_slope_is_exact_on_power_laws(scaling, k):
    sizes = [10, 100, 1000, 5000]
    assert scaling.loglog_slope(sizes, [3.7e-4 * n**k for n in sizes]) == pytest.approx(k, abs=1e-12)


def test_series_flags_only_worse_than_linear(scaling):
    quadratic = scaling.Series("N", "t", "m", "w", [10, 100, 1000], [1e-4 * n**2 for n in (10, 100, 1000)])
    linear = scaling.Series("N", "t", "m", "w", [10, 100, 1000], [1e-4 * n for n in (10, 100, 1000)])
    assert quadratic.flagged() and not linear.flagged()
    assert quadratic.last_slope() == pytest.approx(2.0)
    assert "worse than linear" in scaling.axis_table([quadratic, linear]).splitlines()[2]
    assert "worse than linear" not in scaling.axis_table([quadratic, linear]).splitlines()[3]


def test_loglog_slope_refuses_too_few_points(scaling):
    with pytest.raises(ValueError):
        scaling.loglog_slope([10], [1.0])


# ---- FLOP counting of a training step ------------------------------------------------------------------------
class _TinyMLP:
    """Built lazily (LossModule imports Lightning)."""

    @staticmethod
    def make(d_in: int, d_hidden: int, d_out: int):
        from mmfp.methods.base import LossModule, MethodConfig, TaskSpec

        class TinyMLP(LossModule):
            def __init__(self) -> None:
                super().__init__(MethodConfig(steps=10), TaskSpec("tiny", "R1", 1, (1,), 0))
                self.net = torch.nn.Sequential(torch.nn.Linear(d_in, d_hidden), torch.nn.ReLU(),
                                               torch.nn.Linear(d_hidden, d_out))

            def compute_loss(self, batch):
                loss = ((self.net(batch["x"]) - batch["y"]) ** 2).mean()
                return loss, {}

        return TinyMLP()


@pytest.mark.parametrize("input_grad", [True, False])
def test_train_step_flops_match_the_hand_count(limits, input_grad):
    B, d_in, d_hidden, d_out = 5, 8, 16, 4
    model = _TinyMLP.make(d_in, d_hidden, d_out)
    batch = {"x": torch.randn(B, d_in, requires_grad=input_grad), "y": torch.randn(B, d_out)}
    step = limits.train_step_fn(model, batch)
    first, second = 2 * B * d_in * d_hidden, 2 * B * d_hidden * d_out  # 2 M K N per forward matmul
    # backward: grad of the weights and of the layer's input (2 matmuls each); the first layer's input grad
    # is computed only when the input needs it
    expected = 3 * (first + second) if input_grad else 2 * first + 3 * second
    assert limits.count_flops(step) == expected
    before = [p.detach().clone() for p in model.parameters()]
    step()
    assert any(not torch.equal(a, b) for a, b in zip(before, model.parameters()))  # the optimiser stepped


def test_count_flops_counts_only_what_runs(limits):
    a, b = torch.randn(7, 11), torch.randn(11, 3)
    assert limits.count_flops(lambda: a @ b) == 2 * 7 * 11 * 3
    assert limits.count_flops(lambda: a + 1) == 0


def test_optimiser_of_accepts_the_lightning_return_forms(limits):
    model = _TinyMLP.make(2, 3, 1)
    opt = torch.optim.SGD(model.parameters(), lr=0.1)
    for form in (opt, {"optimizer": opt}, [opt], ([opt], []), [{"optimizer": opt}]):
        model.configure_optimizers = lambda form=form: form
        assert limits.optimiser_of(model) is opt
    model.configure_optimizers = lambda: None
    with pytest.raises(TypeError):
        limits.optimiser_of(model)


def test_biggest_gaps_are_the_long_rows_furthest_from_the_limit(limits):
    Row = limits.Row
    rows = [Row("t", "fast", "x", 0.001, 10**9), Row("t", "slow", "x", 0.1, 10**9),
            Row("t", "short", "x", 0.002, 10**6), Row("t", "mid", "x", 0.05, 10**9)]
    gaps = limits.biggest_gaps(rows, limit_gflops=100.0, k=2, min_ms=3.0)
    assert [r.method for r in gaps] == ["slow", "mid"]
    assert rows[1].fraction(100.0) == pytest.approx(0.1)
    assert "10.0 % of the fp32 limit" in limits.gap_lines(gaps, 100.0)[0]
