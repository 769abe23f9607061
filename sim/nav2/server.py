"""``FakeNav2``: a Nav2 NavigateToPose server over the kinematic simulator, on a bus.

The robot is ``sim.world.World`` (it really drives the map); the wire is ``face.Nav2Face``
(zenoh-bridge-ros2dds or rmw_zenoh keys, CDR payloads); the behaviour follows Nav2's
bt_navigator and rclcpp_action:

* ``SendGoal``: refused (``accepted: false``) while the lifecycle is inactive
  (``set_active(False)``) and for a goal id the server still knows; otherwise accepted at
  once, then — at the next step, planning never delays the reply — EXECUTING once a path
  exists, or ABORTED (off the map, in an obstacle, blocked, unreachable). A goal in a frame
  other than ``map`` is ABORTED with ``TF_ERROR``.
* A newer goal preempts the current one, which ends ABORTED with ``error_code`` NONE (Nav2's
  ``acceptPendingGoal``) — unless it asks for another behaviour tree than the running one:
  then the newer goal is ABORTED and the current one goes on (``onPreempt``).
* ``CancelGoal``: rcl_action semantics (zero id and stamp: all goals; an id: that goal; a
  stamp: goals accepted at or before it); CANCELING at once, CANCELED at the next step.
  Return codes: NONE, REJECTED (nothing to cancel), UNKNOWN_GOAL_ID, GOAL_TERMINATED.
* ``GetResult``: answered when the goal ends (deferred), at once for an ended goal, and with
  ``STATUS_UNKNOWN`` for an unknown or expired one (``result_timeout_s``, Nav2: 900 s).
* Reached -> SUCCEEDED, as Nav2's goal checker says it: once the robot is within
  ``xy_goal_tolerance_m`` and ``yaw_goal_tolerance_rad`` of the goal. A failure of the world
  -> ABORTED with ``error_code`` UNKNOWN (9000) or TIMEOUT (9003) and the world's reason as
  ``error_msg`` (Jazzy and later; Humble results carry no code). The fake's choice of
  codes: real Nav2 reports the failing BT node's code.
* Feedback at ``feedback_rate_hz`` (up to 100 Hz) while EXECUTING; status (transient local)
  after every change (published by the loop: the transitions of one step come as one array);
  ``/amcl_pose`` (transient local) on AMCL updates; ``/tf`` map->odom and odom->base_link
  with odometry drift; ``/map`` (transient local); ``/clock``.

Faults: ``set_active``, ``set_hang`` (goals never end), ``set_blocked`` (goals there are
ABORTED), ``disappear`` / ``reappear`` (the server and its tokens go away and come back with
an empty goal table; with ``bus_factory`` it is a new session, like a restarted process).

Time: like ``sim.bridge.SimBridge``: a pacing thread at ``time_scale`` x wall time, or
``manual=True`` and ``advance(sim_s)`` for deterministic tests. Stamps are sim time plus
``stamp_epoch_s`` (0: ROS sim time, ``use_sim_time``).
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from typing import Any

from fare_patrol.daemon.protocol import GoalStatus
from fare_patrol.daemon.protocol.ros2 import (
    CancelCode,
    CancelReply,
    Distro,
    Feedback,
    Flavour,
    GoalInfo,
    GoalRequest,
    GoalResult,
    GoalStatusCode,
    Nav2ErrorCode,
    Nav2Wire,
    Pose3,
    PoseStamped,
    PoseWithCovarianceStamped,
    SendGoalReply,
    Stamp,
    TransformStamped,
)
from fare_patrol.daemon.protocol.ros2.maps import from_planner_grid
from fare_patrol.daemon.protocol.ros2.messages import goal_id_hex
from fare_patrol.planner.free_space import compute_free_space, start_pose
from fare_patrol.planner.grid import OccupancyGrid, Pose, wrap_angle
from fare_patrol.planner.paths import graph_of
from fare_patrol.sim.faults import BlockedRegion
from fare_patrol.sim.kinematics import Limits, RobotState
from fare_patrol.sim.nav2.bus import Nav2Bus
from fare_patrol.sim.nav2.face import Nav2Face, Respond
from fare_patrol.sim.nav2.goals import GoalTable
from fare_patrol.sim.nav2.localization import AmclGate, Odometry, remaining_path_m
from fare_patrol.sim.world import GoalRequest as WorldGoal
from fare_patrol.sim.world import World

MAX_FEEDBACK_RATE_HZ = 100.0
AMCL_COVARIANCE = tuple(0.05 if i in (0, 7) else 0.02 if i == 35 else 0.0 for i in range(36))
_MIN_WAIT_S = 0.004


@dataclass(frozen=True, slots=True)
class Nav2SimConfig:
    """How the fake Nav2 runs; rates and times are sim time."""

    flavour: Flavour = Flavour.ROS2DDS
    distro: Distro = Distro.JAZZY
    namespace: str = "/"
    action: str = "navigate_to_pose"
    domain_id: int = 0
    bridge_namespace: str = "/"
    time_scale: float = 1.0
    dt_s: float = 0.025
    feedback_rate_hz: float = 10.0
    tf_rate_hz: float = 20.0
    clock_rate_hz: float = 10.0
    result_timeout_s: float = 900.0
    amcl_update_min_d_m: float = 0.25
    amcl_update_min_a_rad: float = 0.2
    odom_drift_m_per_m: float = 0.02
    odom_drift_rad_per_m: float = 0.01
    xy_goal_tolerance_m: float = 0.25
    yaw_goal_tolerance_rad: float = 0.25
    stamp_epoch_s: float = 0.0
    robot_radius_m: float = 0.15
    limits: Limits = field(default_factory=Limits)
    start: Pose | None = None
    blocked: tuple[BlockedRegion, ...] = ()
    manual: bool = False
    max_lag_s: float = 0.25

    def __post_init__(self) -> None:
        for name in ("time_scale", "dt_s", "feedback_rate_hz", "tf_rate_hz", "clock_rate_hz"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0.0):
                raise ValueError(f"Nav2SimConfig.{name} must be finite and > 0, got {value}")
        if self.feedback_rate_hz > MAX_FEEDBACK_RATE_HZ:
            raise ValueError(f"Nav2SimConfig.feedback_rate_hz must be <= {MAX_FEEDBACK_RATE_HZ}")
        if self.feedback_rate_hz * self.dt_s > 1.0 + 1e-9:
            raise ValueError(
                f"Nav2SimConfig.feedback_rate_hz {self.feedback_rate_hz:g} needs dt_s <= "
                f"{1.0 / self.feedback_rate_hz:g} (one feedback per step at most)"
            )
        if not self.result_timeout_s > 0.0:
            raise ValueError("Nav2SimConfig.result_timeout_s must be > 0")

    def wire(self) -> Nav2Wire:
        return Nav2Wire(
            self.flavour,
            self.distro,
            self.namespace,
            self.action,
            self.domain_id,
            self.bridge_namespace,
        )


class FakeNav2:
    """Nav2's wire face over the kinematic simulator (see the module docstring)."""

    def __init__(
        self,
        bus: Nav2Bus,
        grid: OccupancyGrid,
        config: Nav2SimConfig | None = None,
        *,
        bus_factory: Callable[[], Nav2Bus] | None = None,
    ) -> None:
        self.config = cfg = config or Nav2SimConfig()
        self.wire = cfg.wire()
        self.grid = grid
        self.bus: Nav2Bus | None = bus
        self._bus_factory = bus_factory
        free_space = compute_free_space(grid, cfg.robot_radius_m, cfg.start)
        start = cfg.start or start_pose(free_space)
        self._blocked: tuple[BlockedRegion, ...] = cfg.blocked
        self.world = World(
            grid,
            free_space.traversable,
            RobotState(start.x_m, start.y_m, start.yaw_rad),
            cfg.limits,
            cfg.dt_s,
            blocked=self._blocked_reason,
        )
        graph_of(free_space.traversable)  # build the path graph now, not at the first goal
        self.goals = GoalTable(cfg.result_timeout_s)
        self.odometry = Odometry(cfg.odom_drift_m_per_m, cfg.odom_drift_rad_per_m)
        self.amcl = AmclGate(cfg.amcl_update_min_d_m, cfg.amcl_update_min_a_rad)
        self.face: Nav2Face | None = None
        self._lock = threading.RLock()
        self._stop = threading.Event()
        self._wake = threading.Event()
        self._thread: threading.Thread | None = None
        self._answers: list[tuple[Respond, GoalResult]] = []
        self._current: bytes | None = None
        self._started_s: dict[bytes, float] = {}
        self._canceling: set[bytes] = set()
        self._cancel_pending: list[bytes] = []
        self._amcl_forced = True
        self._status_dirty = False
        self._next = {"feedback": 0.0, "tf": 0.0, "clock": 0.0}
        self.active = True
        self.hang = False
        self.present = False
        self.running = False
        self.refused = {"inactive": 0, "duplicate_goal": 0}
        self.goals_accepted = 0

    # --- lifecycle ----------------------------------------------------------------------
    def start(self) -> FakeNav2:
        """Declare the wire face, publish map / status / initial AMCL pose, start pacing."""
        with self._lock:
            if self.running:
                return self
            self.running = True
            self._appear()
        if not self.config.manual:
            self._thread = threading.Thread(target=self._loop, name="fake-nav2", daemon=True)
            self._thread.start()
        return self

    def stop(self, timeout_s: float = 5.0) -> None:
        """Stop the loop and go away; closes the bus only if the fake opened it."""
        self._stop.set()
        self._wake.set()
        if self._thread is not None and self._thread is not threading.current_thread():
            self._thread.join(timeout=timeout_s)
        with self._lock:
            if self.present:
                self._vanish()
            self.running = False

    def __enter__(self) -> FakeNav2:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()

    def _appear(self) -> None:
        if self.bus is None:
            assert self._bus_factory is not None
            self.bus = self._bus_factory()
        self.face = Nav2Face(self.bus, self.wire, self)
        self.face.attach()
        self.present = True
        self._amcl_forced = True
        self.face.publish_map(from_planner_grid(self.grid, self._stamp()))
        self._status_dirty = True
        self._flush_status()
        self._publish_localization(force_clock=True)

    def _vanish(self) -> None:
        assert self.face is not None
        self.present = False
        self.face.detach()  # queries still waiting are finished without a reply
        self.goals.clear()
        self._answers.clear()
        self.world.drop_goal()
        self._current = None
        self._canceling.clear()
        self._cancel_pending.clear()
        if self._bus_factory is not None and self.bus is not None:
            try:
                self.bus.close()
            except Exception:  # noqa: BLE001 - the session may already be gone
                pass
            self.bus = None

    # --- fault switches -----------------------------------------------------------------
    def set_active(self, active: bool) -> None:
        """Lifecycle: an inactive bt_navigator refuses every goal."""
        with self._lock:
            self.active = active

    def set_hang(self, hang: bool) -> None:
        """Goals accepted from now on never end (the robot stands still, feedback goes on)."""
        with self._lock:
            self.hang = hang

    def set_blocked(self, regions: tuple[BlockedRegion, ...]) -> None:
        """Goals inside these regions are ABORTED when they are planned."""
        with self._lock:
            self._blocked = tuple(regions)

    def disappear(self) -> None:
        """The server goes away: tokens, queryables and publishers vanish; goals are lost."""
        with self._lock:
            if self.present:
                self._vanish()

    def reappear(self) -> None:
        """The server comes back (a new session when a ``bus_factory`` was given)."""
        with self._lock:
            if not self.present and self.running:
                self._appear()

    def publish_map(self, grid: OccupancyGrid) -> None:
        """Publish a changed map on ``/map`` (the robot keeps driving its original map)."""
        with self._lock:
            if self.face is not None and self.present:
                self.face.publish_map(from_planner_grid(grid, self._stamp()))

    def request_amcl_update(self) -> None:
        """Make AMCL publish at its next update, moved or not (``request_nomotion_update``)."""
        with self._lock:
            self._amcl_forced = True

    def _blocked_reason(self, x_m: float, y_m: float) -> str | None:
        for region in self._blocked:
            if math.hypot(x_m - region.x_m, y_m - region.y_m) <= region.radius_m:
                return region.name or f"region at ({region.x_m:.2f}, {region.y_m:.2f})"
        return None

    # --- ActionHandler (bus threads) ----------------------------------------------------
    def on_send_goal(self, request: GoalRequest) -> SendGoalReply:
        with self._lock:
            stamp = self._stamp()
            if not self.active:
                self.refused["inactive"] += 1
                return SendGoalReply(False, stamp)
            if request.goal_id in self.goals:
                self.refused["duplicate_goal"] += 1
                return SendGoalReply(False, stamp)
            self.goals.add(request.goal_id, stamp, request.behavior_tree)
            self.goals_accepted += 1
            self._started_s[request.goal_id] = self.world.time_s
            self._publish_status()
            self._start_goal(request)
        self._flush()
        self._wake.set()
        return SendGoalReply(True, stamp)

    def _start_goal(self, request: GoalRequest) -> None:
        goal_id = request.goal_id
        if request.target.frame_id != "map":
            frame = request.target.frame_id
            self._abort(goal_id, Nav2ErrorCode.TF_ERROR, f"no transform from {frame!r} to map")
            return
        current = self.goals.get(self._current) if self._current is not None else None
        if current is not None and request.behavior_tree not in ("", current.behavior_tree):
            self._abort(
                goal_id,
                Nav2ErrorCode.UNKNOWN,
                "preemption with another behavior tree than the running goal's is invalid",
            )
            return
        pose = request.target.pose
        world_goal = WorldGoal(
            goal_id_hex(goal_id),
            pose.x_m,
            pose.y_m,
            pose.yaw_rad,
            self.config.xy_goal_tolerance_m,
            self.config.yaw_goal_tolerance_rad,
        )
        self._current = goal_id
        self._on_world(self.world.accept(world_goal))  # planning waits for the loop

    def _activate(self) -> None:
        """Plan the accepted goal: EXECUTING or ABORTED (the loop does it, not the reply)."""
        if not self.world.has_pending:
            return
        if not self.hang:
            self.world.stall_until_s = -1.0  # a hung goal's stall ends with it
        self._on_world(self.world.activate())
        if self.hang and self.world.goal is not None:
            self.world.stall(1e12)

    def on_cancel(self, info: GoalInfo) -> CancelReply:
        with self._lock:
            record = self.goals.get(info.goal_id) if any(info.goal_id) else None
            if any(info.goal_id) and record is None:
                return CancelReply(CancelCode.UNKNOWN_GOAL_ID)
            if record is not None and record.result is not None and info.stamp.is_zero:
                return CancelReply(CancelCode.GOAL_TERMINATED)
            chosen = [
                goal
                for goal in self.goals.active()
                if goal.goal_id == info.goal_id
                or (not any(info.goal_id) and info.stamp.is_zero)
                or (not info.stamp.is_zero and goal.accepted_stamp <= info.stamp)
            ]
            chosen = [goal for goal in chosen if goal.goal_id not in self._canceling]
            if not chosen:
                return CancelReply(CancelCode.REJECTED)
            for goal in chosen:
                self._canceling.add(goal.goal_id)
                self._cancel_pending.append(goal.goal_id)
                self.goals.set_status(goal.goal_id, GoalStatusCode.CANCELING)
            self._publish_status()
        self._wake.set()
        return CancelReply(
            CancelCode.NONE, tuple(GoalInfo(goal.goal_id, goal.accepted_stamp) for goal in chosen)
        )

    def on_get_result(self, goal_id: bytes, respond: Respond) -> None:
        with self._lock:
            result = self.goals.wait_result(goal_id, respond)
        if result is not None:
            respond(result)

    # --- goal outcomes (under the lock) ---------------------------------------------------
    def _on_world(self, events: list[GoalStatus]) -> None:
        for event in events:
            goal_id = next((g for g in self._started_s if goal_id_hex(g) == event.goal_id), None)
            if goal_id is None:
                continue
            if event.state == "active":
                if self.goals.set_status(goal_id, GoalStatusCode.EXECUTING):
                    self._publish_status()
            elif event.state == "reached":
                self._end(goal_id, GoalResult(GoalStatusCode.SUCCEEDED, 0, ""))
            elif event.state == "failed":
                timeout = event.reason.startswith("timeout")
                code = Nav2ErrorCode.TIMEOUT if timeout else Nav2ErrorCode.UNKNOWN
                self._abort(goal_id, code, event.reason)
            elif event.state == "canceled":
                if goal_id in self._canceling:
                    self._end(goal_id, GoalResult(GoalStatusCode.CANCELED, 0, ""))
                else:  # preempted by a newer goal: Nav2 aborts it with an empty result
                    self._end(goal_id, GoalResult(GoalStatusCode.ABORTED, 0, ""))

    def _abort(self, goal_id: bytes, code: Nav2ErrorCode, message: str) -> None:
        self._end(goal_id, GoalResult(GoalStatusCode.ABORTED, int(code), message))

    def _end(self, goal_id: bytes, result: GoalResult) -> None:
        if not self.config.distro.has_error_code:
            result = GoalResult(result.status)
        self._answers.extend(self.goals.finish(goal_id, result, self.world.time_s))
        self._canceling.discard(goal_id)
        self._started_s.pop(goal_id, None)
        if self._current == goal_id:
            self._current = None
        self._publish_status()

    def _flush(self) -> None:
        """Answer the ``GetResult`` queries of goals that ended (outside the lock)."""
        with self._lock:
            answers, self._answers = self._answers, []
        for respond, result in answers:
            respond(result)

    # --- publications (under the lock) ----------------------------------------------------
    def _stamp(self) -> Stamp:
        return Stamp.from_s(self.config.stamp_epoch_s + self.world.time_s)

    def _publish_status(self) -> None:
        """Mark the status array changed; the loop publishes it (never on a reply's path)."""
        self._status_dirty = True
        self._wake.set()

    def _flush_status(self) -> None:
        if self._status_dirty and self.face is not None and self.present:
            self._status_dirty = False
            self.face.publish_status(self.goals.status_entries())

    def _map_pose(self) -> Pose3:
        state = self.world.state
        return Pose3.planar(state.x_m, state.y_m, state.yaw_rad)

    def _publish_localization(self, force_clock: bool = False) -> None:
        face, now = self.face, self.world.time_s
        if face is None or not self.present:
            return
        stamp = self._stamp()
        pose = self._map_pose()
        if now + 1e-9 >= self._next["tf"]:
            self._next["tf"] = _next_tick(self._next["tf"], now, 1.0 / self.config.tf_rate_hz)
            state = self.world.state
            if self.amcl.due(state.x_m, state.y_m, state.yaw_rad, forced=self._amcl_forced):
                self._amcl_forced = False
                stamped = PoseStamped(pose, "map", stamp)
                face.publish_amcl_pose(PoseWithCovarianceStamped(stamped, AMCL_COVARIANCE))
            map_to_odom = self.odometry.map_to_odom
            face.publish_tf([TransformStamped("map", "odom", map_to_odom, stamp)])
            odom_to_base = self.odometry.odom_to_base(pose)
            face.publish_tf([TransformStamped("odom", "base_link", odom_to_base, stamp)])
        if force_clock or now + 1e-9 >= self._next["clock"]:
            self._next["clock"] = _next_tick(
                self._next["clock"], now, 1.0 / self.config.clock_rate_hz
            )
            face.publish_clock(stamp)

    def _publish_feedback(self) -> None:
        now = self.world.time_s
        if now + 1e-9 < self._next["feedback"]:
            return
        self._next["feedback"] = _next_tick(
            self._next["feedback"], now, 1.0 / self.config.feedback_rate_hz
        )
        goal_id = self._current
        record = self.goals.get(goal_id) if goal_id is not None else None
        if self.face is None or record is None or record.status != GoalStatusCode.EXECUTING:
            return
        assert goal_id is not None
        remaining_m = self._distance_remaining_m()
        feedback = Feedback(
            goal_id,
            PoseStamped(self._map_pose(), "map", self._stamp()),
            navigation_time_s=now - self._started_s.get(goal_id, now),
            estimated_time_remaining_s=remaining_m / self.config.limits.max_speed_mps,
            number_of_recoveries=0,
            distance_remaining_m=remaining_m,
        )
        self.face.publish_feedback(feedback)

    def _distance_remaining_m(self) -> float:
        goal, state = self.world.goal, self.world.state
        return remaining_path_m(state.x_m, state.y_m, goal.path_m) if goal is not None else 0.0

    # --- stepping -----------------------------------------------------------------------
    def _step_once(self) -> None:
        self._flush_status()  # transitions made by requests since the last step (CANCELING)
        self._activate()
        if self.present:
            for goal_id in self._cancel_pending:
                if goal_id == self._current:
                    self._on_world(self.world.cancel(goal_id_hex(goal_id), "canceled"))
                elif goal_id in self._canceling:  # not driven (e.g. already preempted)
                    self._end(goal_id, GoalResult(GoalStatusCode.CANCELED, 0, ""))
            self._cancel_pending.clear()
        self._on_world(self.world.step())
        self._check_goal()
        state = self.world.state
        self.odometry.update(state.x_m, state.y_m, state.yaw_rad)
        if not self.present:
            return
        self._publish_feedback()
        self._publish_localization()
        if self.goals.expire(self.world.time_s):
            self._publish_status()
        self._flush_status()

    def _check_goal(self) -> None:
        """Nav2's goal checker (``SimpleGoalChecker``): the goal SUCCEEDS as soon as the robot
        is within ``xy_goal_tolerance_m`` and ``yaw_goal_tolerance_rad`` of it, before the
        follower's final turn has closed the last of the heading error."""
        goal_id, goal = self._current, self.world.goal
        record = self.goals.get(goal_id) if goal_id is not None else None
        if goal is None or record is None or record.status != GoalStatusCode.EXECUTING:
            return
        assert goal_id is not None
        target, state, config = goal.request, self.world.state, self.config
        yaw_error = abs(wrap_angle(state.yaw_rad - target.yaw_rad))
        near = math.hypot(state.x_m - target.x_m, state.y_m - target.y_m)
        if near <= config.xy_goal_tolerance_m and yaw_error <= config.yaw_goal_tolerance_rad:
            self.world.drop_goal()  # the controller stops
            self._end(goal_id, GoalResult(GoalStatusCode.SUCCEEDED, 0, ""))

    def advance(self, sim_s: float) -> None:
        """Manual mode: step ``sim_s`` of sim time now."""
        for _ in range(max(0, round(sim_s / self.config.dt_s))):
            with self._lock:
                self._step_once()
            self._flush()

    def step_until(self, condition: Callable[[], bool], max_sim_s: float) -> bool:
        """Manual mode: step until ``condition()`` holds or ``max_sim_s`` passed; returns it."""
        for _ in range(max(0, round(max_sim_s / self.config.dt_s))):
            if condition():
                return True
            self.advance(self.config.dt_s)
        return condition()

    def _loop(self) -> None:
        scale, dt = self.config.time_scale, self.config.dt_s
        wall0, sim0 = time.monotonic(), self.world.time_s
        while not self._stop.is_set():
            target = sim0 + (time.monotonic() - wall0) * scale
            lag = target - self.world.time_s
            if lag > self.config.max_lag_s * scale:  # cannot keep up: slip, never burst
                slip = lag - self.config.max_lag_s * scale
                sim0 -= slip
                target -= slip
            with self._lock:
                self._flush_status()
                self._activate()  # plan a new goal at once, not at the next step
                self._flush_status()
            self._flush()
            while self.world.time_s + dt <= target + 1e-12 and not self._stop.is_set():
                with self._lock:
                    self._step_once()
                self._flush()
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

    @property
    def current_goal(self) -> bytes | None:
        with self._lock:
            return self._current

    def status_of(self, goal_id: bytes) -> GoalStatusCode | None:
        with self._lock:
            record = self.goals.get(goal_id)
            return record.status if record is not None else None

    def stats(self) -> dict[str, Any]:
        with self._lock:
            face = self.face.stats() if self.face is not None else {}
            return {
                "sim_time_s": self.world.time_s,
                "present": self.present,
                "goals_accepted": self.goals_accepted,
                "refused": dict(self.refused),
                "results_expired": self.goals.expired,
                "amcl_updates": self.amcl.updates,
                "waiting_results": self.face.waiting_results if self.face is not None else 0,
                "wire": face,
            }


def _next_tick(previous_s: float, now_s: float, period_s: float) -> float:
    """The next multiple of ``period_s`` after ``now_s`` (skips ticks missed while quiet)."""
    tick = previous_s + period_s
    if tick <= now_s + 1e-9:
        tick = (math.floor(now_s / period_s + 1e-9) + 1) * period_s
    return tick
