"""Probes of persisted state and maps (issue 12, item 4 and "map sanity"): state that cannot
crash-loop the daemon, state-dir problems as alerts, uploaded maps and the last good map
across restarts. PatrolService over the InMemoryBus with a hand-driven bridge and a manual
clock (tests/helpers/service.py), so each restart is a real start() on the same state dir."""

from __future__ import annotations

import base64
import json
import os
from pathlib import Path

import pytest

from fare_patrol.daemon.bus.memory import InMemoryBus, InMemoryHub
from fare_patrol.daemon.clock import ManualClock
from fare_patrol.daemon.protocol import MapUpload
from fare_patrol.daemon.service.service import PatrolService
from fare_patrol.daemon.service.state_store import PLAN_CACHE, STATE_FILE
from fare_patrol.planner.map_io import encode_pgm, metadata_yaml
from tests.helpers.maps import room_grid
from tests.helpers.service import KEYS, FakeBridge, make_config, patrolled
from tests.helpers.zenoh import wait_until


def restart(tmp_path: Path, **overrides: object) -> PatrolService:
    service = PatrolService(
        make_config(tmp_path, **overrides), bus=InMemoryBus(InMemoryHub()), clock=ManualClock()
    )
    service.start()
    return service


@pytest.mark.parametrize(
    "field, value",
    [("loop_count", "abc"), ("loop_count", None), ("stamp_s", "Infinity"), ("revisit", "[" * 3000)],
)
def test_a_wrong_state_file_is_one_alert_and_the_cached_plan_still_serves(
    tmp_path: Path, field: str, value: object
) -> None:
    """Before: ``"loop_count": "abc"`` / null / Infinity or deeply nested JSON was a traceback
    and rc=1 on every start (systemd gives up); a garbage state.json also dropped the valid
    plan cache. Now: one ``state_problem`` alert naming the field, the cached plan is used."""
    first, _ = patrolled(tmp_path, InMemoryHub(), ManualClock(), extra_goals=1)
    plan_id = first.active.plan_id  # type: ignore[union-attr]
    first.stop()
    state = tmp_path / "state" / STATE_FILE
    text = state.read_text()
    data = json.loads(text)
    if field == "revisit":
        text = text.replace('"revisit":', '"revisit": ' + str(value) + ' "x":', 1)
    else:
        data[field] = value
        text = json.dumps(data).replace('"Infinity"', "Infinity")
    state.write_text(text)
    again = restart(tmp_path)
    try:
        assert again.active is not None and again.active.plan_id == plan_id
        assert again.stats["plans"] == 0  # not replanned: the cache served
        alert = again.active_alerts["state_problem"]
        assert STATE_FILE in alert.message and (field in alert.message or field == "revisit")
        assert again.patrol.loop_count == 0  # the loop count was in the broken file
    finally:
        again.stop()


def test_a_read_only_state_dir_is_an_alert_and_leaves_no_temporary_file(tmp_path: Path) -> None:
    """Before: a read-only or full state dir only logged a warning (persistence silently lost)
    and could leave a truncated state.json.tmp. Now: a ``state_problem`` alert while saving
    fails, cleared by the next save that works; never a stray temporary file."""
    if os.geteuid() == 0:
        pytest.skip("root writes into read-only directories")
    service, _ = patrolled(tmp_path, InMemoryHub(), ManualClock(), extra_goals=0)
    state_dir = tmp_path / "state"
    try:
        state_dir.chmod(0o500)
        service._save_state()
        assert "state_problem" in service.active_alerts
        state_dir.chmod(0o700)
        service._save_state()
        assert "state_problem" not in service.active_alerts
        assert not list(state_dir.glob("*.tmp"))
    finally:
        state_dir.chmod(0o700)
        service.stop()


def test_a_full_state_dir_is_an_alert(tmp_path: Path, tmpfs: object) -> None:
    """The same with a full disk (a tiny tmpfs as the state dir): the save fails, an alert is
    raised, the patrol goes on and no truncated temporary file is left."""
    mount = tmpfs(tmp_path / "state", 64)  # type: ignore[operator]
    service, _ = patrolled(tmp_path, InMemoryHub(), ManualClock(), extra_goals=0)
    try:
        filler = mount / "filler"
        try:
            with filler.open("wb", buffering=0) as handle:
                while True:
                    handle.write(b"\0" * 4096)
        except OSError:
            pass  # the disk is full
        service._save_state()
        assert "state_problem" in service.active_alerts
        assert not list(mount.glob("*.tmp"))
        filler.unlink()
        service._save_state()
        assert "state_problem" not in service.active_alerts
    finally:
        service.stop()


def test_an_uploaded_map_is_patrolled_again_after_a_restart(tmp_path: Path) -> None:
    """Before: an operator-uploaded map was forgotten on restart (the configured map came
    back). Now the last run's upload, kept in the state dir, is the map after a restart."""
    hub, clock = InMemoryHub(), ManualClock()
    config = make_config(tmp_path, remote_commands={"enabled": True})
    service = PatrolService(config, bus=InMemoryBus(hub), clock=clock)
    bridge = FakeBridge(hub)
    service.start()
    try:
        grid = room_grid(cols=50, rows=36, pillar=False)
        upload = MapUpload(
            name="yard2",
            yaml_text=metadata_yaml(grid, "yard2.pgm"),
            image_b64=base64.b64encode(encode_pgm(grid)).decode(),
            image_format="pgm",
        )
        bridge.bus.publish(KEYS.map_upload, upload.to_bytes())  # an upload as a put
        bridge.pose(0.5, 0.5, 0.0)
        # the upload is planned in the worker process: poll (bounded) until it is pending
        assert wait_until(lambda: service.pump() >= 0 and bool(service.plans.pending), 60.0)
        clock.advance(5.0)
        bridge.reach(clock.now_s())  # the goal boundary: the new plan is swapped in
        service.pump()
        assert service.active is not None and service.active.map_path.endswith("yard2.yaml")
    finally:
        service.stop()
    again = restart(tmp_path, remote_commands={"enabled": True})
    try:
        assert again.active is not None and again.active.map_path.endswith("yard2.yaml")
        assert again.active.grid.shape == (36, 50)
    finally:
        again.stop()


def test_a_corrupt_map_at_restart_patrols_the_last_good_copy(tmp_path: Path) -> None:
    """Before: with the map file corrupted while the daemon was down, the valid cached plan
    was not used and the start failed (rc 1, again and again under systemd). Now the last
    good copy of the map and its cached plan are patrolled, with a ``map_rejected`` alert."""
    first, _ = patrolled(tmp_path, InMemoryHub(), ManualClock(), extra_goals=0)
    plan_id = first.active.plan_id  # type: ignore[union-attr]
    first.stop()
    (tmp_path / "maps" / "room.pgm").write_bytes(b"P5\n60 40\n255\n" + b"\x00" * 10)
    again = restart(tmp_path)
    try:
        assert again.active is not None and again.active.plan_id == plan_id
        assert "map_rejected" in again.active_alerts
        assert "last good copy" in again.active_alerts["map_rejected"].message
        assert (tmp_path / "state" / PLAN_CACHE).is_file()
    finally:
        again.stop()
