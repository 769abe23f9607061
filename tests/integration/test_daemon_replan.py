"""Background replanning over real Zenoh: a changed map swaps in a new plan at a goal boundary
without stalling poses or goals; a corrupt map keeps the old plan and raises an alert."""

from __future__ import annotations

from pathlib import Path

import pytest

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
        reached = len(rig.observed.kinds("goal_reached"))
        assert rig.wait(lambda: len(rig.observed.kinds("goal_reached")) >= reached + 2, 60.0)
        assert rig.wait(lambda: service.patrol.state.value == "patrolling", 10.0)
