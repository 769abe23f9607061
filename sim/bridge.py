"""The simulator as a motion bridge: ``World`` behind the ``daemon.protocol`` wire contract.

``SimBridge(bus, grid, robot_id, config)`` subscribes to ``Keys.goal`` / ``Keys.cancel``,
publishes ``RobotPose`` (``pose_rate_hz`` of sim time, default 20), ``Clock``
(``clock_rate_hz``, default 10) and a ``GoalStatus`` on every transition, each with the run's
``session`` id (a fresh one at start and after every injected death), and holds the
liveliness token ``Keys.alive_bridge`` while it runs. Payloads are decoded with
``daemon.protocol.Decoder``: malformed, oversized and wrong-version messages are counted (see
``stats()``) and otherwise ignored, so the bridge keeps working whatever it is sent.

Time: sim time advances only in fixed ``dt_s`` steps of ``World``. In real-time mode a thread
paces the steps so that sim time runs at ``time_scale`` x wall time (the only use of wall time);
if the machine cannot keep up for more than ``max_lag_s`` of wall time, the clock slips
(sim time is not made up in a burst; ``stats()['slipped_wall_s']``). In manual mode
(``SimConfig(manual=True)``) there is no thread and ``advance(sim_s)`` steps the world
synchronously, for deterministic tests.

Threads: bus callbacks decode and queue messages and wake the loop; a goal without an injected
delay is answered ``accepted`` right in the callback (under the bridge lock, so the world is
never changed by two threads at once), and the loop thread plans it (``active`` or
``failed``) and does everything else.

Goals are idempotent by ``goal_id`` (the daemon re-sends a goal it has no status for): a goal
with the id of the goal waiting, being driven or recently finished is not restarted and does
not preempt anything; its current status is published again (``stats()['duplicate_goals']``).
"""

from __future__ import annotations

import math
import secrets
import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from typing import Any, Protocol

from fare_patrol.daemon.protocol import (
    Cancel,
    Clock,
    Decoder,
    Goal,
    GoalStatus,
    Keys,
    Message,
    RobotPose,
)
from fare_patrol.planner.errors import StartNotNavigable
from fare_patrol.planner.free_space import compute_free_space, start_pose
from fare_patrol.planner.grid import FREE, OccupancyGrid, Pose
from fare_patrol.planner.paths import graph_of
from fare_patrol.planner.types import FreeSpace
from fare_patrol.sim.faults import FaultDice, SimFaults
from fare_patrol.sim.kinematics import Limits, RobotState
from fare_patrol.sim.world import GoalRequest, World


class BusLike(Protocol):
    """The part of ``daemon.bus.base.Bus`` the bridge uses (sim must not import daemon.bus)."""

    def publish(self, key_expr: str, payload: bytes) -> None: ...

    def subscribe(self, key_expr: str, handler: Callable[[str, bytes], None]) -> Any: ...

    def declare_token(self, key_expr: str) -> Any: ...

    def close(self) -> None: ...


@dataclass(frozen=True, slots=True)
class SimConfig:
    """How the simulator runs; every rate and time is in sim time."""

    time_scale: float = 1.0
    dt_s: float = 0.025
    pose_rate_hz: float = 20.0
    clock_rate_hz: float = 10.0
    limits: Limits = field(default_factory=Limits)
    robot_radius_m: float = 0.15
    start: Pose | None = None
    faults: SimFaults = field(default_factory=SimFaults)
    manual: bool = False
    max_lag_s: float = 0.25

    def __post_init__(self) -> None:
        for name in ("time_scale", "dt_s", "pose_rate_hz", "clock_rate_hz", "max_lag_s"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0.0):
                raise ValueError(f"SimConfig.{name} must be finite and > 0, got {value}")
        if not (math.isfinite(self.robot_radius_m) and self.robot_radius_m >= 0.0):
            raise ValueError(f"SimConfig.robot_radius_m must be >= 0, got {self.robot_radius_m}")


_MIN_WAIT_S = 0.004
"""Shortest sleep of the pacing loop: at high time scales several steps run per wake-up."""


class SimBridge:
    """Simulated robot + motion bridge on ``bus`` (see the module docstring).

    ``bus_factory``, when given, is used to reopen the session after an injected death (the
    bridge then closes its bus when it dies and when it stops); without it the bridge only
    undeclares its token and subscriptions, and never closes the bus it was given.
    """

    def __init__(
        self,
        bus: BusLike,
        grid: OccupancyGrid,
        robot_id: str,
        config: SimConfig | None = None,
        *,
        bus_factory: Callable[[], BusLike] | None = None,
    ) -> None:
        self.config = config or SimConfig()
        self.keys = Keys(robot_id)
        self.robot_id = robot_id
        self.grid = grid
        self.bus: BusLike | None = bus
        self._bus_factory = bus_factory
        cfg = self.config
        self.free_space = _free_space(grid, cfg.robot_radius_m, cfg.start)
        start = cfg.start or start_pose(self.free_space)
        self.faults: SimFaults = cfg.faults
        self.world = World(
            grid,
            self.free_space.traversable,
            RobotState(start.x_m, start.y_m, start.yaw_rad),
            cfg.limits,
            cfg.dt_s,
            blocked=self.faults.blocked_reason if self.faults.blocked else None,
        )
        graph_of(self.free_space.traversable)  # build the path graph now, not at the first goal
        self.goal_decoder: Decoder[Goal] = Decoder(Goal)
        self.cancel_decoder: Decoder[Cancel] = Decoder(Cancel)
        self._dice = FaultDice(self.faults)
        self._lock = threading.RLock()
        self._inbox: deque[tuple[float, Message]] = deque()
        self._outbox: deque[tuple[float, str, bytes]] = deque()
        self._wake = threading.Event()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._handles: list[Any] = []
        self._token: Any = None
        self._next_pose_s = 0.0
        self._next_clock_s = 0.0
        self._stalls_done: set[int] = set()
        self.dead = False
        self.running = False
        self.published = {"pose": 0, "clock": 0, "status": 0}
        self.publish_errors = 0
        self.ignored_while_dead = 0
        self.deaths = 0
        self.slipped_wall_s = 0.0
        self.session = secrets.token_hex(4)
        """This run's id, in every pose, status and clock message: new after each death."""
        self.status_log: deque[GoalStatus] = deque(maxlen=1000)
        """The latest statuses the bridge produced (sent or not), newest last."""

    # --- lifecycle ----------------------------------------------------------------------
    def start(self) -> SimBridge:
        """Declare the token and subscriptions; start the pacing thread unless manual."""
        with self._lock:
            if self.running:
                return self
            self.running = True
            self._attach()
        if not self.config.manual:
            self._thread = threading.Thread(target=self._loop, name="sim-bridge", daemon=True)
            self._thread.start()
        return self

    def stop(self, timeout_s: float = 5.0) -> None:
        """Stop the loop, undeclare everything; closes the bus only if the bridge opened it."""
        self._stop.set()
        self._wake.set()
        if self._thread is not None and self._thread is not threading.current_thread():
            self._thread.join(timeout=timeout_s)
        with self._lock:
            if self.running:
                self._detach(close_bus=self._bus_factory is not None)
            self.running = False

    def __enter__(self) -> SimBridge:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()

    def _attach(self) -> None:
        if self.bus is None:
            assert self._bus_factory is not None
            self.bus = self._bus_factory()
        self._handles = [
            self.bus.subscribe(self.keys.goal, self._on_goal),
            self.bus.subscribe(self.keys.cancel, self._on_cancel),
        ]
        self._token = self.bus.declare_token(self.keys.alive_bridge)

    def _detach(self, close_bus: bool) -> None:
        for handle in [*self._handles, self._token]:
            if handle is not None:
                try:
                    handle.undeclare()
                except Exception:  # noqa: BLE001 - the session may already be gone
                    pass
        self._handles = []
        self._token = None
        if close_bus and self.bus is not None:
            try:
                self.bus.close()
            except Exception:  # noqa: BLE001
                pass
            self.bus = None

    # --- incoming (bus threads) ---------------------------------------------------------
    def _on_goal(self, _key: str, payload: bytes) -> None:
        goal = self.goal_decoder.decode(payload)
        if goal is not None:
            self._enqueue(goal)

    def _on_cancel(self, _key: str, payload: bytes) -> None:
        cancel = self.cancel_decoder.decode(payload)
        if cancel is not None:
            self._enqueue(cancel)

    def _enqueue(self, message: Message) -> None:
        with self._lock:
            if self.dead:
                self.ignored_while_dead += 1
                return
            if self._dice.drop_in():
                return
            delay_s = self._dice.delay_s()
            if delay_s == 0.0 and isinstance(message, Goal):
                # answer ``accepted`` from here, without a hop to the loop thread; the loop
                # plans it (``active`` / ``failed``) at once
                self._accept(message)
            else:
                self._inbox.append((self.world.time_s + delay_s, message))
        self._wake.set()

    # --- outgoing -----------------------------------------------------------------------
    def _send(self, key: str, message: Message, kind: str) -> None:
        if self.dead or self.bus is None or self._dice.drop_out():
            return
        payload = message.to_bytes()
        delay = self._dice.delay_s()
        if delay > 0.0:
            self._outbox.append((self.world.time_s + delay, key, payload))
            return
        self._publish(key, payload, kind)

    def _publish(self, key: str, payload: bytes, kind: str) -> None:
        if self.bus is None:
            return
        try:
            self.bus.publish(key, payload)
            self.published[kind] += 1
        except Exception:  # noqa: BLE001 - a publish failure must not stop the simulation
            self.publish_errors += 1

    def _send_status(self, events: list[GoalStatus]) -> None:
        for event in events:
            event = event.model_copy(update={"session": self.session})
            self.status_log.append(event)
            self._send(self.keys.status, event, "status")

    # --- sim-time work (loop thread or advance()) -----------------------------------------
    def _handle_inbox(self) -> None:
        now = self.world.time_s
        kept: deque[tuple[float, Message]] = deque()
        while self._inbox:
            release_s, message = self._inbox.popleft()
            if release_s > now:
                kept.append((release_s, message))
                continue
            if isinstance(message, Goal):
                self._accept(message)
            elif isinstance(message, Cancel):
                self._activate()  # a cancel applies to the goal accepted before it
                self._send_status(self.world.cancel(message.goal_id, message.reason))
        self._inbox.extend(kept)
        self._activate()

    def _accept(self, goal: Goal) -> None:
        request = GoalRequest(
            goal.goal_id,
            goal.x_m,
            goal.y_m,
            goal.yaw_rad,
            goal.xy_tolerance_m,
            goal.yaw_tolerance_rad,
        )
        self._send_status(self.world.accept(request))
        for index, stall in enumerate(self.faults.stalls):
            if stall.on_goal == self.world.goals_received and index not in self._stalls_done:
                self._stalls_done.add(index)
                self.world.stall(stall.duration_s)

    def _activate(self) -> None:
        if self.world.has_pending:
            self._send_status(self.world.activate())

    def _apply_timeline(self) -> None:
        now = self.world.time_s
        for index, stall in enumerate(self.faults.stalls):
            if stall.at_s is not None and now >= stall.at_s and index not in self._stalls_done:
                self._stalls_done.add(index)
                self.world.stall(stall.duration_s)
        dying = self.faults.dead_at(now) is not None
        if dying and not self.dead:
            self._die()
        elif not dying and self.dead:
            self._revive()

    def _die(self) -> None:
        self.dead = True
        self.deaths += 1
        self.world.drop_goal()
        self._inbox.clear()
        self._outbox.clear()
        self._detach(close_bus=self._bus_factory is not None)

    def _revive(self) -> None:
        self.dead = False
        self.session = secrets.token_hex(4)  # a bridge that comes back is a new run
        try:
            self._attach()
        except Exception:  # noqa: BLE001 - retried at the next step
            self.dead = True
            self.publish_errors += 1

    def _step_once(self) -> None:
        self._apply_timeline()
        self._handle_inbox()
        self._send_status(self.world.step())
        now = self.world.time_s
        while self._outbox and self._outbox[0][0] <= now:
            _, key, payload = self._outbox.popleft()
            if not self.dead:
                self._publish(key, payload, "status" if key == self.keys.status else "pose")
        quiet = self.dead or self.faults.silent_at(now)
        if now + 1e-9 >= self._next_pose_s:
            if not quiet:
                state = self.world.state
                pose = RobotPose(
                    stamp_s=now,
                    x_m=state.x_m,
                    y_m=state.y_m,
                    yaw_rad=state.yaw_rad,
                    v_mps=state.v_mps,
                    w_radps=state.w_radps,
                    session=self.session,
                )
                self._send(self.keys.pose, pose, "pose")
            self._next_pose_s = _next_tick(self._next_pose_s, now, 1.0 / self.config.pose_rate_hz)
        if now + 1e-9 >= self._next_clock_s:
            if not quiet:
                clock = Clock(
                    sim_time_s=now, time_scale=self.config.time_scale, session=self.session
                )
                self._send(self.keys.clock, clock, "clock")
            self._next_clock_s = _next_tick(
                self._next_clock_s, now, 1.0 / self.config.clock_rate_hz
            )

    def advance(self, sim_s: float) -> None:
        """Manual mode: handle queued messages and step ``sim_s`` of sim time now."""
        steps = max(0, round(sim_s / self.config.dt_s))
        with self._lock:
            for _ in range(steps):
                self._step_once()

    def step_until(self, condition: Callable[[], bool], max_sim_s: float) -> bool:
        """Manual mode: step until ``condition()`` holds or ``max_sim_s`` passed; returns it."""
        steps = max(0, round(max_sim_s / self.config.dt_s))
        for _ in range(steps):
            with self._lock:
                if condition():
                    return True
                self._step_once()
        with self._lock:
            return condition()

    def _loop(self) -> None:
        scale = self.config.time_scale
        dt = self.config.dt_s
        wall0 = time.monotonic()
        sim0 = self.world.time_s
        while not self._stop.is_set():
            wall = time.monotonic()
            target = sim0 + (wall - wall0) * scale
            lag = target - self.world.time_s
            if lag > self.config.max_lag_s * scale:
                slip = lag - self.config.max_lag_s * scale
                sim0 -= slip
                self.slipped_wall_s += slip / scale
                target -= slip
            with self._lock:
                self._handle_inbox()  # react to a goal at once, not at the next step
                while self.world.time_s + dt <= target + 1e-12 and not self._stop.is_set():
                    self._step_once()
            next_wall = wall0 + (self.world.time_s + dt - sim0) / scale
            self._wake.wait(max(next_wall - time.monotonic(), _MIN_WAIT_S))
            self._wake.clear()

    # --- views --------------------------------------------------------------------------
    @property
    def time_s(self) -> float:
        with self._lock:
            return self.world.time_s

    @property
    def state(self) -> RobotState:
        with self._lock:
            return replace(self.world.state)

    def stats(self) -> dict[str, Any]:
        """Counters for tests, benchmarks and logs."""
        with self._lock:
            return {
                "sim_time_s": self.world.time_s,
                "goal": self.goal_decoder.stats(),
                "cancel": self.cancel_decoder.stats(),
                "rejected_total": self.goal_decoder.rejected_total
                + self.cancel_decoder.rejected_total,
                "published": dict(self.published),
                "publish_errors": self.publish_errors,
                "dropped_outgoing": self._dice.dropped_outgoing,
                "dropped_incoming": self._dice.dropped_incoming,
                "delayed": self._dice.delayed,
                "ignored_while_dead": self.ignored_while_dead,
                "deaths": self.deaths,
                "dead": self.dead,
                "collisions_avoided": self.world.collisions_avoided,
                "goals_received": self.world.goals_received,
                "duplicate_goals": self.world.duplicates_received,
                "slipped_wall_s": self.slipped_wall_s,
            }


def _free_space(grid: OccupancyGrid, radius_m: float, start: Pose | None) -> FreeSpace:
    """Free space for ``start``; a start on a free cell but inside the inflated zone (a robot
    restarted where it stopped, close to a wall) is allowed: the world steers it back to
    navigable space at its first goal. A start in an obstacle, unknown space or off the map
    still raises ``StartNotNavigable``."""
    try:
        return compute_free_space(grid, radius_m, start)
    except StartNotNavigable:
        assert start is not None
        cell = grid.world_to_cell((start.x_m, start.y_m))
        if not (grid.in_bounds(cell) and int(grid.occupancy[cell.row, cell.col]) == FREE):
            raise
        return compute_free_space(grid, radius_m, None)


def _next_tick(previous_s: float, now_s: float, period_s: float) -> float:
    """The next multiple of ``period_s`` after ``now_s`` (skips ticks missed while quiet)."""
    tick = previous_s + period_s
    if tick <= now_s + 1e-9:
        tick = (math.floor(now_s / period_s + 1e-9) + 1) * period_s
    return tick
