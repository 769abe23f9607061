"""PatrolService over the InMemoryBus with a hand-driven fake bridge and a manual clock."""

from __future__ import annotations

import base64
import json
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

from fare_patrol.daemon.bus.memory import InMemoryBus, InMemoryHub
from fare_patrol.daemon.clock import ManualClock
from fare_patrol.daemon.protocol import (
    CommandReply,
    MapUpload,
    PatrolStatus,
    PlanMessage,
)
from fare_patrol.daemon.service.service import PatrolService
from fare_patrol.planner.map_io import encode_pgm, metadata_yaml, save_map
from tests.helpers.maps import room_grid
from tests.helpers.service import KEYS, FakeBridge, make_config, patrolled, reach_goals


@pytest.fixture
def rig(tmp_path: Path) -> Iterator[tuple[PatrolService, FakeBridge, InMemoryBus, ManualClock]]:
    hub = InMemoryHub()
    clock = ManualClock()
    service = PatrolService(make_config(tmp_path), bus=InMemoryBus(hub), clock=clock)
    bridge = FakeBridge(hub)
    service.start()
    try:
        yield service, bridge, InMemoryBus(hub), clock
    finally:
        service.stop()


def test_goals_flow_on_reached_and_loops_are_counted(rig: Any) -> None:
    service, bridge, _, clock = rig
    bridge.pose(0.5, 0.5, 0.0)
    service.pump()
    assert service.patrol.state.value == "patrolling" and len(bridge.goals) == 1
    count = len(service.active.plan.waypoints)
    reach_goals(service, bridge, clock, 2 * count + 1)
    assert service.patrol.loop_count == 2
    seqs = [goal.seq for goal in bridge.goals]
    assert seqs[1:] == [(seqs[0] + 1 + i) % count for i in range(len(seqs) - 1)]


def test_status_and_plan_answer_queries_for_late_joiners(rig: Any) -> None:
    service, _bridge, other, _ = rig
    (status,) = other.get(KEYS.patrol_status)
    assert PatrolStatus.model_validate_json(status).plan_id == service.active.plan_id
    (plan,) = other.get(KEYS.patrol_plan)
    assert len(PlanMessage.model_validate_json(plan).waypoints) == len(
        service.active.plan.waypoints
    )


def test_remote_commands_are_off_by_default(rig: Any) -> None:
    _service, _bridge, other, _ = rig
    assert other.get(KEYS.cmd_pause) == []
    assert other.get(KEYS.map_upload, b"{}") == []


def test_bad_messages_are_counted_never_raised_and_alerted(rig: Any) -> None:
    service, _bridge, other, _ = rig
    for payload in (
        b"",
        b"{",
        b'{"version": 9}',
        b"\xff" * 10,
        json.dumps({"stamp_s": "x"}).encode(),
    ):
        other.publish(KEYS.pose, payload)
        other.publish(KEYS.status, payload)
    other.publish(KEYS.pose, b'{"stamp_s": 1, "x_m": NaN, "y_m": 0, "yaw_rad": 0}')
    service.pump()
    assert service.decoders["pose"].rejected_total == 6
    assert service.decoders["status"].rejected_total == 5
    service._on_job("status")
    assert "bad_input" in service.active_alerts
    service._on_job("status")
    assert "bad_input" not in service.active_alerts
    assert other.callback_errors == 0


def test_a_restarted_daemon_resumes_its_persisted_plan_and_loop_count(tmp_path: Path) -> None:
    hub = InMemoryHub()
    clock = ManualClock()
    service, _bridge = patrolled(tmp_path, hub, clock, extra_goals=1)
    plan_id, loops = service.active.plan_id, service.patrol.loop_count
    assert loops == 1
    service.stop()
    again = PatrolService(make_config(tmp_path), bus=InMemoryBus(hub), clock=clock)
    again.start()
    try:
        assert again.active.plan_id == plan_id
        assert again.patrol.loop_count == loops
    finally:
        again.stop()


def remote_rig(tmp_path: Path) -> tuple[PatrolService, InMemoryBus]:
    hub = InMemoryHub()
    config = make_config(tmp_path, remote_commands={"enabled": True, "max_map_bytes": 100_000})
    service = PatrolService(config, bus=InMemoryBus(hub), clock=ManualClock())
    service.start()
    return service, InMemoryBus(hub)


def ask(service: PatrolService, bus: InMemoryBus, key: str, payload: bytes = b"") -> CommandReply:
    """A query answered by the loop: the InMemoryBus calls the handler synchronously, so
    the loop must run meanwhile; pump it from a thread."""
    import threading

    stop = threading.Event()

    def loop() -> None:
        while not stop.is_set():
            service.pump()

    thread = threading.Thread(target=loop)
    thread.start()
    try:
        (reply,) = bus.get(key, payload)
    finally:
        stop.set()
        thread.join(5.0)
    return CommandReply.model_validate_json(reply)


def test_remote_pause_resume_when_enabled(tmp_path: Path) -> None:
    service, bus = remote_rig(tmp_path)
    try:
        reply = ask(service, bus, KEYS.cmd_pause)
        assert reply.ok and reply.state == "paused"
        reply = ask(service, bus, KEYS.cmd_resume)
        assert reply.ok and reply.state != "paused"
    finally:
        service.stop()


def test_map_uploads_are_validated_and_confined_to_the_state_dir(tmp_path: Path) -> None:
    service, bus = remote_rig(tmp_path)
    try:
        grid = room_grid(pillar=False)
        good = MapUpload(
            name="yard2",
            yaml_text=metadata_yaml(grid, "yard2.pgm"),
            image_b64=base64.b64encode(encode_pgm(grid)).decode(),
            image_format="pgm",
        )
        reply = ask(service, bus, KEYS.map_upload, good.to_bytes())
        assert reply.ok, reply.message
        not_b64 = good.model_copy(update={"image_b64": "%%%"})
        assert not ask(service, bus, KEYS.map_upload, not_b64.to_bytes()).ok
        huge = good.model_copy(update={"image_b64": base64.b64encode(b"\0" * 200_000).decode()})
        assert not ask(service, bus, KEYS.map_upload, huge.to_bytes()).ok
        assert not ask(service, bus, KEYS.map_upload, b'{"name": "../../etc"}').ok
        rejected = service.decoders["map"].rejected_total
        lying = good.model_copy(update={"image_format": "png"})  # PGM bytes declared as PNG
        reply = ask(service, bus, KEYS.map_upload, lying.to_bytes())
        assert not reply.ok and "image_format" in reply.message
        assert service.decoders["map"].rejected_total == rejected + 1
    finally:
        service.stop()
    assert not (tmp_path / "etc").exists()


# --- the plan cache is JSON; resume keeps plan id, loops and last-seen times ---------------
class _Trap:
    """Unpickling this creates a file: proof that a pickle was loaded."""

    def __init__(self, path: str) -> None:
        self.path = path

    def __reduce__(self) -> tuple[object, tuple[str, str]]:
        return (open, (self.path, "w"))


def test_the_plan_cache_is_json_and_no_pickle_is_ever_loaded(tmp_path: Path) -> None:
    import pickle

    from fare_patrol.daemon.service.state_store import LEGACY_PLAN_CACHE, PLAN_CACHE

    hub = InMemoryHub()
    clock = ManualClock()
    service, _bridge = patrolled(tmp_path, hub, clock, extra_goals=2)
    before = service.monitor.snapshot()
    plan_id = service.active.plan_id
    service.stop()
    cache = json.loads((tmp_path / "state" / PLAN_CACHE).read_text())
    assert cache["daemon"]["plan_id"] == plan_id and cache["waypoints"]
    trap = tmp_path / "pickle-was-loaded"
    (tmp_path / "state" / LEGACY_PLAN_CACHE).write_bytes(pickle.dumps(_Trap(str(trap))))
    again = PatrolService(make_config(tmp_path), bus=InMemoryBus(hub), clock=clock)
    again.start()
    try:
        assert not trap.exists() and not (tmp_path / "state" / LEGACY_PLAN_CACHE).exists()
        assert again.active.plan_id == plan_id and again.stats["plans"] == 0  # not replanned
        assert again.patrol.loop_count == 1
        after = again.monitor.snapshot()
        assert after["waypoint_last_seen_s"] == before["waypoint_last_seen_s"]
        assert len(again.active.plan.waypoints) == len(service.active.plan.waypoints)
    finally:
        again.stop()


def test_a_cache_of_another_map_content_is_not_used(tmp_path: Path) -> None:
    hub = InMemoryHub()
    first = PatrolService(make_config(tmp_path), bus=InMemoryBus(hub), clock=ManualClock())
    first.start()
    plan_id = first.active.plan_id
    first.stop()
    save_map(room_grid(pillar=False), tmp_path / "maps" / "room.yaml")  # same file, new content
    again = PatrolService(make_config(tmp_path), bus=InMemoryBus(hub), clock=ManualClock())
    again.start()
    try:
        assert again.active.plan_id != plan_id and again.stats["plans"] == 1
    finally:
        again.stop()


def test_events_are_stamped_on_the_bridge_clock_and_idleness_starts_there(
    tmp_path: Path,
) -> None:
    from fare_patrol.daemon.clock import BridgeClock
    from fare_patrol.daemon.protocol import Clock, PatrolEvent

    hub = InMemoryHub()
    wall = ManualClock()
    service = PatrolService(
        make_config(tmp_path, bridge={"lost_after_s": 5.0, "use_bridge_clock": True}),
        bus=InMemoryBus(hub),
        clock=BridgeClock(wall=wall),
    )
    events: list[PatrolEvent] = []
    service.add_listener(lambda _k, m: events.append(m) if isinstance(m, PatrolEvent) else None)
    bridge = FakeBridge(hub)
    service.start()
    try:
        assert service.status().stamp_s == 0.0  # bridge time not known yet
        bridge.bus.publish(KEYS.clock, Clock(sim_time_s=500.0, time_scale=1.0).to_bytes())
        bridge.pose(0.5, 0.5, 500.0)
        service.pump()
        stamps = {e.kind: e.stamp_s for e in reversed(events)}
        assert stamps["started"] <= stamps["goal_sent"] == pytest.approx(500.0)
        # the monitor counts from when the daemon first heard the bridge, not from 0
        assert service.monitor.report().worst_idleness_s < 1.0
    finally:
        service.stop()
