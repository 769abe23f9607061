"""daemon.plans: the one plan -> PlanMessage builder (publisher, recorder and report)."""

from __future__ import annotations

import math
from dataclasses import replace

from fare_patrol.daemon.plans import METRIC_NAMES, plan_message
from fare_patrol.daemon.protocol import PlanMessage
from fare_patrol.planner.pipeline import plan_patrol
from fare_patrol.planner.types import PlanOptions, SensorModel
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
