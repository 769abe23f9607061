"""The report's per-zone figures (``daemon.report.zones.zone_stats``) on hand-made arrays."""

from __future__ import annotations

from types import SimpleNamespace
from typing import Any

import numpy as np

from fare_patrol.daemon.report.zones import zone_stats


def _inputs() -> dict[str, Any]:
    shape = (4, 5)
    zone_cells = np.zeros(shape, dtype=bool)
    zone_cells[:, :4] = True  # 16 cells
    floor = np.ones(shape, dtype=bool)
    floor[0, 0] = False  # a wall cell inside the zone
    planned = np.zeros(shape, dtype=bool)
    planned[1:, :3] = True  # the waypoints see 9 of the zone's cells
    gaps = np.full(shape, 100.0)
    gaps[3, 2] = 250.0  # one planned place waited longest
    gaps[0, 3] = 5000.0  # glimpsed once on the way: not a planned place
    never = np.zeros(shape, dtype=bool)
    never[1, 0] = True  # a planned place the driven camera never saw
    zone = SimpleNamespace(name="hot", cells=zone_cells, revisit_deadline_s=200.0)
    plan = SimpleNamespace(
        plan_id="p1",
        zones=SimpleNamespace(zones=[SimpleNamespace(name="hot", worst_revisit_s=190.0)]),
    )
    return {
        "plan": plan,
        "zone_map": SimpleNamespace(zones=[zone]),
        "floor": floor,
        "planned_seen": planned,
        "worst_gap_s": gaps,
        "never_seen": never,
        "alerts": [],
        "end_s": 1000.0,
    }


def test_places_are_the_zone_floor_cells_the_plan_sees_as_the_daemon_counts_them() -> None:
    (stat,) = zone_stats(**_inputs(), quantile=1.0)
    assert (stat.places, stat.never_seen, stat.unplanned) == (9, 1, 16 - 1 - 9)
    # the glimpsed cell (5000 s) is not a place; the worst planned place is
    assert stat.max_s == 250.0 and stat.worst_s == 250.0
    assert stat.met is False and stat.planned_worst_s == 190.0


def test_the_robust_worst_leaves_out_the_few_places_at_the_edge_of_a_view() -> None:
    (stat,) = zone_stats(**_inputs(), quantile=0.8)
    assert stat.worst_s == 100.0 and stat.max_s == 250.0 and stat.met is True


def test_a_zoned_plan_labels_each_repeated_stop_once_in_the_pictures() -> None:
    from fare_patrol.daemon.report.pictures import stop_labels

    plan: Any = SimpleNamespace(
        zones=SimpleNamespace(stop_index=[0, 1, 1, 2, 1]), waypoints=[(0.0, 0.0, 0.0)] * 5
    )
    assert stop_labels(plan) == ["0", "1 x3", "", "3", ""]
    assert stop_labels(SimpleNamespace(zones=None, waypoints=[])) is None  # type: ignore[arg-type]
