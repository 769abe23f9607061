"""Background replanning over real Zenoh: a changed map swaps in a new plan at a goal boundary
without stalling poses or goals; a corrupt map keeps the old plan and raises an alert."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from fare_patrol.planner.grid import OccupancyGrid
from fare_patrol.planner.map_io import save_map
from tests.helpers.maps import room_grid, write_room
from tests.helpers.rig import make_rig

pytestmark = pytest.mark.integration


def test_a_changed_map_file_swaps_in_a_new_plan_without_stopping_the_patrol(
    tmp_path: Path,
) -> None:
    map_path = write_room(tmp_path / "maps")
    with make_rig(tmp_path, map_path) as rig:
        service = rig.service
        assert rig.wait(lambda: len(rig.observed.kinds("goal_reached")) >= 2, 60.0)
        old_id = service.active.plan_id  # type: ignore[union-attr]
        save_map(room_grid(pillar=False), map_path)  # same file, new content
        assert rig.wait(lambda: bool(rig.observed.kinds("plan_swapped")), 60.0)
        new = service.active
        assert new is not None and new.plan_id != old_id
        assert service.status().plan_id == new.plan_id
        with rig.observed.lock:
            kinds = [e.kind for e in rig.observed.events]
        ready = kinds.index("plan_ready")
        swapped = kinds.index("plan_swapped")
        assert (
            kinds[ready:swapped].count("goal_reached") + kinds[ready:swapped].count("goal_skipped")
            <= 1
        )  # swapped at the next goal boundary
        # the patrol goes on with the new plan
        reached = len(rig.observed.kinds("goal_reached"))
        assert rig.wait(lambda: len(rig.observed.kinds("goal_reached")) >= reached + 2, 60.0)
        assert rig.observed.kinds("goal_sent")[-1].data["plan_id"] == new.plan_id
        # pose handling never stalled for long while the worker planned (in another process;
        # the bound leaves room for a loaded 2-core machine descheduling the loop thread)
        assert service.stats["pose_latency_max_s"] < 1.0
        assert "replan_failed" not in service.status().active_alerts


def test_a_corrupt_map_keeps_the_old_plan_with_an_alert(tmp_path: Path) -> None:
    map_path = write_room(tmp_path / "maps")
    with make_rig(tmp_path, map_path) as rig:
        service = rig.service
        assert rig.wait(lambda: len(rig.observed.kinds("goal_reached")) >= 2, 60.0)
        old_id = service.active.plan_id  # type: ignore[union-attr]
        image = map_path.with_suffix(".pgm")
        image.write_bytes(b"P5\n60 40\n255\n" + b"\x00" * 10)  # truncated image
        assert rig.wait(lambda: "replan_failed" in service.status().active_alerts, 60.0)
        alert = [a for a in rig.observed.alerts if a.kind == "replan_failed"][-1]
        assert "keeping the old plan" in alert.message
        assert service.active.plan_id == old_id  # type: ignore[union-attr]
        service.resume()
        reached = len(rig.observed.kinds("goal_reached"))
        assert rig.wait(lambda: len(rig.observed.kinds("goal_reached")) >= reached + 2, 60.0)
        assert rig.wait(lambda: service.patrol.state.value == "patrolling", 10.0)


@pytest.mark.parametrize("change", ["robot_in_a_wall", "site_lost"])
def test_a_map_the_robot_could_not_patrol_is_refused_and_the_old_plan_kept(
    tmp_path: Path, change: str
) -> None:
    """A valid map that plans, but where the robot stands inside a new wall (a wrong file,
    a map drawn with the robot in it), or that lost most of the patrolled site: refused with a
    ``map_rejected`` alert naming why, and the patrol goes on with the old plan. Fails if the
    map is swapped in (every goal would then fail)."""
    map_path = write_room(tmp_path / "maps")
    with make_rig(tmp_path, map_path) as rig:
        service = rig.service
        assert rig.wait(lambda: len(rig.observed.kinds("goal_reached")) >= 2, 60.0)
        old_id = service.active.plan_id  # type: ignore[union-attr]
        service.pause()  # the robot stands still where the new map puts a wall
        assert rig.wait(lambda: service.patrol.state.value == "paused", 30.0)
        x_m, y_m = rig.service.patrol.last_pose[:2]  # type: ignore[index]
        grid = room_grid()
        cell = grid.world_to_cell((x_m, y_m))
        near = (
            slice(max(cell.row - 6, 1), cell.row + 7),
            slice(max(cell.col - 6, 1), cell.col + 7),
        )
        if change == "robot_in_a_wall":
            occupancy = grid.occupancy.copy()
            occupancy[near] = 100
        else:  # everything but a small box around the robot became wall
            occupancy = np.full_like(grid.occupancy, 100)
            occupancy[near] = grid.occupancy[near]
        save_map(OccupancyGrid(occupancy, grid.resolution_m), map_path)
        assert rig.wait(lambda: "map_rejected" in service.status().active_alerts, 60.0)
        alert = [a for a in rig.observed.alerts if a.kind == "map_rejected"][-1]
        expected = "reachable free space" if change == "robot_in_a_wall" else "reachable floor"
        assert "keeping the old plan" in alert.message and expected in alert.message
        assert service.active.plan_id == old_id  # type: ignore[union-attr]
        service.resume()
        reached = len(rig.observed.kinds("goal_reached"))
        assert rig.wait(lambda: len(rig.observed.kinds("goal_reached")) >= reached + 2, 60.0)
