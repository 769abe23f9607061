"""The patrol daemon: ``PatrolService`` — start / run / stop, and the dispatch of its inbox.

Lifecycle (uvicorn-style: signal handlers only set a flag):

* ``start()``: state dir and persisted state (``state_store``), the map and a plan (the cached
  plan when the map content and planner options are unchanged since the last run, else
  planned in the replanner's worker process), the MCAP recorder, the Zenoh bus, the
  liveliness token ``fare/<id>/alive/daemon``, the motion bridge (``daemon.bridges``: poses,
  goal statuses, clock, presence), queryables (``patrol/status``, ``patrol/plan``; and, only
  when remote commands are enabled, ``cmd/pause``, ``cmd/resume``, ``cmd/replan`` and the map
  upload ``map``), the periodic jobs, then ``READY=1`` + ``STATUS=`` to systemd.
* ``run()``: one thread owns the state machine (``daemon.patrol.step``) and the revisit
  monitor. Bus callbacks only decode and queue typed items (``inbox``; statuses and presence
  ahead of the poses); the loop takes items as they come (so a reached goal is followed by
  the next goal at once), dispatches them with ``match`` and ticks every ``tick_interval_s``
  (timeouts, at-least-once re-sends); it carries out the commands ``step`` returns. Periodic
  jobs (revisit check, status publish, state save) queue their turn; the map-file check
  (stat + hash) and the watchdog run in the job thread.
* ``stop()``: cancel the goal, last status, stop jobs and the planner worker, persist state,
  close the recorder (a complete, indexed MCAP), close the bus; ``STOPPING=1`` first; bounded
  by ``stop_timeout_s``.

Time (``daemon.clock.PatrolTime``): the daemon follows the bridge clock (like ROS
``use_sim_time``), so goal timeouts and bridge-silence detection work under a fast
simulator; wall time only guards against a fast sim's jitter. ``WATCHDOG=1`` is sent every
``WATCHDOG_USEC / 2`` while the loop iterates.
"""

from __future__ import annotations

import logging
import secrets
import threading
import time
from collections.abc import Callable, Mapping
from pathlib import Path

from fare_patrol.daemon import patrol as pm
from fare_patrol.daemon.bridges.base import MotionBridge, RejectionCounter
from fare_patrol.daemon.bridges.select import open_bridge
from fare_patrol.daemon.bus.base import Bus, Subscription
from fare_patrol.daemon.clock import BridgeClock, Clock, MonotonicClock, PatrolTime
from fare_patrol.daemon.config import DaemonConfig
from fare_patrol.daemon.plans import plan_message
from fare_patrol.daemon.protocol import (
    Alert,
    Cancel,
    CommandReply,
    Keys,
    PatrolStatus,
    PlanMessage,
)
from fare_patrol.daemon.recording.recorder import RecordSink
from fare_patrol.daemon.revisit import RevisitMonitor
from fare_patrol.daemon.service.effects import (
    Alerts,
    BadInputWatch,
    Events,
    Listener,
    Outbox,
    QuietingAlert,
    goal_message,
)
from fare_patrol.daemon.service.inbox import (
    BridgeAlert,
    BridgeEvents,
    CommandReceived,
    ConflictReported,
    Inbox,
    InboxItem,
    JobDue,
    MapChanged,
    MapReceived,
    PlanFinished,
    PoseReceived,
    PresenceChanged,
    RecordingDegraded,
    RecordingRecovered,
    StatusReceived,
    Wake,
)
from fare_patrol.daemon.service.jobs import Jobs, Scheduler
from fare_patrol.daemon.service.motion import PoseScreen
from fare_patrol.daemon.service.plan_book import ActivePlan, PlanBook
from fare_patrol.daemon.service.remote import declare_commands
from fare_patrol.daemon.service.replans import Replans
from fare_patrol.daemon.service.startup import (
    ServiceError,
    initial_plan,
    open_bus,
    open_recorder,
    revisit_monitor,
    robot_map_at_start,
)
from fare_patrol.daemon.service.state_store import PersistedState, StateStore
from fare_patrol.daemon.service.status import Publications, build_status, status_line
from fare_patrol.daemon.service.systemd import Watchdog

log = logging.getLogger("fare-patrol")

LOOP_COUNTERS = (
    "poses",
    "pose_latency_max_s",
    "pose_latency_sum_s",
    "loop_iterations",
    "status_latency_max_s",
    "goals_resent",
    "watchdog_pings",
)
DRAIN_BATCH = 256
"""Items handled per loop iteration before the next tick (urgent items first each time)."""


class PatrolService:
    """The patrol daemon (see the module docstring). Thread-safe entry points:
    ``request_stop``, ``pause``, ``resume``, ``replan``, ``status``, ``add_listener``.

    ``bus``, ``clock``, ``wall``, ``recorder`` and ``scheduler`` may be injected (tests);
    otherwise a ``ZenohBus`` from the config, a ``BridgeClock`` (or the wall clock), a
    monotonic wall clock, a ``daemon.recording.recorder.Recorder`` and APScheduler.
    ``planner`` is a ``module:function`` spec of the planning function (tests).
    """

    def __init__(
        self,
        config: DaemonConfig,
        *,
        bus: Bus | None = None,
        clock: Clock | None = None,
        wall: Clock | None = None,
        recorder: RecordSink | None = None,
        scheduler: Scheduler | None = None,
        planner: str | None = None,
    ) -> None:
        self.config = config
        self.keys = Keys(config.robot_id)
        self._bus = bus
        self._own_bus = bus is None
        if clock is None:
            clock = BridgeClock() if config.bridge.follows_bridge_clock else MonotonicClock()
        self.clock: Clock = clock
        self.time = PatrolTime(clock, wall or MonotonicClock())
        self.recorder: RecordSink | None = recorder
        zones = str(config.zones) if config.zones is not None else None
        self.store = StateStore(
            Path(config.state_dir), config.robot_id, config.plan_options(), zones
        )
        self.plans = PlanBook(config.plan_options(), planner, zones)
        self.patrol = pm.Patrol(policy=pm.Policy.from_config(config))
        self.inbox = Inbox()
        self.outbox = Outbox(None, recorder)
        self.alerts = Alerts(self.outbox, self.keys, self.time.stamp_s)
        self.events = Events(self.outbox, self.keys, self.time.stamp_s)
        self.bad_input = BadInputWatch(self.alerts)
        self.conflict = QuietingAlert(self.alerts, "bridge_conflict")
        self.poses = PoseScreen(self.alerts, config.robot.v_lin_mps)
        self.publications = Publications(self.outbox, self.keys)
        self.jobs = Jobs(scheduler)
        self.systemd = Watchdog()
        self.bridge: MotionBridge | None = None
        self.monitor: RevisitMonitor | None = None
        self.replans = Replans(
            config, self.plans, self.store.state_dir, self.alerts, self.events, self.inbox,
            lambda: self.patrol.last_pose[:2] if self.patrol.last_pose is not None else None,
        )  # fmt: skip
        self._persisted: PersistedState | None = None
        self._monitor_synced = clock.synced
        self._stop_flag = threading.Event()
        self._stopped = threading.Event()
        self._started = False
        self._handles: list[Subscription] = []
        self._session = secrets.token_hex(3)
        self._heartbeat_wall_s = self.time.wall_s()
        self._last_tick_wall_s = 0.0
        self.loop_stats: dict[str, float] = dict.fromkeys(LOOP_COUNTERS, 0.0)
        """The loop's own counters (``stats`` adds those of the rooms)."""

    # --- views ------------------------------------------------------------------------------
    @property
    def active(self) -> ActivePlan | None:
        """The plan being patrolled."""
        return self.plans.active

    @property
    def active_alerts(self) -> dict[str, Alert]:
        return self.alerts.active

    @property
    def decoders(self) -> Mapping[str, RejectionCounter]:
        """Every input's rejection counter: the bridge's and the map upload's."""
        counters = dict(self.bridge.counters()) if self.bridge is not None else {}
        return {**counters, "pose_motion": self.poses.refused, "map": self.replans.map_decoder}

    @property
    def stats(self) -> dict[str, float]:
        """Counters: the loop's (``loop_stats``) and those of the inbox, outbox, plan book and
        state store."""
        return {
            **self.loop_stats,
            "queue_full": self.inbox.full,
            "publish_errors": self.outbox.publish_errors,
            "plans": self.plans.plans_made,
            "state_save_errors": self.store.save_errors,
            "replans_failed": self.replans.failed,
        }

    def now_s(self) -> float:
        return self.time.now_s()

    def stamp_s(self) -> float:
        return self.time.stamp_s()

    def add_listener(self, listener: Listener) -> None:
        """``listener(key, message)`` for every message sent or received (loop thread)."""
        self.outbox.listeners.append(listener)

    def status(self) -> PatrolStatus:
        """The current ``PatrolStatus`` (what ``patrol/status`` publishes)."""
        return build_status(
            self.config, self.stamp_s(), self.patrol, self.active, self.monitor, self.alerts.active
        )

    # --- start ------------------------------------------------------------------------------
    def start(self) -> None:
        """Open the bus, load map and plan, declare everything, READY=1. Raises ServiceError.

        The bus opens first, so an endpoint that cannot be bound (a port in use) is one line
        before minutes of planning, not after them.
        """
        try:
            self.store.prepare()
        except OSError as error:
            raise ServiceError(f"state_dir {self.store.state_dir}: {error}") from None
        self._persisted = self.store.load()
        state_problem = self.store.problem
        if state_problem:
            log.warning("persisted state not used: %s", state_problem)
        bus = self._open_bus()
        replanner = self.replans.start(self._stop_flag)
        robot_map = robot_map_at_start(self.config, self.store.state_dir, self._open_bus)
        active, map_problem = initial_plan(
            self.config, self.store, self.plans, replanner, self._persisted, robot_map
        )
        self.plans.active = active
        self.replans.watch(active)
        time_line = self.time.stamp_s if self.config.bridge.follows_bridge_clock else None
        recorder = self.recorder or open_recorder(self.config, self.inbox, time_line)
        self.recorder = self.outbox.recorder = recorder
        recorder.record_map(active.grid, stamp_s=self.stamp_s())
        recorder.record_plan(self._plan_message(active))
        self._install_monitor(active)
        now = self.now_s()
        self.outbox.bus = bus
        self._declare(bus)
        if state_problem:
            self.alerts.raise_alert("state_problem", "state_problem", f"not used: {state_problem}")
        if map_problem:
            self.alerts.raise_alert("map_rejected", "map_rejected", map_problem)
        loops = self._persisted.loop_count if self._persisted else 0
        self._apply(pm.Start(now, self.time.wall_s(), active.ref, loops, self._session))
        self._publish_plan()
        self._publish_status()
        self._start_jobs()
        self._started = True
        self.systemd.ready(self._status_line())
        log.info("started: plan %s, %d waypoints", active.plan_id, len(active.plan.waypoints))

    def _open_bus(self) -> Bus:
        """The bus (opened from the config on first use, unless one was injected)."""
        if self._bus is None:
            self._bus = open_bus(self.config)
        return self._bus

    def _install_monitor(self, active: ActivePlan) -> None:
        """A fresh revisit monitor for ``active`` on the clock's time line, with the persisted
        snapshot applied when it is of this plan."""
        self.monitor = revisit_monitor(self.config, active, self.clock, self._persisted)

    def _declare(self, bus: Bus) -> None:
        self._handles.append(bus.declare_token(self.keys.alive_daemon))
        bridge = open_bridge(self.config, bus, self.outbox, self.time.wall)
        bridge.open(BridgeEvents(self.inbox, self.time.wall), self.clock)
        self.bridge = bridge
        self._handles += self.publications.declare(bus)
        if self.config.remote_commands.enabled:
            self._handles += declare_commands(bus, self.keys, self.inbox)

    def _start_jobs(self) -> None:
        config, inbox = self.config, self.inbox
        self.jobs.every(config.revisit.check_interval_s, lambda: inbox.put(JobDue("revisit")))
        self.jobs.every(config.status_interval_s, lambda: inbox.put(JobDue("status")))
        self.jobs.every(config.map_watch_interval_s, self.replans.check_map_file)
        self.jobs.every(30.0, lambda: inbox.put(JobDue("save")))
        interval = self.systemd.interval_s
        if interval is not None:
            self.jobs.every(interval, self._watchdog)
            self._watchdog()
        self.jobs.start()

    # --- job threads: check and queue ------------------------------------------------------
    def _watchdog(self) -> None:
        interval = self.systemd.interval_s or 1.0
        quiet_s = self.time.wall_s() - self._heartbeat_wall_s
        if quiet_s < max(interval, 4 * self.config.tick_interval_s) and self.systemd.watchdog():
            self.loop_stats["watchdog_pings"] += 1

    # --- thread-safe requests -------------------------------------------------------------
    def request_stop(self) -> None:
        """Ask ``run()`` to return (safe from a signal handler: only sets a flag)."""
        self._stop_flag.set()

    def pause(self) -> None:
        self.inbox.put(CommandReceived("pause"))

    def resume(self) -> None:
        self.inbox.put(CommandReceived("resume"))

    def replan(self) -> None:
        self.inbox.put(CommandReceived("replan"))

    # --- the loop -------------------------------------------------------------------------
    def run(self, until: Callable[[], bool] | None = None) -> None:
        """Process the inbox until ``request_stop()`` (or ``until()`` is true); then return."""
        if not self._started:
            raise RuntimeError("start() first")
        tick_s = self.config.tick_interval_s
        while not self._stop_flag.is_set():
            if until is not None and until():
                break
            self._heartbeat_wall_s = self.time.wall_s()
            self.loop_stats["loop_iterations"] += 1
            item = self.inbox.get(timeout_s=tick_s)
            try:
                self._handle_urgent()
                if item is not None:
                    self._handle(item)
                    self._drain(DRAIN_BATCH)
                wall_s = self.time.wall_s()
                if wall_s - self._last_tick_wall_s >= tick_s:
                    self._last_tick_wall_s = wall_s
                    self._apply(pm.Tick(self.now_s(), wall_s))
            except Exception:
                log.exception("error in the patrol loop")

    def pump(self, max_items: int = 10_000) -> int:
        """Handle what is queued now, then one tick; returns the items handled (tests)."""
        handled = self._drain(max_items)
        self._handle_urgent()
        self._apply(pm.Tick(self.now_s(), self.time.wall_s()))
        return handled

    def _drain(self, limit: int) -> int:
        """Handle up to ``limit`` queued items, the urgent ones before each."""
        handled = 0
        while handled < limit:
            self._handle_urgent()
            item = self.inbox.get_nowait()
            if item is None:
                break
            self._handle(item)
            handled += 1
        return handled

    def _handle_urgent(self) -> None:
        for item in self.inbox.urgent():
            self._handle(item)

    def _handle(self, item: InboxItem) -> None:
        match item:
            case PoseReceived():
                self._on_pose(item)
            case StatusReceived():
                self._on_status(item)
            case PresenceChanged(alive=alive):
                self._apply(pm.BridgeLiveliness(self.now_s(), alive, self.time.wall_s()))
            case ConflictReported(detail=detail):
                self.conflict.occurred(detail, self.time.wall_s())
            case BridgeAlert(kind=kind, message=text, active=True):
                self.alerts.raise_alert(kind, kind, text)
                if kind == "bridge_not_ready":  # no goal can be taken: wait, do not fail them
                    self._apply(pm.Pause(self.now_s(), pm.NAVIGATION))
            case BridgeAlert(kind=kind, message=text, active=False):
                self.alerts.clear(kind, kind, text)
                if kind == "bridge_not_ready":
                    self._apply(pm.Resume(self.now_s(), pm.NAVIGATION))
            case MapReceived(grid=grid, label=label):
                self.replans.map_received(grid, label)
            case PlanFinished():
                active = self.replans.finished(item)
                if active is not None:
                    self._apply(pm.NewPlan(self.now_s(), active.ref))
            case MapChanged(path=path):
                self.replans.map_changed(path)
            case CommandReceived():
                self._on_command(item)
            case JobDue(name=name):
                self._on_job(name)
            case RecordingDegraded(why=why):
                self.alerts.raise_alert("logging_degraded", "logging_degraded", f"MCAP: {why}")
            case RecordingRecovered(path=path):
                self.alerts.clear("logging_degraded", "logging_degraded", f"MCAP to {path}")
            case Wake():
                pass

    def _on_pose(self, item: PoseReceived) -> None:
        pose = item.pose
        if not self.poses.admit(pose, self.time.wall_s()):
            return
        if not self.clock.synced:
            self.clock.observe(pose.stamp_s, 1.0, pose.session)  # until its clock is heard
        if not self._monitor_synced and self.clock.synced:
            # the monitor was built before bridge time was known (a baseline of 0): start it
            # afresh on the bridge's time line, or every place would read idle since 0
            self._monitor_synced = True
            if self.active is not None:
                self._install_monitor(self.active)
        wall_s = self.time.wall_s()
        latency = wall_s - item.wall_s
        self.loop_stats["poses"] += 1
        self.loop_stats["pose_latency_sum_s"] += latency
        self.loop_stats["pose_latency_max_s"] = max(self.loop_stats["pose_latency_max_s"], latency)
        if self.monitor is not None:
            self.monitor.on_pose(pose)
        if item.topic is not None:
            self.outbox.record(item.topic, pose, pose.stamp_s)
        else:
            self.outbox.notify("pose", pose)
        self.outbox.recorder.record_pose(pose)
        self._apply(pm.Pose(self.now_s(), wall_s, pose.x_m, pose.y_m, pose.yaw_rad))

    def _on_status(self, item: StatusReceived) -> None:
        status = item.status
        wall_s, stats = self.time.wall_s(), self.loop_stats
        stats["status_latency_max_s"] = max(stats["status_latency_max_s"], wall_s - item.wall_s)
        if item.topic is not None:
            self.outbox.record(item.topic, status, status.stamp_s)
        update = pm.GoalUpdate(self.now_s(), status.goal_id, status.state, status.reason, wall_s)
        self._apply(update)

    def _on_job(self, name: str) -> None:
        match name:
            case "revisit" if self.monitor is not None:
                for alert in self.monitor.check():
                    self.alerts.publish(alert)
                report = self.monitor.report()
                self.outbox.publish(self.keys.patrol_revisit, report, report.stamp_s)
                self.outbox.recorder.record_revisit(report, self.monitor.cell_idleness)
            case "status":
                self.bad_input.check(self.decoders)
                self.conflict.settle(self.time.wall_s())
                self.poses.settle(self.time.wall_s())
                self._publish_status()
            case "save":
                self._save_state()

    def _on_command(self, item: CommandReceived) -> None:
        ok, text = True, ""
        now = self.now_s()
        match item.name:
            case "pause":
                self._apply(pm.Pause(now))
                text = "paused"
            case "resume":
                self._apply(pm.Resume(now))
                paused = self.patrol.state == pm.PatrolState.PAUSED
                text = "still paused" if paused else "resumed"
            case "replan":
                self.replans.submit("operator")
                text = "replanning"
            case "map":
                ok, text = self.replans.accept_upload(item.payload)
        if item.reply is not None:
            state = self.patrol.state.value
            item.reply.send(
                CommandReply(ok=ok, command=item.name, state=state, message=text).to_bytes()
            )

    # --- carrying out what step() says ----------------------------------------------------
    def _apply(self, event: pm.Event) -> None:
        before = self.patrol.state
        self.patrol, commands = pm.step(self.patrol, event)
        for command in commands:
            self._execute(command)
        if self.patrol.state != before:
            self._publish_status()
            self.systemd.status(self._status_line())

    def _execute(self, command: pm.Command) -> None:
        match command:
            case pm.SendGoal(resend=resend):
                self.loop_stats["goals_resent"] += 1 if resend else 0
                goal = goal_message(command, self.stamp_s())
                if self.bridge is not None:
                    self.bridge.send_goal(goal)
                self.outbox.recorder.record_goal(goal)  # the current goal, for viewers
            case pm.CancelGoal(goal_id=goal_id, reason=reason):
                if self.bridge is not None:
                    self.bridge.cancel(Cancel(goal_id=goal_id, reason=reason))
            case pm.RaiseAlert(kind=kind, alert_id=alert_id, message=text, waypoint_index=index):
                self.alerts.raise_alert(kind, alert_id, text, index)
            case pm.ClearAlert(kind=kind, alert_id=alert_id, message=text, waypoint_index=index):
                self.alerts.clear(kind, alert_id, text, index)
            case pm.Emit(kind=kind, message=text, data=data):
                self.events.emit(kind, text, data)
                if kind == "loop_completed":
                    self._save_state()
            case pm.ActivatePlan(plan_id=plan_id):
                self._activate(plan_id)

    def _status_line(self) -> str:
        return status_line(self.patrol, self.active, len(self.alerts.active))

    def _publish_status(self) -> None:
        self.publications.publish_status(self.status())

    # --- plans ----------------------------------------------------------------------------
    def _plan_message(self, active: ActivePlan) -> PlanMessage:
        return plan_message(
            active.plan, active.plan_id, self.config.robot_id, active.map_sha256, self.stamp_s()
        )

    def _publish_plan(self) -> None:
        assert self.active is not None
        self.publications.publish_plan(self._plan_message(self.active))

    def _activate(self, plan_id: str) -> None:
        swapped = self.plans.activate(plan_id)
        if swapped is None:
            return
        previous, active = swapped
        if previous is None or previous.grid is not active.grid:
            self.outbox.recorder.record_map(active.grid, stamp_s=self.stamp_s())
        self.outbox.recorder.record_plan(self._plan_message(active))
        if self.monitor is not None:
            self.monitor.swap_plan(active.plan, active.plan_id, active.grid)
        if not self.store.save_plan(active):
            self.alerts.raise_alert("state_problem", "state_problem", self.store.problem)
        self._save_state()
        self._publish_plan()

    # --- persisted state --------------------------------------------------------------------
    def _save_state(self) -> None:
        if self.active is None:
            return
        patrol = self.patrol
        if self.store.save_patrol(
            self.active, patrol.loop_count, patrol.index, self.stamp_s(), self.monitor
        ):
            self.alerts.clear("state_problem", "state_problem", "state saved")
        else:
            self.alerts.raise_alert("state_problem", "state_problem", self.store.problem)

    # --- stop -----------------------------------------------------------------------------
    def stop(self, timeout_s: float | None = None) -> None:
        """Cancel the goal, finish the MCAP, close everything (idempotent; bounded time)."""
        if self._stopped.is_set():
            return
        self._stopped.set()
        self._stop_flag.set()
        self.systemd.stopping("stopping")
        deadline = time.monotonic() + (timeout_s or self.config.stop_timeout_s)
        if self._started:
            _quietly(lambda: self._apply(pm.Stop(self.now_s())))
            _quietly(self._publish_status)
        self.jobs.stop()
        self.replans.close()
        if self._started:
            _quietly(self._save_state)
        if self.bridge is not None:
            _quietly(self.bridge.close)
        for handle in self._handles:
            _quietly(handle.undeclare)
        self._handles.clear()
        if self.recorder is not None:
            closer = threading.Thread(
                target=self.recorder.close, name="recorder-close", daemon=True
            )
            closer.start()
            closer.join(timeout=max(0.1, deadline - time.monotonic()))
        if self._own_bus and self._bus is not None:
            _quietly(self._bus.close)
        log.info("stopped")


def _quietly(action: Callable[[], object]) -> None:
    """Run one step of stopping; a failure is logged and stopping goes on."""
    try:
        action()
    except Exception:
        log.exception("while stopping")
