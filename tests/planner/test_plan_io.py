"""plan.json: exact field names, round trip, and one-line errors for bad files."""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from fare_patrol.planner.pipeline import plan_patrol
from fare_patrol.planner.plan_io import (
    PlanFormatError,
    plan_from_file,
    plan_to_json,
    read_plan,
    write_plan,
)
from fare_patrol.planner.types import PlanOptions, PlanWarning, SensorModel
from tests.helpers.maps import two_rooms


@pytest.fixture(scope="module")
def plan():  # type: ignore[no-untyped-def]
    return plan_patrol(two_rooms(), PlanOptions(sensor=SensorModel.from_degrees(90.0, 3.0)))


def test_schema_field_names(plan) -> None:  # type: ignore[no-untyped-def]
    data = plan_to_json(plan, "maps/rooms.yaml")
    assert {"map", "sensor", "robot", "start", "waypoints", "path", "metrics"} <= set(data)
    assert set(data["map"]) >= {"path", "sha256", "resolution", "origin"}
    assert data["map"]["origin"] == [-1.0, 2.0, 0.0]
    assert set(data["sensor"]) == {"fov_deg", "range_m"}
    assert data["sensor"]["fov_deg"] == pytest.approx(90.0)
    assert set(data["robot"]) == {"radius_m", "v_lin_mps", "v_ang_radps"}
    assert set(data["start"]) == {"x", "y", "yaw"}
    assert all(set(w) == {"x", "y", "yaw"} for w in data["waypoints"])
    assert all(len(p) == 2 for p in data["path"])
    for key in ("length_m", "rotation_rad", "revisit_time_s", "coverage", "compute_time_s"):
        assert key in data["metrics"]
    json.dumps(data)  # serialisable


def test_round_trip(plan, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    path = write_plan(plan, tmp_path / "sub" / "plan.json")
    read = read_plan(path)
    assert read.waypoints == plan.waypoints
    assert np.allclose(read.path_m, plan.path_m)
    rebuilt = plan_from_file(read, plan.grid)
    assert rebuilt.metrics == plan.metrics
    assert np.array_equal(rebuilt.seen, plan.seen)


def test_warnings_round_trip_as_kind_and_message(plan, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    assert plan.warnings == ()  # a clean map
    warned = replace(plan, warnings=(PlanWarning("see_through_unknown", "rooms.yaml: grey"),))
    path = write_plan(warned, tmp_path / "plan.json")
    assert json.loads(path.read_text())["warnings"] == [
        {"kind": "see_through_unknown", "message": "rooms.yaml: grey"}
    ]
    assert plan_from_file(read_plan(path), plan.grid).warnings == warned.warnings


def test_bad_files(tmp_path: Path) -> None:
    with pytest.raises(PlanFormatError, match="cannot read"):
        read_plan(tmp_path / "missing.json")
    bad = tmp_path / "bad.json"
    bad.write_text("{not json")
    with pytest.raises(PlanFormatError, match="not valid JSON"):
        read_plan(bad)
    robot = {"radius_m": 0.15, "v_lin_mps": 0.3, "v_ang_radps": 0.52}
    start = {"x": 0, "y": 0, "yaw": 0}
    bad.write_text(
        json.dumps(
            {"map": {"path": "m.yaml"}, "sensor": {"fov_deg": 90}, "robot": robot, "start": start}
        )
    )
    with pytest.raises(PlanFormatError, match=r"sensor\.range_m: missing"):
        read_plan(bad)
