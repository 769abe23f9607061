"""daemon.plans: the one plan -> PlanMessage builder (publisher, recorder and report)."""

from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import yaml

from fare_patrol.daemon.plans import METRIC_NAMES, plan_message, zone_map_of
from fare_patrol.daemon.protocol import PlanMessage
from fare_patrol.planner.pipeline import plan_patrol
from fare_patrol.planner.types import PlanOptions, PlanWarning, SensorModel
from fare_patrol.planner.zones_file import load_zones
from tests.helpers.maps import room_grid


def test_the_message_carries_the_plan_and_only_finite_metrics() -> None:
    grid = room_grid()
    plan = plan_patrol(
        grid, PlanOptions(sensor=SensorModel.from_degrees(90.0, 2.5), time_budget_s=0.2)
    )
    message = plan_message(plan, "p1", "r1", "abc", -1.0)
    assert message.stamp_s == 0.0 and message.map_sha256 == "abc"
    assert [(w.x_m, w.y_m, w.yaw_rad) for w in message.waypoints] == [
        (w.x_m, w.y_m, w.yaw_rad) for w in plan.waypoints
    ]
    assert len(message.path_m) == len(plan.path_m) and set(message.metrics) == set(METRIC_NAMES)
    assert message.sensor_range_m == 2.5 and message.waypoint_path_index == list(
        plan.waypoint_path_index
    )
    assert PlanMessage.model_validate_json(message.to_bytes()) == message
    odd = replace(plan, metrics=replace(plan.metrics, max_cell_revisit_s=math.inf))
    assert "max_cell_revisit_s" not in plan_message(odd, "p1", "r1", "", 0.0).metrics
    assert message.warnings == []
    warned = replace(plan, warnings=(PlanWarning("see_through_unknown", "room.yaml: grey"),))
    assert plan_message(warned, "p1", "r1", "", 0.0).warnings == ["room.yaml: grey"]


def test_a_zoned_plan_carries_its_zones_and_they_read_back(tmp_path: Path) -> None:
    grid = room_grid()
    zones_yaml = tmp_path / "zones.yaml"
    zones_yaml.write_text(
        yaml.safe_dump(
            {
                "zones": [
                    {
                        "name": "hot",
                        "polygon": [[0.5, 0.5], [2.0, 0.5], [2.0, 3.5], [0.5, 3.5]],
                        "revisit_deadline_s": 40,
                    },
                    {"name": "office", "polygon": [[4.0, 0.5], [5.5, 0.5], [5.5, 3.5]]},
                ],
                "keepout": [{"name": "lane", "polygon": [[2.8, 2.6], [3.2, 2.6], [3.2, 3.9]]}],
            }
        )
    )
    options = PlanOptions(sensor=SensorModel.from_degrees(90.0, 2.5), time_budget_s=0.2)
    plan = plan_patrol(grid, options, zones=load_zones(zones_yaml, grid))
    assert plan.zones is not None
    message = plan_message(plan, "p1", "r1", "abc", 0.0)
    assert plan_message(plan_patrol(grid, options), "p0", "r1", "", 0.0).zones is None
    zones = message.zones
    assert zones is not None and (zones.rows, zones.cols) == grid.shape
    assert [z.name for z in zones.zones] == ["hot", "office"] and zones.keepout[0].name == "lane"
    assert zones.stop_index == list(plan.zones.stop_index)
    hot = zones.zones[0]
    figures = plan.metrics.zones[0]
    assert (hot.revisit_deadline_s, hot.worst_revisit_s, hot.seen_cells) == (
        40.0,
        figures.worst_revisit_s,
        figures.seen_cells,
    )
    again = PlanMessage.model_validate_json(message.to_bytes())
    assert again == message
    zone_map = zone_map_of(again.zones, grid.shape)  # type: ignore[arg-type]
    original = plan.zones.zone_map
    for mine, theirs in zip(
        (*zone_map.zones, *zone_map.keepout_zones),
        (*original.zones, *original.keepout_zones),
        strict=True,
    ):
        assert mine.name == theirs.name and np.array_equal(mine.cells, theirs.cells)
    assert np.array_equal(zone_map.keepout, original.keepout)
    with pytest.raises(ValueError, match="not"):
        zone_map_of(zones, (grid.rows + 1, grid.cols))
