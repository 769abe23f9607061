"""What ``PatrolService.start`` opens: the bus, the recorder, the first plan and its monitor.

Each failure is a ``ServiceError`` whose message is one line naming the config file or the
field and what is wrong (the daemon command prints it and exits non-zero).
"""

from __future__ import annotations

import logging
from pathlib import Path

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


def open_recorder(config: DaemonConfig, inbox: Inbox) -> RecordSink:
    """The MCAP ``Recorder`` of the config's ``logging`` section (a ``NullRecorder`` when it is
    off); degradation and recovery are queued on ``inbox``."""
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
        )
    except OSError as error:
        raise ServiceError(f"logging.mcap_dir {settings.mcap_dir}: {error}") from None


def initial_plan(
    config: DaemonConfig,
    store: StateStore,
    plans: PlanBook,
    replanner: Replanner,
    persisted: PersistedState | None,
) -> ActivePlan:
    """The cached plan of the last run when it still fits, else the configured map planned now
    in the replanner's worker (and cached)."""
    map_path = Path(config.map)
    cached = store.load_plan(persisted, map_path)
    if cached is not None:
        log.info("resuming cached plan %s", cached.plan_id)
        return cached
    if not map_path.is_file():
        raise ServiceError(f"{config.source}: map: {map_path} not found")
    result = replanner.plan_now(plans.request("startup", map_path=str(map_path)))
    if not result.ok:
        raise ServiceError(f"{config.source}: map: {result.error}")
    active = plans.from_result(result, str(map_path))
    store.save_plan(active)
    return active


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
