"""The per-zone revisit rule and the priority scheduler on hand-made cost tables."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from fare_patrol.planner.metrics import cell_revisit_periods
from fare_patrol.planner.priority import ZoneDemand, schedule_visits, score_sequence
from fare_patrol.planner.visibility import Window
from fare_patrol.planner.zone_metrics import ZoneSightings, compress, zone_periods, zone_sightings


def _line_costs(positions_m: list[float], v_mps: float = 1.0) -> np.ndarray:
    x = np.asarray(positions_m, dtype=float)
    return np.abs(x[:, None] - x[None, :]) / v_mps


def _demand(name: str, deadline: float | None, seen_by: list[list[int]], stops: int) -> ZoneDemand:
    """``seen_by[u]``: the stops that see unit ``u``."""
    per_kind = [
        np.array(sorted(u for u, s in enumerate(seen_by) if k in s), dtype=np.intp)
        for k in range(stops)
    ]
    return ZoneDemand(
        name, deadline, 1.0, ZoneSightings(tuple(per_kind), np.ones(len(seen_by), np.int64))
    )


def test_zone_periods_match_the_metrics_rule_with_repeated_visits() -> None:
    rng = np.random.default_rng(3)
    shape = (6, 7)
    stops = [Window(0, 0, rng.random(shape) < 0.3) for _ in range(4)]
    cells = rng.random(shape) < 0.7
    sightings = zone_sightings(cells, stops)
    for sequence in ([0, 1, 2, 3], [0, 2, 1, 2, 3, 2], [3, 1, 3, 0, 3, 2, 3]):
        legs = rng.uniform(5.0, 30.0, len(sequence))
        times = np.concatenate(([0.0], np.cumsum(legs[:-1])))
        period = float(legs.sum())
        ours = zone_periods(sightings, sequence, times, period)
        reference = cell_revisit_periods([stops[s] for s in sequence], times, period, shape)
        expected = reference[cells]
        assert np.array_equal(np.isnan(ours), np.isnan(expected))
        assert np.allclose(ours[~np.isnan(ours)], expected[~np.isnan(expected)])
        classes, member = compress(sightings)
        per_class = zone_periods(classes, sequence, times, period)
        assert np.allclose(np.nan_to_num(per_class[member], nan=-1), np.nan_to_num(ours, nan=-1))
        assert int(classes.counts.sum()) == int(cells.sum())


def test_hand_computed_periods() -> None:
    # units: 0 seen by stop 0, 1 by stops 0 and 2, 2 by nobody
    demand = _demand("z", None, [[0], [0, 2], []], 3)
    periods = zone_periods(demand.sightings, [0, 1, 2], [0.0, 10.0, 25.0], 40.0)
    assert periods[0] == 40.0  # seen once per cycle
    assert periods[1] == 25.0  # 0 -> 25 is 25 s, 25 -> 40 + 0 is 15 s
    assert np.isnan(periods[2])


def test_deadline_met_by_repeating_the_hot_stop() -> None:
    # a hub (stop 0) between two wings; the hot place is seen only from the hub
    positions = [0.0, -40.0, -60.0, 40.0, 60.0]
    edge = _line_costs(positions)
    base = [0, 1, 2, 3, 4]  # hub, west, far west, east, far east: 0-40-60-..: 240 s
    hot = _demand("hot", 130.0, [[0]], 5)
    plain = score_sequence(edge, [hot], base)
    assert plain[2] == pytest.approx(240.0) and plain[0] > 0.0
    schedule = schedule_visits(edge, [hot], base)
    assert schedule.excess == 0.0
    assert schedule.sequence[0] == 0
    assert schedule.sequence.count(0) == 2  # the hub twice: two petals of 120 s
    assert schedule.period_s == pytest.approx(240.0)
    assert schedule.worst_s[0] == pytest.approx(120.0)
    for a, b in itertools.pairwise([*schedule.sequence, schedule.sequence[0]]):
        assert a != b  # never a leg from a stop to itself


def test_infeasible_deadline_reports_the_least_lateness() -> None:
    # stops on a line; the hot place is seen from the west end only. Any cycle that visits
    # the east end leaves the west end for at least the round trip: 2 * 30 s.
    edge = _line_costs([0.0, 10.0, 20.0, 30.0])
    hot = _demand("hot", 20.0, [[0]], 4)
    schedule = schedule_visits(edge, [hot], [0, 1, 2, 3])
    assert schedule.worst_s[0] == pytest.approx(60.0)
    assert schedule.excess == pytest.approx(60.0 / 20.0 - 1.0)
    assert schedule.period_s == pytest.approx(60.0)  # no useless visit was added
    assert "no further visit lowers the lateness" in schedule.stop_reason


def test_zone_without_deadline_keeps_the_plain_loop() -> None:
    edge = _line_costs([0.0, 10.0, 20.0])
    normal = _demand("normal", None, [[1]], 3)
    schedule = schedule_visits(edge, [normal], [0, 1, 2])
    assert schedule.sequence == (0, 1, 2)
    assert schedule.inserted == 0


def test_two_zones_share_the_cycle() -> None:
    # two hot stops at the ends of a line with a middle: both need sightings every 50 s
    edge = _line_costs([0.0, 10.0, 20.0, 30.0, 40.0])
    west = _demand("west", 85.0, [[0]], 5)
    east = _demand("east", 85.0, [[4]], 5)
    schedule = schedule_visits(edge, [west, east], [0, 1, 2, 3, 4])
    # the plain out-and-back loop is 80 s: both met without extra visits
    assert schedule.excess == 0.0 and schedule.period_s == pytest.approx(80.0)
    tight = schedule_visits(
        edge, [_demand("west", 40.0, [[0]], 5), _demand("east", 40.0, [[4]], 5)], [0, 1, 2, 3, 4]
    )
    # 40 s is impossible for both (any cycle through both ends is >= 80 s): lateness 2 each
    assert tight.worst_s[0] == pytest.approx(80.0) and tight.worst_s[1] == pytest.approx(80.0)


def test_metrics_cell_periods_by_hand_with_a_repeated_stop() -> None:
    # stop A sees the cell; the loop is A, B, A (times 0, 10, 25; period 40): gaps 25 and 15
    a = Window(0, 0, np.array([[True]]))
    b = Window(0, 0, np.array([[False]]))
    periods = cell_revisit_periods([a, b, a], [0.0, 10.0, 25.0], 40.0, (1, 1))
    assert periods[0, 0] == 25.0
