"""planner.figures: the one tick rule and the one duration format every picture and table uses."""

from __future__ import annotations

import math

import pytest

from fare_patrol.planner.figures import format_duration, format_tick, nice_step, nice_ticks


@pytest.mark.parametrize(
    "span, count, step", [(10.0, 5, 2.0), (1.0, 4, 0.25), (700.0, 6, 200.0), (3.0, 6, 0.5)]
)
def test_nice_step_is_1_2_2_5_5_times_a_power_of_ten(span: float, count: int, step: float) -> None:
    assert nice_step(span, count) == pytest.approx(step)


def test_nice_ticks_cover_the_range_with_round_values() -> None:
    assert nice_ticks(0.0, 10.0, 5) == [0.0, 2.0, 4.0, 6.0, 8.0, 10.0]
    assert nice_ticks(13.0, 47.0, 4) == [20.0, 30.0, 40.0]
    assert nice_ticks(5.0, 5.0) == [5.0] and nice_ticks(0.0, math.inf) == [0.0]
    assert format_tick(0.25, 0.25) == "0.25" and format_tick(200.0, 200.0) == "200"
    assert format_tick(7.5, 2.5) == "7.5" and format_tick(0.5, 0.5) == "0.5"


@pytest.mark.parametrize(
    "value, decimals, text",
    [
        (12.345, 1, "12.3 s"),
        (119.9, 0, "120 s"),
        (150.0, 1, "2.5 min"),
        (5400.0, 1, "1.50 h"),
        (5400.0, 0, "1.5 h"),
        (-200.0, 1, "-3.3 min"),
    ],
)
def test_format_duration_switches_units_at_two_minutes_and_an_hour(
    value: float, decimals: int, text: str
) -> None:
    assert format_duration(value, decimals) == text


def test_format_duration_marks_missing_values() -> None:
    assert format_duration(None) == "-" and format_duration(math.nan, missing="–") == "–"
