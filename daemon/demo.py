"""``fare-patrol demo``: the daemon and the simulator over real Zenoh on this machine.

``DemoRig`` runs a ``PatrolService`` (its own Zenoh session, a peer listening on a unix
socket) and an in-process ``sim.bridge.SimBridge`` (a second session connecting to it), with
the simulator's speed limits taken from the daemon config so the driven loop matches the
planned one. The integration tests and benchmarks use the same rig.

The command patrols ``--loops`` loops at ``--time-scale`` x real time on the bundled map (or
``--map``), prints a status line (rewritten in place on a TTY, one line per loop otherwise),
then a summary (loops, measured vs planned loop time, revisit figures, alerts), and leaves
``DIR/*.mcap`` and ``DIR/trajectory.png`` (the driven trajectory over the plan). Exit 0 after
the loops, 1 when they did not complete within the wall-time limit, 2 on bad input.
"""

from __future__ import annotations

import argparse
import contextlib
import logging
import shutil
import sys
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from pydantic import BaseModel

from fare_patrol.daemon.bus import ZenohBus
from fare_patrol.daemon.config import ConfigError, DaemonConfig, config_from_mapping, load_config
from fare_patrol.daemon.protocol import Alert, PatrolEvent, RevisitReport, RobotPose
from fare_patrol.daemon.service import PatrolService, ServiceError
from fare_patrol.daemon.zenoh_config import ZenohSettings, socket_endpoint
from fare_patrol.planner.errors import PlanningError
from fare_patrol.planner.grid import Pose
from fare_patrol.planner.map_io import load_map
from fare_patrol.sim.bridge import SimBridge, SimConfig
from fare_patrol.sim.faults import SimFaults
from fare_patrol.sim.kinematics import Limits

ROOT = Path(__file__).resolve().parent.parent
DEFAULT_CONFIG = ROOT / "configs" / "default.yaml"
DEFAULT_MAP = ROOT / "configs" / "maps" / "recycling_yard.yaml"
DEMO_TIME_SCALE = 40.0
"""``make demo``'s speed-up: two loops of the bundled map (~1250 s of sim time each) take
about 65 s of wall time, plus ~10 s of planning."""


def sim_limits(config: DaemonConfig) -> Limits:
    """Simulator limits that drive at the speeds the plan's revisit time assumes.

    The planner's revisit model has no acceleration phases, so the simulated robot gets brisk
    accelerations (about 0.2 s to full speed or turn rate) to match it.
    """
    return Limits(
        max_speed_mps=config.robot.v_lin_mps,
        max_turn_rate_radps=config.robot.v_ang_radps,
        max_accel_mps2=max(1.5, 5.0 * config.robot.v_lin_mps),
        max_ang_accel_radps2=max(3.0, 5.0 * config.robot.v_ang_radps),
    )


@dataclass
class Observed:
    """What the rig saw on the daemon's side (filled on the service's loop thread)."""

    poses: list[tuple[float, float, float]] = field(default_factory=list)
    events: list[PatrolEvent] = field(default_factory=list)
    alerts: list[Alert] = field(default_factory=list)
    revisit: RevisitReport | None = None
    lock: threading.Lock = field(default_factory=threading.Lock)

    def kinds(self, kind: str) -> list[PatrolEvent]:
        with self.lock:
            return [event for event in self.events if event.kind == kind]


class DemoRig:
    """Daemon + simulator over real Zenoh (unix socket); a context manager.

    ``start()`` starts the daemon (planning its map), its loop thread and the bridge;
    ``kill_bridge()`` / ``start_bridge()`` take the bridge away and bring it back at the
    robot's last pose; ``close()`` stops everything (bounded).
    """

    def __init__(
        self,
        config: DaemonConfig,
        *,
        time_scale: float = 20.0,
        faults: SimFaults | None = None,
        keep_poses: int = 200_000,
    ) -> None:
        self.config = config
        self.time_scale = time_scale
        self.faults = faults or SimFaults()
        self.keep_poses = keep_poses
        self.endpoint = (config.zenoh.listen or [""])[0]
        self.service = PatrolService(config)
        self.observed = Observed()
        self.bridge: SimBridge | None = None
        self._sim_bus: ZenohBus | None = None
        self._thread: threading.Thread | None = None
        self._last_pose: Pose | None = None
        self.service.add_listener(self._listen)

    @classmethod
    def config_for(
        cls, directory: Path, map_path: Path, overrides: dict[str, Any] | None = None
    ) -> DaemonConfig:
        """A demo/test config: state, logs and the Zenoh socket under ``directory``."""
        data: dict[str, Any] = {
            "robot_id": "demo",
            "map": str(map_path),
            "state_dir": str(directory / "state"),
            "logging": {"mcap_dir": str(directory)},
            "zenoh": {"mode": "peer", "listen": [socket_endpoint(directory)], "lease_ms": 1000},
            "status_interval_s": 0.5,
            "revisit": {"check_interval_s": 0.5},
            "map_watch_interval_s": 0.5,
        }
        for key, value in (overrides or {}).items():
            if isinstance(value, dict) and isinstance(data.get(key), dict):
                data[key] = {**data[key], **value}
            else:
                data[key] = value
        return config_from_mapping(data, "<demo>", directory)

    def _listen(self, key: str, message: BaseModel) -> None:
        observed = self.observed
        if isinstance(message, RobotPose):
            self._last_pose = Pose(message.x_m, message.y_m, message.yaw_rad)
            if len(observed.poses) < self.keep_poses:
                observed.poses.append((message.stamp_s, message.x_m, message.y_m))
        elif isinstance(message, PatrolEvent):
            with observed.lock:
                observed.events.append(message)
        elif isinstance(message, Alert):
            with observed.lock:
                observed.alerts.append(message)
        elif isinstance(message, RevisitReport):
            observed.revisit = message

    def start(self, *, bridge: bool = True) -> DemoRig:
        """Start the daemon and its loop thread, then (unless ``bridge=False``) the bridge."""
        self.service.start()
        self._thread = threading.Thread(target=self.service.run, name="patrol-loop", daemon=True)
        self._thread.start()
        if bridge:
            self.start_bridge()
        return self

    def start_bridge(self, faults: SimFaults | None = None) -> SimBridge:
        """Open the simulator's session and start the bridge (at the last pose, if any)."""
        settings = ZenohSettings(mode="peer", listen=(), connect=(self.endpoint,), lease_ms=1000)
        self._sim_bus = ZenohBus.open(settings)
        assert self.service.active is not None
        grid = self.service.active.grid
        config = SimConfig(
            time_scale=self.time_scale,
            limits=sim_limits(self.config),
            robot_radius_m=self.config.robot.radius_m,
            start=self._last_pose,
            faults=faults if faults is not None else self.faults,
        )
        self.bridge = SimBridge(self._sim_bus, grid, self.config.robot_id, config).start()
        return self.bridge

    def kill_bridge(self) -> None:
        """Stop the bridge and close its session (its liveliness token goes away)."""
        if self.bridge is not None:
            self.bridge.stop()
            self.bridge = None
        if self._sim_bus is not None:
            self._sim_bus.close()
            self._sim_bus = None

    def wait(self, condition: Callable[[], bool], timeout_s: float) -> bool:
        """Bounded polling on a real event (never a timing sleep)."""
        deadline = time.monotonic() + timeout_s
        while not condition():
            if time.monotonic() >= deadline or (self._thread and not self._thread.is_alive()):
                return bool(condition())
            time.sleep(0.01)
        return True

    def close(self) -> None:
        self.service.request_stop()
        if self._thread is not None:
            self._thread.join(timeout=5.0)
        self.service.stop()
        self.kill_bridge()

    def __enter__(self) -> DemoRig:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.close()


# --- summary and trajectory -------------------------------------------------------------------
def summary_lines(rig: DemoRig) -> list[str]:
    service = rig.service
    active = service.active
    assert active is not None
    loops = rig.observed.kinds("loop_completed")
    planned = float(active.plan.metrics.revisit_time_s)
    lines = [
        f"map: {active.map_path}",
        f"plan {active.plan_id}: {len(active.plan.waypoints)} waypoints, "
        f"coverage {active.plan.metrics.coverage:.1%}, planned loop {planned:.1f} s",
        f"loops completed: {len(loops)}",
    ]
    for event in loops:
        measured = float(event.data.get("loop_time_s", 0.0))
        error = (measured - planned) / planned if planned > 0 else 0.0
        lines.append(f"  loop {event.data.get('loop')}: {measured:.1f} s ({error:+.1%} vs plan)")
    report = rig.observed.revisit
    if report is not None:
        lines.append(
            f"revisit: worst idleness {report.worst_idleness_s:.1f} s, average "
            f"{report.average_idleness_s:.1f} s, deadline {report.deadline_s:.1f} s, "
            f"cells seen {report.cells_seen_fraction:.1%}"
        )
    raised = [alert for alert in rig.observed.alerts if alert.active]
    lines.append(f"alerts raised: {len(raised)}")
    lines.extend(f"  {alert.kind}: {alert.message}" for alert in raised[:10])
    skipped = rig.observed.kinds("goal_skipped")
    lines.append(
        f"goals: {service.patrol.goals_sent} sent, {service.patrol.goals_reached} reached, "
        f"{len(skipped)} skipped"
    )
    return lines


def write_trajectory_png(rig: DemoRig, path: Path) -> Path:
    """The plan (seen area, footprints, loop, start, key figures) with the driven trajectory
    over it, drawn by ``planner.render.render_patrol_plan`` like ``fare-patrol plan
    --report``, so the planned and the driven loop look the same."""
    import numpy as np

    from fare_patrol.planner.render import render_patrol_plan, write_png

    active = rig.service.active
    assert active is not None
    trajectory = np.array([(x, y) for _, x, y in rig.observed.poses], dtype=np.float64)
    loops = rig.observed.kinds("loop_completed")
    measured = ", ".join(f"{float(e.data.get('loop_time_s', 0.0)):.0f} s" for e in loops[:4])
    title = f"plan {active.plan_id}: planned loop and driven trajectory"
    if measured:
        title += f" ({len(loops)} loops: {measured})"
    image = render_patrol_plan(active.plan, trajectory_m=trajectory.reshape(-1, 2), title=title)
    path.parent.mkdir(parents=True, exist_ok=True)
    write_png(image, path)
    return path


# --- the command ------------------------------------------------------------------------------
def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--map", type=Path, default=None, help="map_server YAML (default: bundled)")
    parser.add_argument("--config", type=Path, default=None, help="daemon config to start from")
    parser.add_argument("--loops", type=int, default=2, help="loops to patrol (default 2)")
    parser.add_argument(
        "--time-scale", type=float, default=DEMO_TIME_SCALE, help="sim speed-up (default 40)"
    )
    parser.add_argument("--out", type=Path, default=Path("out/demo"), help="output directory")
    parser.add_argument(
        "--max-wall-s", type=float, default=600.0, help="give up after this many wall seconds"
    )
    parser.add_argument("--quiet", action="store_true", help="no status lines, only the summary")


def _config(args: argparse.Namespace, out: Path) -> DaemonConfig:
    base: dict[str, Any] = {}
    if args.config is not None:
        loaded = load_config(args.config)
        base = loaded.model_dump(
            exclude={"source", "state_dir", "logging", "zenoh", "map"}, mode="json"
        )
    elif DEFAULT_CONFIG.is_file():
        loaded = load_config(DEFAULT_CONFIG)
        base = loaded.model_dump(
            exclude={"source", "state_dir", "logging", "zenoh", "map"}, mode="json"
        )
    map_path = Path(args.map) if args.map is not None else DEFAULT_MAP
    if not map_path.is_file():
        raise ConfigError(str(map_path), "map", "not found")
    base.pop("robot_id", None)
    base.update({"logging": {"mcap_dir": str(out)}})
    return DemoRig.config_for(out, map_path.resolve(), {"robot_id": "demo", **base})


def run(args: argparse.Namespace) -> int:
    logging.basicConfig(level=logging.WARNING, format="%(levelname)s %(name)s: %(message)s")
    logging.getLogger("apscheduler").setLevel(logging.WARNING)
    if args.loops < 1 or not args.time_scale > 0:
        print("fare-patrol demo: --loops must be >= 1 and --time-scale > 0", file=sys.stderr)
        return 2
    out = Path(args.out).resolve()  # config paths resolve against their own folder
    try:
        out.mkdir(parents=True, exist_ok=True)
        for stale in (out / "state",):
            shutil.rmtree(stale, ignore_errors=True)  # a demo always starts cold
        config = _config(args, out)
        load_map(config.map)  # bad map: one line, before anything starts
    except (ConfigError, PlanningError, OSError) as error:
        print(f"fare-patrol demo: {error}", file=sys.stderr)
        return 2
    tty = sys.stdout.isatty() and not args.quiet
    rig = DemoRig(config, time_scale=args.time_scale)
    started = time.monotonic()
    try:
        try:
            rig.start()
        except ServiceError as error:
            print(f"fare-patrol demo: {error}", file=sys.stderr)
            return 2
        done = rig.wait(lambda: _progress(rig, args, tty, started), args.max_wall_s)
    except KeyboardInterrupt:
        done = False
    finally:
        rig.close()
    if tty:
        print()
    png = out / "trajectory.png"
    with contextlib.suppress(OSError):
        write_trajectory_png(rig, png)
    for line in summary_lines(rig):
        print(line)
    files = getattr(rig.service.recorder, "files", [])
    print(f"wall time: {time.monotonic() - started:.1f} s at {args.time_scale:g}x")
    print(f"mcap: {', '.join(str(f) for f in files) or '(none)'}")
    print(f"trajectory: {png}")
    return 0 if done else 1


_last_printed = {"loops": -1, "wall": 0.0}


def _progress(rig: DemoRig, args: argparse.Namespace, tty: bool, started: float) -> bool:
    loops = len(rig.observed.kinds("loop_completed"))
    patrol = rig.service.patrol
    now = time.monotonic()
    if not args.quiet and (
        (tty and now - _last_printed["wall"] > 0.2) or loops != _last_printed["loops"]
    ):
        _last_printed["wall"] = now
        _last_printed["loops"] = loops
        count = len(rig.service.active.plan.waypoints) if rig.service.active else 0
        line = (
            f"[{now - started:6.1f} s wall | {rig.service.now_s():8.1f} s sim] "
            f"{patrol.state.value:>10} waypoint {patrol.index + 1}/{count} "
            f"loops {loops}/{args.loops} alerts {len(rig.service.active_alerts)}"
        )
        print(("\r" + line) if tty else line, end="" if tty else "\n", flush=True)
    return bool(loops >= args.loops)
