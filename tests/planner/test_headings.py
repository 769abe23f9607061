"""Yaw re-selection against the exact legs and its coverage repair (planner/headings.py)."""

from __future__ import annotations

import numpy as np

from fare_patrol.planner.grid import Cell
from fare_patrol.planner.types import PlanOptions, SensorModel
from tests.helpers.maps import two_rooms


def test_yaw_repair_gives_back_only_the_selected_yaws_the_target_needs() -> None:
    import math

    from fare_patrol.planner import headings
    from fare_patrol.planner.free_space import compute_free_space
    from fare_patrol.planner.metrics import LoopRotation, pose_sightings

    grid = two_rooms()
    free = compute_free_space(grid, 0.15, None)
    sensor = SensorModel.from_degrees(90.0, 3.0)
    # one waypoint in each room; the selected yaws look into the rooms, the "chosen" ones
    # at the nearest wall
    cells = [Cell(32, 40), Cell(32, 122)]
    selected = [0.0, math.pi]
    chosen = [math.pi, 0.0]
    poses = [headings.waypoint_pose(grid, c, y) for c, y in zip(cells, chosen, strict=True)]
    sightings = pose_sightings(grid, poses, sensor)
    nan = (math.nan, math.nan)
    rotation = LoopRotation(nan, nan, (0.0, 0.0), (0.0, 0.0))
    floor = int(free.floor.sum())

    def seen_with(yaws: list[float]) -> float:
        ps = [headings.waypoint_pose(grid, c, y) for c, y in zip(cells, yaws, strict=True)]
        seen = np.zeros(grid.shape, dtype=bool)
        for window in pose_sightings(grid, ps, sensor):
            window.paste(seen)
        return float((seen & free.floor).sum()) / floor

    one_back = max(seen_with([selected[0], chosen[1]]), seen_with([chosen[0], selected[1]]))
    target = 0.5 * (seen_with(chosen) + one_back)
    options = PlanOptions(sensor=sensor, coverage_target=target)
    yaws, windows = headings.repair_yaws(
        free, cells, list(chosen), selected, sightings, rotation, options
    )
    assert sum(y == s for y, s in zip(yaws, selected, strict=True)) == 1  # one revert is enough
    assert seen_with(yaws) >= target
    assert len(windows) == 2
    # already at the target: nothing changes
    easy = PlanOptions(sensor=sensor, coverage_target=seen_with(chosen) * 0.99)
    assert headings.repair_yaws(free, cells, list(chosen), selected, sightings, rotation, easy)[
        0
    ] == list(chosen)
