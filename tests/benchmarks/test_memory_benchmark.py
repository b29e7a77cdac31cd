"""benchmarks/memory.py: reading peak RSS, parsing a child's result, the output-size arithmetic, the table rows."""

from __future__ import annotations

import math

import pytest

from _scripts import load_script

memory = load_script("memory")


def test_output_size_arithmetic():
    # 10,000 x T x prod(Q) float32 values
    assert memory.output_mib(10_000, 201, (2,)) == pytest.approx(10_000 * 201 * 2 * 4 / 2**20)
    assert memory.output_mib(10_000, 480, (4, 4)) == pytest.approx(10_000 * 480 * 16 * 4 / 2**20)
    assert memory.output_mib(4096, 480, (4, 4)) == pytest.approx(120.0)


def test_maxrss_units():
    assert memory.maxrss_to_mib(2048, "linux") == 2.0  # KiB
    assert memory.maxrss_to_mib(2 * 2**20, "darwin") == 2.0  # bytes


def test_rss_readings_are_positive():
    assert memory.peak_rss_mib() > 0
    assert 0 < memory.current_rss_mib() <= memory.peak_rss_mib() * 1.05 + 1


def test_parse_child_output():
    out = "noise\nMEMORY_RESULT {\"what\": \"a\", \"peak_mib\": 2.5}\nmore noise\nMEMORY_RESULT {\"what\": \"b\"}\n"
    assert memory.parse_child_output(out) == [{"what": "a", "peak_mib": 2.5}, {"what": "b"}]
    with pytest.raises(ValueError):
        memory.parse_child_output("no result here\n")


def test_measurement_row_and_failed_row():
    m = memory.Measurement("toy2d", "x", peak_mib=700.4, load_mib=600.2, load_peak_mib=610.0, output_mib=15.33)
    assert m.increment_mib == pytest.approx(100.2)
    assert m.row()[2:7] == [700, 600, 100, 610, 15.3]
    failed = memory.Measurement("toy2d", "y", math.nan, math.nan, math.nan, note="failed: boom")
    assert failed.row()[2:7] == ["", "", "", "", ""]


def test_child_peak_grows_with_a_big_tensor():
    (small,) = memory.run_child(["alloc", "1"], timeout_s=120)
    (big,) = memory.run_child(["alloc", "768"], timeout_s=120)
    assert small["peak_mib"] > 0 and big["load_mib"] > 0
    assert big["peak_mib"] - big["load_mib"] >= 700  # 768 MiB touched
    # (absolute peaks are not compared: the imports' own transient peak varies by hundreds of MiB between children)
    assert big["output_mib"] == pytest.approx(768)
