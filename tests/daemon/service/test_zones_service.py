"""Zones in the service (InMemoryBus, manual clock, the real planner worker): the zones file
is planned with, published and recorded in the plan message, keys the plan cache, is
watched like the map, and a zones file that does not fit a new map fails the replan in one
line while the old plan is kept."""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml

from fare_patrol.daemon.bus.memory import InMemoryBus, InMemoryHub
from fare_patrol.daemon.clock import ManualClock
from fare_patrol.daemon.plans import zone_map_of
from fare_patrol.daemon.protocol import PlanMessage, RevisitReport
from fare_patrol.daemon.service.map_watch import ZonesWatcher, zones_digest
from fare_patrol.daemon.service.replanner import PlanRequest, plan_job
from fare_patrol.daemon.service.service import PatrolService
from fare_patrol.planner.grid import FREE, OCCUPIED
from fare_patrol.planner.map_io import save_map
from fare_patrol.planner.types import PlanOptions
from tests.helpers.maps import room_grid
from tests.helpers.service import KEYS, make_config

FAST = PlanOptions(time_budget_s=0.2, heading_step_deg=30.0)
HOT = [[0.5, 0.5], [2.5, 0.5], [2.5, 3.5], [0.5, 3.5]]  # the west part of the 6 m x 4 m room
HOT_EAST = [[3.5, 0.5], [5.5, 0.5], [5.5, 3.5], [3.5, 3.5]]


def write_zones(directory: Path, deadline_s: float = 60.0, *, mask: bool = False) -> Path:
    """A zones file for ``room_grid()``: ``hot`` (a polygon, or the mask's value 0 pixels)
    and ``office`` (no deadline); with ``mask`` a mask image of the room's size."""
    directory.mkdir(parents=True, exist_ok=True)
    hot: dict[str, Any] = {"name": "hot", "revisit_deadline_s": deadline_s}
    document: dict[str, Any] = {"zones": [hot, {"name": "office", "polygon": HOT_EAST}]}
    if mask:
        grid = room_grid()
        values = np.where(np.arange(grid.cols)[None, :] < 25, OCCUPIED, FREE)
        mask_grid = grid.with_occupancy(np.broadcast_to(values, grid.shape).astype(np.int8))
        save_map(mask_grid, directory / "mask.yaml")
        document["mask"] = "mask.yaml"
        hot["mask_value"] = 0  # occupied pixels are written black
    else:
        hot["polygon"] = HOT
    path = directory / "zones.yaml"
    path.write_text(yaml.safe_dump(document))
    return path


def service_for(tmp_path: Path, hub: InMemoryHub, zones: Path | None) -> PatrolService:
    overrides: dict[str, Any] = {"zones": str(zones)} if zones is not None else {}
    return PatrolService(
        make_config(tmp_path, **overrides), bus=InMemoryBus(hub), clock=ManualClock()
    )


def published(hub: InMemoryHub) -> dict[str, list[bytes]]:
    """What a monitor on ``hub`` receives on the plan and revisit keys (bus subscribers)."""
    seen: dict[str, list[bytes]] = {"plan": [], "revisit": []}
    bus = InMemoryBus(hub)
    bus.subscribe(KEYS.patrol_plan, lambda _k, p: seen["plan"].append(p))
    bus.subscribe(KEYS.patrol_revisit, lambda _k, p: seen["revisit"].append(p))
    return seen


def test_the_worker_plans_with_the_zones_and_reports_their_digest(tmp_path: Path) -> None:
    map_path = save_map(room_grid(), tmp_path / "room.yaml")
    zones = write_zones(tmp_path)
    result = plan_job(PlanRequest(1, FAST, "test", map_path=str(map_path), zones_path=str(zones)))
    assert result.ok and result.plan is not None and result.plan.zones is not None
    assert [z.name for z in result.plan.metrics.zones] == ["hot", "office"]
    assert result.zones_digest == zones_digest(zones) != ""
    plain = plan_job(PlanRequest(2, FAST, "test", map_path=str(map_path)))
    assert plain.ok and plain.plan is not None and plain.plan.zones is None
    assert plain.zones_digest == ""


def test_a_mask_that_does_not_fit_the_map_fails_the_job_in_one_line(tmp_path: Path) -> None:
    zones = write_zones(tmp_path / "zones", mask=True)
    other = save_map(room_grid(cols=80), tmp_path / "wide.yaml")  # another size
    result = plan_job(PlanRequest(1, FAST, "test", map_path=str(other), zones_path=str(zones)))
    assert not result.ok and "\n" not in result.error
    assert "ZoneFormatError" in result.error and "image is 60 x 40 pixels" in result.error


def test_the_plan_message_carries_the_zones_and_the_revisit_report_their_figures(
    tmp_path: Path,
) -> None:
    hub = InMemoryHub()
    seen = published(hub)
    service = service_for(tmp_path, hub, write_zones(tmp_path / "zones", mask=True))
    service.start()
    try:
        assert seen["plan"], "no plan published"
        message = PlanMessage.model_validate_json(seen["plan"][-1])
        assert message.zones is not None and [z.name for z in message.zones.zones] == [
            "hot",
            "office",
        ]
        plan = service.active.plan
        assert plan.zones is not None
        assert message.zones.stop_index == list(plan.zones.stop_index)
        hot = message.zones.zones[0]
        assert hot.revisit_deadline_s == 60.0 and hot.worst_revisit_s > 0
        assert hot.worst_revisit_s == pytest.approx(plan.metrics.zones[0].worst_revisit_s)
        # the cells read back are the plan's own zone cells
        zone_map = zone_map_of(message.zones, plan.grid.shape)
        for mine, theirs in zip(zone_map.zones, plan.zones.zone_map.zones, strict=True):
            assert np.array_equal(mine.cells, theirs.cells)
        service.clock.advance(5.0)  # type: ignore[attr-defined]
        service._on_job("revisit")
        report = RevisitReport.model_validate_json(seen["revisit"][-1])
        assert [z.name for z in report.zones] == ["hot", "office"]
        assert report.zones[0].deadline_s == 60.0 and report.zones[0].idleness_s == 5.0
    finally:
        service.stop()


def test_the_plan_cache_is_kept_for_the_same_zones_only(tmp_path: Path) -> None:
    hub = InMemoryHub()
    zones = write_zones(tmp_path / "zones")
    first = service_for(tmp_path, hub, zones)
    first.start()
    plan_id = first.active.plan_id
    first.stop()
    again = service_for(tmp_path, hub, zones)
    again.start()
    assert again.active.plan_id == plan_id and again.stats["plans"] == 0
    assert again.active.plan.zones is not None  # rebuilt from the cache, no zones file read
    again.stop()
    write_zones(tmp_path / "zones", deadline_s=45.0)  # same file, other deadline
    changed = service_for(tmp_path, hub, zones)
    changed.start()
    try:
        assert changed.active.plan_id != plan_id and changed.stats["plans"] == 1
        assert changed.active.plan.metrics.zones[0].revisit_deadline_s == 45.0
    finally:
        changed.stop()
    plain = service_for(tmp_path, hub, None)  # without zones: the zoned cache is not used
    plain.start()
    try:
        assert plain.active.plan.zones is None and plain.stats["plans"] == 1
    finally:
        plain.stop()


def test_the_zones_watcher_sees_the_file_and_its_mask(tmp_path: Path) -> None:
    zones = write_zones(tmp_path, mask=True)
    watcher = ZonesWatcher(zones)
    assert not watcher.check()
    grid = room_grid()
    save_map(grid.with_occupancy(np.zeros(grid.shape, np.int8)), tmp_path / "mask.yaml")
    assert watcher.check() and not watcher.check()  # the mask image changed
    zones.write_text(zones.read_text().replace("60.0", "50.0"))
    assert watcher.check()
    assert zones_digest(tmp_path / "missing.yaml") == "" and zones_digest(None) == ""


def _wait(service: PatrolService, condition: Any, timeout_s: float = 60.0) -> bool:
    """Pump the service until ``condition()`` (the replan runs in the worker process)."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        service.pump()
        if condition():
            return True
        time.sleep(0.02)
    return bool(condition())


def test_a_changed_zones_file_replans(tmp_path: Path) -> None:
    hub = InMemoryHub()
    zones = write_zones(tmp_path / "zones")
    service = service_for(tmp_path, hub, zones)
    service.start()
    try:
        old = service.active.plan_id
        write_zones(tmp_path / "zones", deadline_s=40.0)
        service.replans.check_map_file()
        assert _wait(service, lambda: service.plans.pending or service.plans.active.plan_id != old)
        events = [e for e in service.events.history if e.kind == "map_changed"]
        assert events and events[0].message.startswith("zones file ")
        new = next(iter(service.plans.pending.values()), service.plans.active)
        assert new.plan.metrics.zones[0].revisit_deadline_s == 40.0
        assert new.zones_digest == zones_digest(zones)
    finally:
        service.stop()


def test_a_new_map_the_zones_mask_does_not_fit_keeps_the_old_plan(tmp_path: Path) -> None:
    hub = InMemoryHub()
    service = service_for(tmp_path, hub, write_zones(tmp_path / "zones", mask=True))
    service.start()
    try:
        old = service.active.plan_id
        save_map(room_grid(cols=80), tmp_path / "maps" / "room.yaml")  # the map grew
        service.replans.check_map_file()
        assert _wait(service, lambda: "replan_failed" in service.active_alerts)
        alert = service.active_alerts["replan_failed"]
        assert "keeping the old plan" in alert.message and "60 x 40 pixels" in alert.message
        assert "\n" not in alert.message and service.active.plan_id == old
        assert not service.plans.pending
    finally:
        service.stop()
