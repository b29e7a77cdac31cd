"""The study objective's smoothness term (mmfp.tuning.objective.scalarise)."""

import math
from types import SimpleNamespace

from mmfp.tuning.objective import scalarise


def result(jerk: float):
    return SimpleNamespace(mmd={"level 1": 0.1, "level 2": 0.3}, accuracy={"a": 0.9, "b": 0.7}, jerk=jerk)


def test_without_a_jerk_weight_the_objective_is_mmd_plus_error():
    assert math.isclose(scalarise(result(1.0)), 0.2 + 0.2)
    assert math.isclose(scalarise(result(1.0), 0.0, 1e-3), 0.4)


def test_jerk_term_is_weight_times_log10_of_the_ratio_to_the_demonstrations():
    assert math.isclose(scalarise(result(1e-3), 0.2, 1e-5), 0.4 + 0.2 * 2)
    smoother, rougher = scalarise(result(2e-5), 0.2, 1e-5), scalarise(result(4e-5), 0.2, 1e-5)
    assert smoother < rougher
    assert math.isclose(scalarise(result(float("nan")), 0.2, 1e-5), 0.4)  # no jerk measured: no term
