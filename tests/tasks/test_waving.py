"""The synthetic Panda waving data set: shapes, limits, rest at home, and visible attributes."""

from __future__ import annotations

import copy
import time
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("pinocchio")

from mmfp.config import load_params  # noqa: E402
from mmfp.errors import DataValidationError  # noqa: E402
from mmfp.tasks import waving  # noqa: E402

REPO = Path(__file__).resolve().parents[2]
# Franka Panda joint acceleration limits (rad/s^2, Franka datasheet; not in the URDF)
PANDA_ACCEL_LIMITS = np.array([15.0, 7.5, 10.0, 12.5, 15.0, 20.0, 20.0])


@pytest.fixture(scope="module")
def cfg() -> dict:
    return load_params(REPO / "params.yaml")["tasks"]["waving"]


@pytest.fixture(scope="module")
def data(cfg):
    return waving.generate_waving(cfg)


@pytest.fixture(scope="module")
def features(cfg, data):
    q, _ = data
    return waving.wave_features(q, waving.wave_window(cfg))


def _by(attrs, key, value):
    return [i for i, a in enumerate(attrs) if a[key] == value]


def test_model_and_limits():
    model = waving.panda_model()
    assert model.nq == 7
    assert waving.panda_urdf_path().is_file()
    lo, hi = waving.joint_limits()
    assert lo.shape == hi.shape == (7,) and np.all(lo < hi)
    assert np.all(waving.HOME_POSE > lo) and np.all(waving.HOME_POSE < hi)


def test_shapes_and_attributes(cfg, data):
    q, attrs = data
    n = len(waving.DIRECTIONS) * len(waving.STYLES) * cfg["n_per_setting"]
    assert q.shape == (n, cfg["T"], 7) == (30, 720, 7)
    assert q.dtype == np.float64 and np.isfinite(q).all()
    assert len(attrs) == n
    expected = [
        {"direction": d, "style": s} for d in waving.DIRECTIONS for s in waving.STYLES for _ in range(cfg["n_per_setting"])
    ]
    assert attrs == expected


def test_deterministic_and_seed_dependent(cfg, data):
    q, _ = data
    q_again, _ = waving.generate_waving(copy.deepcopy(cfg))
    np.testing.assert_array_equal(q, q_again)
    other = copy.deepcopy(cfg)
    other["seed"] = cfg["seed"] + 1
    q_other, _ = waving.generate_waving(other)
    assert np.abs(q - q_other).max() > 0.05
    assert waving.within_joint_limits(q_other, margin=cfg["limit_margin"]).all()


def test_inside_joint_limits(cfg, data):
    q, _ = data
    lo = np.asarray(waving.panda_model().lowerPositionLimit)
    hi = np.asarray(waving.panda_model().upperPositionLimit)
    m = cfg["limit_margin"]
    assert m > 0
    assert np.all(q >= lo + m) and np.all(q <= hi - m)
    assert waving.within_joint_limits(q, margin=m).all()
    assert waving.joint_limit_violation(q) is None


def test_limit_violation_is_named(cfg, data):
    q, _ = data
    bad = q.copy()
    bad[4, 100, 3] = 0.5  # joint 4's upper limit is about -0.07 rad
    msg = waving.joint_limit_violation(bad)
    assert msg is not None and "demo 4" in msg and "step 100" in msg and "panda_joint4" in msg
    assert not waving.within_joint_limits(bad)[4] and waving.within_joint_limits(bad)[[0, 5]].all()
    broken = copy.deepcopy(cfg)
    broken["raised_pose"] = list(cfg["raised_pose"])
    broken["raised_pose"][5] = 3.8  # joint 6 beyond its upper limit (3.75 rad)
    with pytest.raises(DataValidationError, match="demo .*step .*joint"):
        waving.generate_waving(broken)


def test_starts_and_ends_at_home_at_rest(cfg, data):
    q, _ = data
    home = np.asarray(cfg["home_pose"])
    np.testing.assert_allclose(waving.HOME_POSE, home)
    np.testing.assert_allclose(q[:, 0], np.broadcast_to(home, q[:, 0].shape), atol=1e-9)
    np.testing.assert_allclose(q[:, -1], np.broadcast_to(home, q[:, -1].shape), atol=1e-9)
    v = np.diff(q, axis=1)
    assert np.abs(v[:, :3]).max() < 1e-6 and np.abs(v[:, -3:]).max() < 1e-6
    # smooth and plausible: joint speeds within the Panda's velocity limits, small second differences
    dt = cfg["duration_s"] / (cfg["T"] - 1)
    speed = np.abs(v).max(axis=(0, 1)) / dt
    assert np.all(speed < np.asarray(waving.panda_model().velocityLimit)), speed
    accel = np.abs(np.diff(q, 2, axis=1)).max(axis=(0, 1)) / dt**2
    assert np.all(accel < PANDA_ACCEL_LIMITS), accel


def test_demos_of_a_setting_differ(cfg, data):
    q, attrs = data
    n = cfg["n_per_setting"]
    for k in range(0, len(q), n):
        a, b = q[k], q[k + 1]
        assert attrs[k] == attrs[k + 1]
        # not a copy plus noise: differences are large and smooth, not tiny or jagged
        diff = a - b
        assert np.abs(diff).max() > 0.1
        assert np.abs(np.diff(diff, axis=0)).max() < 0.1


def test_direction_visible_from_hand_bearing(data, features):
    _, attrs = data
    yaw = features["yaw_deg"]
    ranges = [(yaw[_by(attrs, "direction", d)].min(), yaw[_by(attrs, "direction", d)].max()) for d in waving.DIRECTIONS]
    means = [yaw[_by(attrs, "direction", d)].mean() for d in waving.DIRECTIONS]
    assert means[0] > 45 and abs(means[2]) < 10 and means[4] < -45
    for (lo_prev, _), (_, hi_next) in zip(ranges[:-1], ranges[1:]):
        assert lo_prev > hi_next + 10, f"direction bearings overlap: {ranges}"  # very left > left > ... > very right


def test_style_visible_from_wave_amplitude(data, features):
    _, attrs = data
    amp = features["amplitude_m"]
    for d in waving.DIRECTIONS:
        per = [amp[[i for i in _by(attrs, "direction", d) if attrs[i]["style"] == s]] for s in waving.STYLES]
        for bigger, smaller in zip(per[:-1], per[1:]):
            assert bigger.min() > 1.3 * smaller.max(), f"{d}: amplitudes not separated {per}"
    small = amp[_by(attrs, "style", "small")]
    assert small.min() > 0.02  # even a small wave moves the hand visibly
    # the hand is up (well above the home height) while waving
    assert features["height_m"].min() > 0.9


def test_fk_fast_and_shaped(data):
    q, _ = data
    t0 = time.perf_counter()
    ee = waving.end_effector_positions(q)
    assert time.perf_counter() - t0 < 3.0
    assert ee.shape == (30, 720, 3) and np.isfinite(ee).all()
    assert waving.end_effector_positions(q[0, 0]).shape == (3,)


def test_plot_writes_png(data, tmp_path):
    q, attrs = data
    out = tmp_path / "sub" / "waving.png"
    waving.plot_waving(q, attrs, out)
    assert out.is_file() and out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and out.stat().st_size > 10_000


@pytest.mark.parametrize("seed", [1, 2, 3, 4, 5])
def test_other_seeds_valid_and_separated(cfg, seed):
    c = copy.deepcopy(cfg)
    c["seed"] = seed
    q, attrs = waving.generate_waving(c)  # validates the joint limits itself
    f = waving.wave_features(q, waving.wave_window(c))
    yaw = [f["yaw_deg"][_by(attrs, "direction", d)] for d in waving.DIRECTIONS]
    assert all(a.min() > b.max() + 10 for a, b in zip(yaw[:-1], yaw[1:]))
    amp = [f["amplitude_m"][_by(attrs, "style", s)] for s in waving.STYLES]
    assert all(a.min() > 1.3 * b.max() for a, b in zip(amp[:-1], amp[1:]))
