"""What ``PatrolService.start`` opens: the bus, the recorder, the first plan and its monitor.

Each failure is a ``ServiceError`` whose message is one line naming the config file or the
field and what is wrong (the daemon command prints it and exits non-zero).
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from pathlib import Path
from typing import Any

from fare_patrol.daemon.bus.base import Bus
from fare_patrol.daemon.clock import Clock
from fare_patrol.daemon.config import DaemonConfig
from fare_patrol.daemon.recording.recorder import RecordSink
from fare_patrol.daemon.revisit import RevisitMonitor
from fare_patrol.daemon.service.inbox import Inbox, RecordingDegraded, RecordingRecovered
from fare_patrol.daemon.service.plan_book import ActivePlan, PlanBook
from fare_patrol.daemon.service.replanner import Replanner
from fare_patrol.daemon.service.state_store import PersistedState, StateStore

log = logging.getLogger("fare-patrol")


class ServiceError(Exception):
    """The daemon cannot start (one-line message)."""


def open_bus(config: DaemonConfig) -> Bus:
    """A ``ZenohBus`` from the config's ``zenoh`` section."""
    from fare_patrol.daemon.bus.zenoh import ZenohBus
    from fare_patrol.daemon.bus.zenoh_config import zenoh_error_text

    try:
        return ZenohBus.open(config.zenoh_settings())
    except Exception as error:  # noqa: BLE001 - config or network failure: one line
        raise ServiceError(f"{config.source}: zenoh: {zenoh_error_text(error)}") from None


def open_recorder(
    config: DaemonConfig, inbox: Inbox, stamp_s: Callable[[], float] | None = None
) -> RecordSink:
    """The MCAP ``Recorder`` of the config's ``logging`` section (a ``NullRecorder`` when it is
    off); degradation and recovery are queued on ``inbox``. With ``stamp_s`` (the daemon's
    bridge time line, monotonic across bridge restarts) the records' log times follow it, so
    a viewer plays a fast simulation at the robot's speed; otherwise they are wall time."""
    from fare_patrol.daemon.recording.recorder import NullRecorder, Recorder

    settings = config.logging
    if not settings.enabled:
        return NullRecorder()
    try:
        return Recorder(
            Path(settings.mcap_dir),
            config.robot_id,
            rotate_bytes=int(settings.rotate_mb * 2**20),
            rotate_s=settings.rotate_s,
            flush_interval_s=settings.flush_interval_s,
            on_degraded=lambda why: inbox.put(RecordingDegraded(why)),
            on_recovered=lambda path: inbox.put(RecordingRecovered(str(path))),
            **_time_line(stamp_s),
        )
    except OSError as error:
        raise ServiceError(f"logging.mcap_dir {settings.mcap_dir}: {error}") from None


def _time_line(stamp_s: Callable[[], float] | None) -> dict[str, Any]:
    if stamp_s is None:
        return {}
    return {"log_ns": lambda: int(stamp_s() * 1e9), "time_base": "bridge"}


def robot_map_at_start(
    config: DaemonConfig, state_dir: Path, open_bus: Callable[[], Bus]
) -> Path | None:
    """The map to start with when the configured file is missing but the robot publishes
    one (``bridge.nav2.map_topic``): the copy of it an earlier run saved in the state dir,
    else the robot's map now (waiting up to ``bridge.nav2.map_wait_s``, then saved there).
    ``None`` when the configured map is used. ``ServiceError`` when there is no map at all."""
    settings = config.bridge.nav2
    if config.bridge.kind != "nav2" or settings.map_topic is None or Path(config.map).is_file():
        return None
    from fare_patrol.daemon.bridges.nav2 import wire_of
    from fare_patrol.daemon.bridges.nav2_map import MapCheck, MapWaitError, map_label, wait_for_map
    from fare_patrol.daemon.protocol.ros2 import definitions as defs
    from fare_patrol.daemon.service.uploads import upload_path
    from fare_patrol.planner.errors import PlanningError
    from fare_patrol.planner.map_io import save_map

    wire = wire_of(settings)
    endpoint = wire.topic(settings.map_topic, defs.OCCUPANCY_GRID, transient_local=True)
    label = map_label(endpoint.ros_name)
    saved = upload_path(state_dir, label)
    if saved.is_file():
        log.info("map %s not found: starting with the robot's map saved in %s", config.map, saved)
        return saved
    check = MapCheck(wire.distro, settings.frame_id, settings.max_map_cells, label)
    log.info("map %s not found: waiting for the robot's map on %s", config.map, endpoint.key)
    try:
        grid = wait_for_map(open_bus(), endpoint.key, check, settings.map_wait_s)
        return save_map(grid, saved)
    except (MapWaitError, PlanningError) as error:
        raise ServiceError(f"{config.source}: map: {config.map} not found and {error}") from None


def initial_plan(
    config: DaemonConfig,
    store: StateStore,
    plans: PlanBook,
    replanner: Replanner,
    persisted: PersistedState | None,
    configured: Path | None = None,
) -> tuple[ActivePlan, str]:
    """The plan to start with, and a problem to alert on (empty if none).

    The map is the configured one, or the last run's upload or navigation map kept in the
    state dir. The cached plan of the last run is used when it still fits, else the map is
    planned now in the replanner's worker (and cached). When that map cannot be planned
    (gone, unreadable, corrupt) but the plan cache has a copy of the last good map, that is
    patrolled instead of failing the start: a daemon that exits here would only be restarted
    into the same failure by systemd. ``configured`` replaces the config's map (the robot's
    map, ``robot_map_at_start``)."""
    map_path = configured or Path(config.map)
    kept = Path(persisted.map_path) if persisted is not None and persisted.map_path else None
    if kept is not None and store.in_state_dir(kept) and kept.is_file():
        map_path = kept  # an operator's upload or the robot's map: it outlives restarts
    cached = store.load_plan(persisted, map_path)
    if cached is not None:
        log.info("resuming cached plan %s", cached.plan_id)
        return cached, ""
    error = f"{map_path} not found"
    if map_path.is_file():
        result = replanner.plan_now(plans.request("startup", map_path=str(map_path)))
        if result.stopped:
            raise ServiceError(f"{config.source}: stopped while planning {map_path}")
        if result.ok:
            active = plans.from_result(result, str(map_path))
            store.save_plan(active)
            return active, ""
        error = result.error
    last_good = store.load_last_good()
    if last_good is None:
        raise ServiceError(f"{config.source}: map: {error}")
    log.warning("map %s cannot be planned (%s): patrolling its last good copy", map_path, error)
    return last_good, f"map {map_path}: {error}; patrolling the last good copy until it is fixed"


def revisit_monitor(
    config: DaemonConfig, active: ActivePlan, clock: Clock, persisted: PersistedState | None
) -> RevisitMonitor:
    """A fresh revisit monitor for ``active`` on ``clock``'s time line, with the persisted
    snapshot applied when it is of this plan."""
    monitor = RevisitMonitor(
        active.grid,
        active.plan,
        active.plan_id,
        deadline_factor=config.revisit.deadline_factor,
        clock=clock,
        robot_id=config.robot_id,
    )
    if persisted is not None and persisted.plan_id == active.plan_id and persisted.revisit:
        monitor.restore(persisted.revisit)
    return monitor
