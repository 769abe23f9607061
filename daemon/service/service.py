"""The patrol daemon: ``PatrolService`` (start / run / stop) and the ``fare-patrol daemon`` command.

Lifecycle (uvicorn-style: signal handlers only set a flag):

* ``start()``: state dir, persisted state, the map and a plan (the cached plan when the map
  content and planner options are unchanged since the last run, else planned in the
  replanner's worker process), the MCAP recorder, the Zenoh bus, the liveliness token
  ``fare/<id>/alive/daemon``, subscriptions (bridge pose, goal status, clock; bridge
  liveliness), queryables (``patrol/status``, ``patrol/plan``; and, only when remote commands
  are enabled, ``cmd/pause``, ``cmd/resume``, ``cmd/replan`` and the map upload ``map``), the
  APScheduler jobs, then ``READY=1`` + ``STATUS=`` to systemd.
* ``run()``: one thread owns the state machine (``daemon.patrol.step``) and the revisit
  monitor. Bus callbacks only decode (``protocol.Decoder``: bad input is counted, never
  raised) and queue (goal statuses and liveliness on a queue served before the poses); the loop
  takes queue items as they come (so a reached goal is followed by the next goal at once) and
  ticks every ``tick_interval_s`` (timeouts, at-least-once re-sends); it carries out the commands
  ``step`` returns. Periodic jobs (revisit check, status publish, map-file check, state save,
  watchdog) run on a ``BackgroundScheduler`` and hand their work to the loop through the same
  queue, except the map check (stat + hash) and the watchdog, which run in the job thread.
* ``stop()``: cancel the goal, last status, stop jobs and the planner worker, persist state,
  close the recorder (a complete, indexed MCAP), close the bus; ``STOPPING=1`` first.

Time: the daemon follows the bridge clock (``daemon.clock.BridgeClock``, like ROS
``use_sim_time``), so goal timeouts and bridge-silence detection work under a fast simulator.
``WATCHDOG=1`` is sent every ``WATCHDOG_USEC / 2`` while the loop iterates.
"""

from __future__ import annotations

import base64
import binascii
import contextlib
import hashlib
import json
import logging
import math
import os
import queue
import secrets
import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from pydantic import BaseModel

from fare_patrol.daemon import patrol as pm
from fare_patrol.daemon.bus.base import Bus, Subscription
from fare_patrol.daemon.clock import BridgeClock, Clock, MonotonicClock
from fare_patrol.daemon.config import DaemonConfig
from fare_patrol.daemon.plans import plan_message
from fare_patrol.daemon.protocol import (
    Alert,
    Cancel,
    CommandReply,
    Decoder,
    Goal,
    GoalStatus,
    Keys,
    MapUpload,
    PatrolEvent,
    PatrolStatus,
    PlanMessage,
    RobotPose,
)
from fare_patrol.daemon.protocol import Clock as ClockMessage
from fare_patrol.daemon.service.map_watch import MapWatcher, image_sha256, map_digest
from fare_patrol.daemon.service.replanner import PlanRequest, PlanResult, Replanner
from fare_patrol.daemon.service.systemd import notify, watchdog_interval_s
from fare_patrol.daemon.service.uploads import upload_path
from fare_patrol.planner.grid import Cell, OccupancyGrid, Point
from fare_patrol.planner.types import PatrolPlan

log = logging.getLogger("fare-patrol")

# MapUpload.image_format -> the magic bytes its image must start with (PGM: ASCII P2 or
# binary P5; PNG: the signature), so a declared format never hides another decoder's input.
_UPLOAD_MAGICS: dict[str, tuple[bytes, ...]] = {
    "pgm": (b"P2", b"P5"),
    "png": (b"\x89PNG\r\n\x1a\n",),
}


def _image_kind(image: bytes) -> str:
    """A short name for what an uploaded image's first bytes look like (for the reply)."""
    if image[:2] in (b"P2", b"P5"):
        return "PGM"
    if image[:2] in (b"P3", b"P6"):
        return "PPM"
    if image.startswith(b"\x89PNG"):
        return "PNG"
    return f"something else (starts with {image[:8]!r})"


STATE_FILE = "state.json"
PLAN_CACHE = "plan.json"
"""The cached plan: ``planner.plan_io`` JSON (never a pickle) plus the daemon's fields."""
LEGACY_PLAN_CACHE = "plan.pkl"
"""The pickle cache of earlier versions: never loaded, removed at start."""
STATE_VERSION = 1


class ServiceError(Exception):
    """The daemon cannot start (one-line message)."""


@dataclass(eq=False)
class _Reply:
    done: threading.Event = field(default_factory=threading.Event)
    body: bytes = b""


class GeodesicNearest:
    """``(x_m, y_m) -> index`` of the plan's waypoint nearest by path length (not straight
    line) on the plan's reachable free space (``planner.free_space``, the planner's own
    8-connected graph of ``planner.paths``): one single-source Dijkstra from the robot's
    cell, the waypoint with the smallest distance wins (lowest index on ties).

    Built lazily at the first call (free space and graph: about 0.1 s per million cells), so
    it costs only on resume and plan swap. ``None`` when the robot (or every waypoint) is off
    the graph farther than ``SNAP_CELLS``: the caller falls back to Euclidean distance.
    """

    SNAP_CELLS = 6

    def __init__(self, plan: PatrolPlan) -> None:
        self._plan = plan
        self._lock = threading.Lock()
        self._built = False
        self._mask: Any = None
        self._graph: Any = None
        self._nodes: list[int] = []
        self.calls = 0
        self.failures = 0

    def _node(self, x_m: float, y_m: float) -> int:
        import numpy as np

        grid, mask = self._plan.grid, self._mask
        cell = grid.world_to_cell(Point(x_m, y_m))
        if grid.in_bounds(cell) and mask[cell.row, cell.col]:
            return int(self._graph.node_of[cell.row, cell.col])
        radius = self.SNAP_CELLS
        r0, c0 = max(cell.row - radius, 0), max(cell.col - radius, 0)
        r1, c1 = min(cell.row + radius + 1, grid.rows), min(cell.col + radius + 1, grid.cols)
        if r0 >= r1 or c0 >= c1:
            return -1
        rows, cols = np.nonzero(mask[r0:r1, c0:c1])
        if rows.size == 0:
            return -1
        d2 = (rows + r0 - cell.row) ** 2 + (cols + c0 - cell.col) ** 2
        best = int(np.argmin(d2))
        if d2[best] > radius * radius:
            return -1
        snapped = Cell(int(rows[best] + r0), int(cols[best] + c0))
        return int(self._graph.node_of[snapped.row, snapped.col])

    def _build(self) -> None:
        from fare_patrol.planner.free_space import compute_free_space
        from fare_patrol.planner.paths import graph_of

        plan = self._plan
        free = compute_free_space(plan.grid, plan.options.robot.radius_m, plan.start)
        self._mask = free.reachable
        self._graph = graph_of(free.reachable)
        self._nodes = [self._node(w.x_m, w.y_m) for w in plan.waypoints]
        self._built = True

    def __call__(self, x_m: float, y_m: float) -> int | None:
        import numpy as np
        from scipy.sparse.csgraph import dijkstra

        with self._lock:
            self.calls += 1
            try:
                if not self._built:
                    self._build()
                source = self._node(x_m, y_m)
                if source < 0 or not any(node >= 0 for node in self._nodes):
                    return None
                dist = np.atleast_1d(dijkstra(self._graph.matrix, directed=True, indices=source))
                by_waypoint = [float(dist[n]) if n >= 0 else math.inf for n in self._nodes]
            except Exception:  # noqa: BLE001 - a geometry problem: fall back to Euclidean
                self.failures += 1
                return None
        best = min(range(len(by_waypoint)), key=lambda i: (by_waypoint[i], i))
        return best if math.isfinite(by_waypoint[best]) else None


@dataclass(frozen=True, slots=True, eq=False)
class ActivePlan:
    """The plan being patrolled, with what is needed to publish, record and persist it."""

    plan_id: str
    plan: PatrolPlan
    grid: OccupancyGrid
    map_sha256: str
    content_digest: str
    map_path: str
    nearest: GeodesicNearest | None = None

    @property
    def ref(self) -> pm.PlanRef:
        return pm.PlanRef.from_plan(self.plan, self.plan_id, self.nearest)


def _options_key(config: DaemonConfig) -> str:
    return hashlib.sha256(repr(config.plan_options()).encode()).hexdigest()[:16]


def _atomic_write(path: Path, data: bytes) -> None:
    tmp = path.with_name(path.name + ".tmp")
    with tmp.open("wb") as handle:
        handle.write(data)
        handle.flush()
        os.fsync(handle.fileno())
    os.replace(tmp, path)


# --- systemd notification: best effort ----------------------------------------------------
def _notify(*lines: str) -> bool:
    try:
        return bool(notify(*lines))
    except Exception:  # noqa: BLE001 - systemd notification is best effort
        return False


# --- the service ---------------------------------------------------------------------------
class PatrolService:
    """The patrol daemon (see the module docstring). Thread-safe entry points:
    ``request_stop``, ``pause``, ``resume``, ``replan``, ``status``, ``add_listener``.

    ``bus``, ``clock`` and ``recorder`` may be injected (tests); otherwise a ``ZenohBus`` from
    the config, a ``BridgeClock`` (or wall clock) and a ``daemon.recorder.Recorder``.
    """

    def __init__(
        self,
        config: DaemonConfig,
        *,
        bus: Bus | None = None,
        clock: Clock | None = None,
        recorder: Any = None,
        wall: Callable[[], float] = time.monotonic,
        planner: str | None = None,
    ) -> None:
        self.config = config
        self.keys = Keys(config.robot_id)
        self._bus: Any = bus
        self._own_bus = bus is None
        if clock is None:
            clock = BridgeClock() if config.bridge.use_bridge_clock else MonotonicClock()
        self.clock: Clock = clock
        self.recorder: Any = recorder
        self._wall = wall
        self._planner = planner
        self.state_dir = Path(config.state_dir)
        self.patrol = pm.Patrol(policy=pm.Policy.from_config(config))
        self.active: ActivePlan | None = None
        self._pending: dict[str, ActivePlan] = {}
        self.monitor: Any = None
        self.replanner: Replanner | None = None
        self.watcher: MapWatcher | None = None
        self.map_path = Path(config.map)
        self._queue: queue.Queue[tuple[Any, ...]] = queue.Queue(maxsize=100_000)
        # goal statuses and liveliness jump the queue of poses: under load a status must not
        # wait behind a burst of poses while the robot stands idle at its goal
        self._urgent: deque[tuple[Any, ...]] = deque()
        self._monitor_on_bridge_clock = not isinstance(clock, BridgeClock)
        self._stop_flag = threading.Event()
        self._stopped = threading.Event()
        self._started = False
        self._scheduler: Any = None
        self._handles: list[Subscription] = []
        self._listeners: list[Callable[[str, BaseModel], None]] = []
        self._request_counter = 0
        self._session = secrets.token_hex(3)
        self._t0_wall = wall()
        self._heartbeat_wall = wall()
        self._last_tick_wall = 0.0
        self._status_bytes = b""
        self._plan_bytes = b""
        self._persisted: dict[str, Any] = {}
        self._bad_input_seen = 0
        self.active_alerts: dict[str, Alert] = {}
        # the last few, for an in-process user or a debugger (the record is the MCAP log);
        # short, so that they fill up within minutes and never read as memory growth
        self.alerts: deque[Alert] = deque(maxlen=100)
        self.events: deque[PatrolEvent] = deque(maxlen=100)
        self.decoders: dict[str, Decoder[Any]] = {
            "pose": Decoder(RobotPose),
            "status": Decoder(GoalStatus),
            "clock": Decoder(ClockMessage),
            "map": Decoder(
                MapUpload, max_bytes=config.remote_commands.max_map_bytes * 4 // 3 + 65536
            ),
        }
        self.stats: dict[str, float] = {
            "poses": 0,
            "pose_latency_max_s": 0.0,
            "pose_latency_sum_s": 0.0,
            "queue_full": 0,
            "plans": 0,
            "replans_failed": 0,
            "state_save_errors": 0,
            "publish_errors": 0,
            "watchdog_pings": 0,
            "loop_iterations": 0,
            "status_latency_max_s": 0.0,
            "goals_resent": 0,
        }

    # --- small helpers --------------------------------------------------------------------
    def now_s(self) -> float:
        """Bridge time; before the bridge clock is heard, wall seconds since start (the state
        machine's time line: it times the start-up ``bridge_lost`` alert)."""
        if isinstance(self.clock, BridgeClock) and not self.clock.synced:
            return self._wall() - self._t0_wall
        return self.clock.now_s()

    def stamp_s(self) -> float:
        """The ``stamp_s`` of everything published and recorded: bridge time, and 0 before
        the bridge clock is heard (bridge time is unknown then), so stamps never run
        backwards across the first clock message."""
        if isinstance(self.clock, BridgeClock) and not self.clock.synced:
            return 0.0
        return max(0.0, self.clock.now_s())

    def add_listener(self, listener: Callable[[str, BaseModel], None]) -> None:
        """``listener(key, message)`` for every message sent or received (loop thread)."""
        self._listeners.append(listener)

    def _notify_listeners(self, key: str, message: BaseModel) -> None:
        for listener in list(self._listeners):
            try:
                listener(key, message)
            except Exception:
                log.exception("listener failed")

    def _put(self, item: tuple[Any, ...]) -> None:
        try:
            self._queue.put_nowait(item)
        except queue.Full:
            self.stats["queue_full"] += 1

    def _put_urgent(self, item: tuple[Any, ...]) -> None:
        """Queue ``item`` ahead of the poses (and wake the loop)."""
        self._urgent.append(item)
        with contextlib.suppress(queue.Full):  # a full queue: the loop is awake anyway
            self._queue.put_nowait(("wake",))

    def _drain_urgent(self) -> None:
        for _ in range(1024):
            try:
                item = self._urgent.popleft()
            except IndexError:
                return
            self._handle(item)

    def _publish(self, key: str, message: BaseModel, stamp_s: float | None = None) -> None:
        payload = message.model_dump_json().encode()
        try:
            self._bus.publish(key, payload)
        except Exception as error:  # noqa: BLE001 - a dead session must not stop the patrol
            self.stats["publish_errors"] += 1
            log.warning("publish on %s failed: %s", key, error)
        self.recorder.record(key, message, stamp_s=stamp_s)
        self._notify_listeners(key, message)

    # --- start ----------------------------------------------------------------------------
    def start(self) -> None:
        """Load map and plan, open the bus, declare everything, READY=1. Raises ServiceError."""
        try:
            self.state_dir.mkdir(parents=True, exist_ok=True)
        except OSError as error:
            raise ServiceError(f"state_dir {self.state_dir}: {error}") from None
        self._persisted = self._load_state()
        with contextlib.suppress(OSError):  # the old pickle cache is never loaded
            (self.state_dir / LEGACY_PLAN_CACHE).unlink(missing_ok=True)
        self.replanner = Replanner(self._on_plan_result)
        self.active = self._initial_plan()
        self.watcher = MapWatcher(self.map_path, self.active.content_digest)
        if self.recorder is None:
            self.recorder = self._open_recorder()
        stamp = self.stamp_s()
        self.recorder.record_map(self.active.grid, stamp_s=stamp)
        self.recorder.record_plan(self._plan_message(self.active, stamp))
        self.monitor = self._make_monitor(self.active)
        self._restore_monitor()
        now = self.now_s()
        if self._bus is None:
            self._bus = self._open_bus()
        self._declare()
        loops = int(self._persisted.get("loop_count", 0)) if self._persisted else 0
        self._apply(
            pm.Start(now, self._wall(), self.active.ref, loop_count=loops, session=self._session)
        )
        self._publish_plan()
        self._publish_status()
        self._start_scheduler()
        self._started = True
        _notify("READY=1", f"MAINPID={os.getpid()}", f"STATUS={self._status_line()}")
        log.info(
            "started: plan %s, %d waypoints", self.active.plan_id, len(self.active.plan.waypoints)
        )

    def _open_bus(self) -> Any:
        from fare_patrol.daemon.bus.zenoh import ZenohBus

        try:
            return ZenohBus.open(self.config.zenoh_settings())
        except Exception as error:  # noqa: BLE001 - config or network failure: one line
            raise ServiceError(
                f"{self.config.source}: zenoh: {' '.join(str(error).split())}"
            ) from None

    def _open_recorder(self) -> Any:
        from fare_patrol.daemon.recording.recorder import NullRecorder, Recorder

        if not self.config.logging.enabled:
            return NullRecorder()

        logging_config = self.config.logging
        try:
            return Recorder(
                Path(logging_config.mcap_dir),
                self.config.robot_id,
                rotate_bytes=int(logging_config.rotate_mb * 2**20),
                rotate_s=logging_config.rotate_s,
                flush_interval_s=logging_config.flush_interval_s,
                on_degraded=lambda why: self._put(("degraded", why)),
                on_recovered=lambda path: self._put(("recovered", str(path))),
                **self._recorder_time_line(),  # foxglove: log_time on the daemon's time line
            )
        except OSError as error:
            raise ServiceError(f"logging.mcap_dir {logging_config.mcap_dir}: {error}") from None

    def _recorder_time_line(self) -> dict[str, Any]:
        """foxglove: following a bridge clock, MCAP log times are the daemon's bridge time
        line (``stamp_s``: monotonic across bridge restarts), so a viewer plays a fast
        simulation at the robot's speed; otherwise wall time."""
        if not isinstance(self.clock, BridgeClock):
            return {}
        return {"log_ns": lambda: int(self.stamp_s() * 1e9), "time_base": "bridge"}

    def _restore_monitor(self) -> None:
        """Apply the persisted revisit snapshot when it is of the current plan."""
        revisit_state = self._persisted.get("revisit")
        active = self.active
        fits = active is not None and self._persisted.get("plan_id") == active.plan_id
        if fits and revisit_state:
            with contextlib.suppress(Exception):
                self.monitor.restore(revisit_state)

    def _monitor_to_bridge_clock(self) -> None:
        """At the first bridge clock: start the revisit monitor afresh on the bridge's time
        line (it was built before bridge time was known, with a baseline of 0, so a daemon
        started while the bridge clock reads T would report every place idle for T)."""
        self._monitor_on_bridge_clock = True
        if self.active is None:
            return
        self.monitor = self._make_monitor(self.active)
        self._restore_monitor()

    def _make_monitor(self, active: ActivePlan) -> Any:
        from fare_patrol.daemon.revisit import RevisitMonitor

        return RevisitMonitor(
            active.grid,
            active.plan,
            active.plan_id,
            deadline_factor=self.config.revisit.deadline_factor,
            clock=self.clock,
            robot_id=self.config.robot_id,
        )

    def _request(self, reason: str, **kwargs: Any) -> PlanRequest:
        self._request_counter += 1
        if self._planner:
            kwargs["planner"] = self._planner
        return PlanRequest(self._request_counter, self.config.plan_options(), reason, **kwargs)

    def _initial_plan(self) -> ActivePlan:
        cached = self._load_cached_plan()
        if cached is not None:
            log.info("resuming cached plan %s", cached.plan_id)
            return cached
        assert self.replanner is not None
        if not self.map_path.is_file():
            raise ServiceError(f"{self.config.source}: map: {self.map_path} not found")
        result = self.replanner.plan_now(self._request("startup", map_path=str(self.map_path)))
        if not result.ok:
            raise ServiceError(f"{self.config.source}: map: {result.error}")
        active = self._active_from(result)
        self._save_plan_cache(active)
        return active

    def _active_from(self, result: PlanResult) -> ActivePlan:
        assert result.plan is not None and result.grid is not None
        self.stats["plans"] += 1
        for note in result.plan.notes:
            if note.startswith("warning: "):  # e.g. walls greyed into unknown (docs/maps.md)
                log.warning("plan %s: %s", result.plan_id, note.removeprefix("warning: "))
        return ActivePlan(
            result.plan_id,
            result.plan,
            result.grid,
            result.map_sha256,
            result.content_digest,
            result.map_path or str(self.map_path),
            GeodesicNearest(result.plan),
        )

    def _declare(self) -> None:
        bus, keys = self._bus, self.keys
        handles = self._handles
        handles.append(bus.declare_token(keys.alive_daemon))
        handles.append(bus.subscribe(keys.clock, self._on_clock))
        handles.append(bus.subscribe(keys.pose, self._on_pose))
        handles.append(bus.subscribe(keys.status, self._on_status))
        handles.append(bus.watch_liveliness(keys.alive_bridge, self._on_bridge_liveliness))
        handles.append(bus.declare_queryable(keys.patrol_status, lambda _k, _p: self._status_bytes))
        handles.append(bus.declare_queryable(keys.patrol_plan, lambda _k, _p: self._plan_bytes))
        if self.config.remote_commands.enabled:
            for name, key in (
                ("pause", keys.cmd_pause),
                ("resume", keys.cmd_resume),
                ("replan", keys.cmd_replan),
                ("map", keys.map_upload),
            ):
                handles.append(bus.declare_queryable(key, self._command_handler(name)))
            handles.append(bus.subscribe(keys.map_upload, self._on_map_put))

    def _start_scheduler(self) -> None:
        from apscheduler.schedulers.background import BackgroundScheduler

        scheduler = BackgroundScheduler(
            job_defaults={"coalesce": True, "max_instances": 1, "misfire_grace_time": 5}
        )
        config = self.config
        scheduler.add_job(
            lambda: self._put(("job", "revisit")),
            "interval",
            seconds=config.revisit.check_interval_s,
        )
        scheduler.add_job(
            lambda: self._put(("job", "status")), "interval", seconds=config.status_interval_s
        )
        scheduler.add_job(self._check_map_file, "interval", seconds=config.map_watch_interval_s)
        scheduler.add_job(lambda: self._put(("job", "save")), "interval", seconds=30.0)
        interval = watchdog_interval_s()
        if interval is not None:
            scheduler.add_job(self._watchdog, "interval", seconds=interval)
            self._watchdog()
        scheduler.start()
        self._scheduler = scheduler

    # --- bus callbacks (bus threads: decode and queue only) -------------------------------
    def _on_clock(self, key: str, payload: bytes) -> None:
        message = self.decoders["clock"].decode(payload)
        if message is not None and isinstance(self.clock, BridgeClock):
            self.clock.update(message.sim_time_s, message.time_scale)

    def _on_pose(self, key: str, payload: bytes) -> None:
        message = self.decoders["pose"].decode(payload)
        if message is not None:
            self._put(("pose", message, self._wall()))

    def _on_status(self, key: str, payload: bytes) -> None:
        message = self.decoders["status"].decode(payload)
        if message is not None:
            self._put_urgent(("status", message, self._wall()))

    def _on_bridge_liveliness(self, key: str, alive: bool) -> None:
        self._put_urgent(("liveliness", alive))

    def _on_map_put(self, key: str, payload: bytes) -> None:
        self._put(("command", "map", payload, None))

    def _command_handler(self, name: str) -> Callable[[str, bytes], bytes | None]:
        def handle(key: str, payload: bytes) -> bytes | None:
            reply = _Reply()
            self._put(("command", name, payload, reply))
            if not reply.done.wait(timeout=2.0):
                return CommandReply(ok=False, command=name, message="daemon busy").to_bytes()
            return reply.body

        return handle

    def _on_plan_result(self, result: PlanResult) -> None:
        self._put(("plan", result))

    # --- periodic jobs that run in the scheduler thread -----------------------------------
    def _check_map_file(self) -> None:
        watcher = self.watcher
        try:
            if watcher is not None and watcher.check():
                self._put(("map_changed", str(watcher.path)))
        except Exception:
            log.exception("map check failed")

    def _watchdog(self) -> None:
        interval = watchdog_interval_s() or 1.0
        healthy = self._wall() - self._heartbeat_wall < max(
            interval, 4 * self.config.tick_interval_s
        )
        if healthy and _notify("WATCHDOG=1"):
            self.stats["watchdog_pings"] += 1

    # --- thread-safe requests ---------------------------------------------------------------
    def request_stop(self) -> None:
        """Ask ``run()`` to return (safe from a signal handler: only sets a flag)."""
        self._stop_flag.set()

    @property
    def stopping(self) -> bool:
        return self._stop_flag.is_set()

    def pause(self) -> None:
        self._put(("command", "pause", b"", None))

    def resume(self) -> None:
        self._put(("command", "resume", b"", None))

    def replan(self) -> None:
        self._put(("command", "replan", b"", None))

    # --- the loop -------------------------------------------------------------------------
    def run(self, until: Callable[[], bool] | None = None) -> None:
        """Process events until ``request_stop()`` (or ``until()`` is true); then returns."""
        if not self._started:
            raise RuntimeError("start() first")
        tick_s = self.config.tick_interval_s
        while not self._stop_flag.is_set():
            if until is not None and until():
                break
            self._heartbeat_wall = self._wall()
            self.stats["loop_iterations"] += 1
            try:
                item = self._queue.get(timeout=tick_s)
            except queue.Empty:
                item = None
            try:
                self._drain_urgent()
                if item is not None:
                    self._handle(item)
                    # drain what is already queued before the next tick (bounded); statuses
                    # and liveliness first, whenever they arrive
                    for _ in range(256):
                        self._drain_urgent()
                        try:
                            self._handle(self._queue.get_nowait())
                        except queue.Empty:
                            break
                wall = self._wall()
                if wall - self._last_tick_wall >= tick_s:
                    self._last_tick_wall = wall
                    self._apply(pm.Tick(self.now_s(), wall))
            except Exception:
                log.exception("error in the patrol loop")

    def pump(self, max_items: int = 10_000) -> int:
        """Handle what is queued now, then one tick; returns the items handled (tests)."""
        handled = 0
        while handled < max_items:
            self._drain_urgent()
            try:
                item = self._queue.get_nowait()
            except queue.Empty:
                break
            self._handle(item)
            handled += 1
        self._drain_urgent()
        self._apply(pm.Tick(self.now_s(), self._wall()))
        return handled

    def _handle(self, item: tuple[Any, ...]) -> None:
        kind = item[0]
        if kind == "wake":
            return
        if kind == "pose":
            self._handle_pose(item[1], item[2])
        elif kind == "status":
            status: GoalStatus = item[1]
            wall = self._wall()
            if len(item) > 2:
                latency = wall - float(item[2])
                self.stats["status_latency_max_s"] = max(
                    self.stats["status_latency_max_s"], latency
                )
            self.recorder.record(self.keys.status, status, stamp_s=status.stamp_s)
            self._notify_listeners(self.keys.status, status)
            self._apply(
                pm.GoalUpdate(self.now_s(), status.goal_id, status.state, status.reason, wall)
            )
        elif kind == "liveliness":
            self._apply(pm.BridgeLiveliness(self.now_s(), bool(item[1])))
        elif kind == "plan":
            self._handle_plan_result(item[1])
        elif kind == "map_changed":
            self._event("map_changed", f"map file {item[1]} changed; replanning")
            self._submit_replan("map_changed")
        elif kind == "command":
            self._handle_command(item[1], item[2], item[3])
        elif kind == "job":
            self._handle_job(item[1])
        elif kind == "degraded":
            self._raise("logging_degraded", "logging_degraded", f"MCAP logging degraded: {item[1]}")
        elif kind == "recovered":
            self._clear(
                "logging_degraded", "logging_degraded", f"MCAP logging recovered: {item[1]}"
            )

    def _handle_pose(self, pose: RobotPose, queued_wall: float) -> None:
        if isinstance(self.clock, BridgeClock) and not self.clock.synced:
            self.clock.update(pose.stamp_s, 1.0)  # until the bridge's Clock is heard
        if not self._monitor_on_bridge_clock and getattr(self.clock, "synced", True):
            self._monitor_to_bridge_clock()
        latency = self._wall() - queued_wall
        self.stats["poses"] += 1
        self.stats["pose_latency_sum_s"] += latency
        self.stats["pose_latency_max_s"] = max(self.stats["pose_latency_max_s"], latency)
        self.monitor.on_pose(pose)
        self.recorder.record(self.keys.pose, pose, stamp_s=pose.stamp_s)
        self.recorder.record_pose(pose)
        self._notify_listeners(self.keys.pose, pose)
        self._apply(pm.Pose(self.now_s(), self._wall(), pose.x_m, pose.y_m, pose.yaw_rad))

    def _handle_job(self, name: str) -> None:
        if name == "revisit":
            for alert in self.monitor.check():
                self._publish_alert(alert)
            report = self.monitor.report()
            self._publish(self.keys.patrol_revisit, report, report.stamp_s)
            self.recorder.record_revisit(report, self.monitor.cell_idleness)  # foxglove: heat
        elif name == "status":
            self._check_bad_input()
            self._publish_status()
        elif name == "save":
            self._save_state()

    # --- carrying out what step() says ----------------------------------------------------
    def _apply(self, event: pm.Event) -> None:
        before = self.patrol.state
        self.patrol, commands = pm.step(self.patrol, event)
        for command in commands:
            self._execute(command)
        if self.patrol.state != before:
            self._publish_status()
            _notify(f"STATUS={self._status_line()}")

    def _execute(self, command: pm.Command) -> None:
        now = self.stamp_s()
        if isinstance(command, pm.SendGoal):
            if command.resend:
                self.stats["goals_resent"] += 1
            goal = Goal(
                goal_id=command.goal_id,
                seq=command.seq,
                plan_id=command.plan_id,
                x_m=command.x_m,
                y_m=command.y_m,
                yaw_rad=command.yaw_rad,
                xy_tolerance_m=command.xy_tolerance_m,
                yaw_tolerance_rad=command.yaw_tolerance_rad,
                stamp_s=now,
            )
            self._publish(self.keys.goal, goal, now)
            self.recorder.record_goal(goal)  # foxglove: the current goal
        elif isinstance(command, pm.CancelGoal):
            self._publish(
                self.keys.cancel, Cancel(goal_id=command.goal_id, reason=command.reason), now
            )
        elif isinstance(command, pm.RaiseAlert):
            self._raise(command.kind, command.alert_id, command.message, command.waypoint_index)
        elif isinstance(command, pm.ClearAlert):
            self._clear(command.kind, command.alert_id, command.message, command.waypoint_index)
        elif isinstance(command, pm.Emit):
            self._event(command.kind, command.message, command.data)
            if command.kind == "loop_completed":
                self._save_state()
        elif isinstance(command, pm.ActivatePlan):
            self._activate(command.plan_id)

    def _event(self, kind: str, message: str, data: dict[str, Any] | None = None) -> None:
        now = self.stamp_s()
        event = PatrolEvent(
            robot_id=self.config.robot_id,
            stamp_s=now,
            kind=kind,
            message=message[:2048],
            data=data or {},
        )
        self.events.append(event)
        self._publish(self.keys.patrol_event, event, now)
        self.recorder.record_log("INFO", f"{kind}: {message}", stamp_s=now)
        log.info("%s: %s", kind, message)

    def _raise(self, kind: str, alert_id: str, message: str, index: int | None = None) -> None:
        self._publish_alert(self._alert(kind, alert_id, message, index, active=True))

    def _clear(self, kind: str, alert_id: str, message: str, index: int | None = None) -> None:
        if alert_id not in self.active_alerts:
            return
        self._publish_alert(self._alert(kind, alert_id, message, index, active=False))

    def _alert(
        self, kind: str, alert_id: str, message: str, index: int | None, *, active: bool
    ) -> Alert:
        return Alert(
            robot_id=self.config.robot_id,
            alert_id=alert_id,
            kind=kind,  # type: ignore[arg-type]
            active=active,
            stamp_s=self.stamp_s(),
            message=message[:2048],
            waypoint_index=index,
        )

    def _publish_alert(self, alert: Alert) -> None:
        # publish (and tell the listeners) first, then show it in ``active_alerts``: whoever
        # sees it there can rely on the alert having been sent and observed
        self.alerts.append(alert)
        self._publish(self.keys.patrol_alert, alert, alert.stamp_s)
        self.recorder.record_alert(alert)  # foxglove: alerts as annotations
        if alert.active:
            self.active_alerts[alert.alert_id] = alert
        else:
            self.active_alerts.pop(alert.alert_id, None)
        level = "WARNING" if alert.active else "INFO"
        text = f"alert {'raised' if alert.active else 'cleared'}: {alert.kind}: {alert.message}"
        self.recorder.record_log(level, text, stamp_s=alert.stamp_s)
        log.log(logging.WARNING if alert.active else logging.INFO, "%s", text)

    def _check_bad_input(self) -> None:
        total = sum(decoder.rejected_total for decoder in self.decoders.values())
        if total > self._bad_input_seen:
            detail = "; ".join(
                f"{name}: {decoder.rejected_total} ({decoder.last_error})"
                for name, decoder in self.decoders.items()
                if decoder.rejected_total
            )
            self._raise("bad_input", "bad_input", f"rejected messages: {detail}")
        else:
            self._clear("bad_input", "bad_input", "no new rejected messages")
        self._bad_input_seen = total

    # --- plans ----------------------------------------------------------------------------
    def _submit_replan(self, reason: str) -> None:
        assert self.replanner is not None
        self.replanner.submit(self._request(reason, map_path=str(self.map_path)))

    def _handle_plan_result(self, result: PlanResult) -> None:
        if not result.ok:
            self.stats["replans_failed"] += 1
            message = (
                f"replan ({result.request.reason}) failed, keeping the old plan: {result.error}"
            )
            self._raise("replan_failed", "replan_failed", message)
            self._event("replan_failed", message)
            return
        active = self._active_from(result)
        if result.request.save_to is not None and result.map_path:
            # an accepted upload becomes the map the daemon watches from now on
            self.map_path = Path(result.map_path)
            self.watcher = MapWatcher(self.map_path)
        self._clear("replan_failed", "replan_failed", f"new plan {active.plan_id}")
        self._pending[active.plan_id] = active
        self._event(
            "plan_ready",
            f"plan {active.plan_id} ({result.request.reason}) in {result.compute_s:.1f} s",
            {
                "plan_id": active.plan_id,
                "map_sha256": active.map_sha256,
                "reason": result.request.reason,
            },
        )
        self._apply(pm.NewPlan(self.now_s(), active.ref))

    def _activate(self, plan_id: str) -> None:
        active = self._pending.pop(plan_id, None)
        if active is None:
            return
        self._pending.clear()  # older pending plans were superseded
        previous = self.active
        self.active = active
        now = self.stamp_s()
        if previous is None or previous.grid is not active.grid:
            self.recorder.record_map(active.grid, stamp_s=now)
        self.recorder.record_plan(self._plan_message(active, now))
        self.monitor.swap_plan(active.plan, active.plan_id, active.grid)
        self._save_plan_cache(active)
        self._save_state()
        self._publish_plan()

    def _plan_message(self, active: ActivePlan, stamp_s: float) -> PlanMessage:
        return plan_message(
            active.plan, active.plan_id, self.config.robot_id, active.map_sha256, stamp_s
        )

    def _publish_plan(self) -> None:
        active = self.active
        assert active is not None
        message = self._plan_message(active, self.stamp_s())
        self._plan_bytes = message.to_bytes()
        self._publish(self.keys.patrol_plan, message, message.stamp_s)

    # --- commands -------------------------------------------------------------------------
    def _handle_command(self, name: str, payload: bytes, reply: _Reply | None) -> None:
        ok, text = True, ""
        now = self.now_s()
        if name == "pause":
            self._apply(pm.Pause(now))
            text = "paused"
        elif name == "resume":
            self._apply(pm.Resume(now))
            text = "resumed" if self.patrol.state != pm.PatrolState.PAUSED else "still paused"
        elif name == "replan":
            self._submit_replan("operator")
            text = "replanning"
        elif name == "map":
            ok, text = self._accept_upload(payload)
        if reply is not None:
            reply.body = CommandReply(
                ok=ok, command=name, state=self.patrol.state.value, message=text
            ).to_bytes()
            reply.done.set()

    def _accept_upload(self, payload: bytes) -> tuple[bool, str]:
        upload = self.decoders["map"].decode(payload)
        if upload is None:
            return False, f"rejected: {self.decoders['map'].last_error}"
        try:
            image = base64.b64decode(upload.image_b64, validate=True)
        except (binascii.Error, ValueError):
            return self._refuse_upload("invalid", "image_b64 is not base64")
        limit = self.config.remote_commands.max_map_bytes
        if len(image) > limit:
            return self._refuse_upload("oversized", f"image of {len(image)} bytes > {limit}")
        if not image.startswith(_UPLOAD_MAGICS[upload.image_format]):
            found = _image_kind(image)
            return self._refuse_upload(
                "invalid",
                f"image_format {upload.image_format!r} but the image bytes are {found}",
            )
        try:
            target = upload_path(self.state_dir, upload.name)
            target.parent.mkdir(parents=True, exist_ok=True)
        except (ValueError, OSError) as error:
            return False, f"rejected: {error}"
        assert self.replanner is not None
        self.replanner.submit(
            self._request(
                "upload",
                yaml_text=upload.yaml_text,
                image=image,
                label=f"upload:{upload.name}",
                save_to=str(target),
            )
        )
        self._event("map_uploaded", f"map {upload.name} ({len(image)} bytes) accepted for planning")
        return True, "accepted; planning"

    def _refuse_upload(self, reason: str, detail: str) -> tuple[bool, str]:
        """Count a refused upload with the map decoder's rejections (-> ``bad_input`` alert)."""
        self.decoders["map"].reject(reason, f"upload: {detail}")
        return False, f"rejected: {detail}"

    # --- status ---------------------------------------------------------------------------
    def _status_line(self) -> str:
        p = self.patrol
        count = len(self.active.plan.waypoints) if self.active else 0
        alerts = len(self.active_alerts)
        return f"{p.state.value} wp {p.index}/{count} loops {p.loop_count} alerts {alerts}"

    def status(self) -> PatrolStatus:
        """The current ``PatrolStatus`` (what ``patrol/status`` publishes)."""
        p = self.patrol
        active = self.active
        worst = 0.0
        planned = float(active.plan.metrics.revisit_time_s) if active else 0.0
        deadline = planned * self.config.revisit.deadline_factor
        with contextlib.suppress(Exception):
            worst = float(self.monitor.report().worst_idleness_s) if self.monitor else 0.0
        return PatrolStatus(
            robot_id=self.config.robot_id,
            stamp_s=self.stamp_s(),
            state=p.state.value,
            plan_id=active.plan_id if active else "",
            map_sha256=active.map_sha256 if active else "",
            waypoint_index=p.index,
            waypoint_count=len(active.plan.waypoints) if active else 0,
            goal_id=p.goal_id,
            loop_count=p.loop_count,
            last_loop_time_s=p.last_loop_time_s,
            planned_revisit_s=planned,
            worst_idleness_s=worst if math.isfinite(worst) else 0.0,
            deadline_s=deadline,
            bridge_alive=p.bridge_alive is not False and p.last_pose is not None,
            active_alerts=sorted(self.active_alerts),
            detail=", ".join(sorted(p.pause_reasons)),
            goals_sent=p.goals_sent,
            goals_resent=p.goals_resent,
            goals_reached_by_pose=p.goals_reached_by_pose,
        )

    def _publish_status(self) -> None:
        status = self.status()
        self._status_bytes = status.to_bytes()
        self._publish(self.keys.patrol_status, status, status.stamp_s)
        self.recorder.record_status(status)  # foxglove: /patrol/status for any robot

    # --- persisted state (issue 6: a SIGKILLed daemon resumes) -----------------------------
    def _load_state(self) -> dict[str, Any]:
        path = self.state_dir / STATE_FILE
        try:
            data = json.loads(path.read_text(encoding="utf-8"))
        except (OSError, ValueError):
            return {}
        if not isinstance(data, dict) or data.get("version") != STATE_VERSION:
            return {}
        if data.get("robot_id") != self.config.robot_id:
            return {}
        return data

    def _save_state(self) -> None:
        active = self.active
        if active is None:
            return
        snapshot: Any = {}
        with contextlib.suppress(Exception):
            snapshot = self.monitor.snapshot() if self.monitor else {}
        state = {
            "version": STATE_VERSION,
            "robot_id": self.config.robot_id,
            "plan_id": active.plan_id,
            "map_sha256": active.map_sha256,
            "content_digest": active.content_digest,
            "map_path": active.map_path,
            "options_key": _options_key(self.config),
            "loop_count": self.patrol.loop_count,
            "waypoint_index": self.patrol.index,
            "stamp_s": self.stamp_s(),
            "revisit": snapshot,
        }
        try:
            _atomic_write(self.state_dir / STATE_FILE, json.dumps(state).encode())
        except (OSError, TypeError, ValueError) as error:
            self.stats["state_save_errors"] += 1
            log.warning("saving state failed: %s", error)

    def _save_plan_cache(self, active: ActivePlan) -> None:
        """Write the plan as ``planner.plan_io`` JSON plus a ``daemon`` section (plan id, map
        digests, options key); never a pickle."""
        from fare_patrol.planner.plan_io import plan_to_json

        try:
            data = plan_to_json(active.plan, active.map_path)
            data["daemon"] = {
                "plan_id": active.plan_id,
                "map_sha256": active.map_sha256,
                "image_sha256": image_sha256(active.map_path),
                "content_digest": active.content_digest,
                "map_path": active.map_path,
                "options_key": _options_key(self.config),
            }
            _atomic_write(self.state_dir / PLAN_CACHE, json.dumps(data).encode())
        except (OSError, TypeError, ValueError) as error:
            self.stats["state_save_errors"] += 1
            log.warning("saving the plan cache failed: %s", error)

    def _load_cached_plan(self) -> ActivePlan | None:
        """The plan of the last run, if the map content and planner options are unchanged.

        The cache is JSON (``planner.plan_io``); the map is loaded again from its file and
        must have the sha256 recorded with the plan, so a cache never stands for another map.
        Anything that does not fit (damaged, other plan id, options, map) means: plan afresh.
        """
        from fare_patrol.planner.map_io import load_map
        from fare_patrol.planner.plan_io import plan_from_file, read_plan

        path = self.state_dir / PLAN_CACHE
        if not path.is_file() or not self._persisted:
            return None
        try:
            plan_file = read_plan(path)
            extra = plan_file.data.get("daemon")
            if not isinstance(extra, dict):
                return None
            plan_id = str(extra.get("plan_id", ""))
            if not plan_id or plan_id != self._persisted.get("plan_id"):
                return None
            if extra.get("options_key") != _options_key(self.config):
                return None
            map_path = Path(str(extra.get("map_path", "")))
            if map_path != self.map_path and not map_path.resolve().is_relative_to(
                self.state_dir.resolve()
            ):
                return None
            digest = map_digest(map_path)
            if not digest or digest != extra.get("content_digest"):
                return None
            grid = load_map(map_path)
            if not grid.sha256 or grid.sha256 != extra.get("image_sha256"):
                return None
            map_info = plan_file.data.get("map", {})
            if (map_info.get("rows"), map_info.get("cols")) != grid.shape:
                return None
            plan = plan_from_file(plan_file, grid)
        except Exception as error:  # noqa: BLE001 - a damaged cache is ignored: plan afresh
            log.info("plan cache not used: %s", " ".join(str(error).split())[:300])
            return None
        self.map_path = map_path
        return ActivePlan(
            plan_id,
            plan,
            grid,
            str(extra.get("map_sha256", "")),
            digest,
            str(map_path),
            GeodesicNearest(plan),
        )

    # --- stop -----------------------------------------------------------------------------
    def stop(self, timeout_s: float | None = None) -> None:
        """Cancel the goal, finish the MCAP, close everything (idempotent; bounded time)."""
        if self._stopped.is_set():
            return
        self._stopped.set()
        self._stop_flag.set()
        _notify("STOPPING=1", "STATUS=stopping")
        deadline = time.monotonic() + (timeout_s or self.config.stop_timeout_s)
        if self._started:
            with contextlib.suppress(Exception):
                self._apply(pm.Stop(self.now_s()))
            with contextlib.suppress(Exception):
                self._publish_status()
        if self._scheduler is not None:
            with contextlib.suppress(Exception):
                self._scheduler.shutdown(wait=False)
        if self.replanner is not None:
            self.replanner.close(wait=False)
        if self._started:
            self._save_state()
        for handle in self._handles:
            with contextlib.suppress(Exception):
                handle.undeclare()
        self._handles.clear()
        if self.recorder is not None:
            closer = threading.Thread(
                target=self.recorder.close, name="recorder-close", daemon=True
            )
            closer.start()
            closer.join(timeout=max(0.1, deadline - time.monotonic()))
        if self._own_bus and self._bus is not None:
            with contextlib.suppress(Exception):
                self._bus.close()
        log.info("stopped")
