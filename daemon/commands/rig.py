"""The rig: the patrol daemon and the simulator over real Zenoh on this machine.

``DemoRig`` runs a ``PatrolService`` (its own Zenoh session, a peer listening on a unix
socket) and an in-process simulator (a second session connecting to it), with the
simulator's speed limits taken from the daemon config so the driven loop matches the
planned one. The simulator is ``sim.bridge.SimBridge`` for the ``fare`` bridge, which is
also given the keepout areas of the daemon's plan (``SimConfig.keepout``) so the simulated
robot, which plans its own paths between goals, never drives through one; or the fake
Nav2 (``sim.nav2.FakeNav2``, NavigateToPose as zenoh-bridge-ros2dds or rmw_zenoh put it on
the wire) when the config's ``bridge.kind`` is ``nav2`` (``nav2_overrides`` makes such a
config). ``fare-patrol demo`` runs it; the integration tests and the benchmarks use the
same rig, so what they measure is what the demo shows.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

from pydantic import BaseModel

from fare_patrol.daemon.bus.zenoh import ZenohBus
from fare_patrol.daemon.bus.zenoh_config import ZenohSettings, socket_endpoint
from fare_patrol.daemon.config import DaemonConfig, config_from_mapping
from fare_patrol.daemon.protocol import Alert, PatrolEvent, RevisitReport, RobotPose
from fare_patrol.daemon.protocol.ros2 import Distro, Flavour
from fare_patrol.daemon.service.service import PatrolService
from fare_patrol.planner.grid import Pose
from fare_patrol.sim.bridge import SimBridge, SimConfig
from fare_patrol.sim.faults import SimFaults
from fare_patrol.sim.kinematics import Limits
from fare_patrol.sim.nav2 import FakeNav2, Nav2SimConfig

__all__ = ["BRIDGES", "DemoRig", "Observed", "nav2_overrides", "sim_limits", "socket_endpoint"]

BRIDGES = ("fare", "nav2-ros2dds", "nav2-rmw-zenoh")
"""What ``fare-patrol demo --bridge`` drives: the fare protocol or a fake Nav2 of each
deployment."""


def nav2_overrides(bridge: str, **nav2: Any) -> dict[str, Any]:
    """Config overrides of a rig on the fake Nav2 (``bridge`` is ``nav2-ros2dds`` or
    ``nav2-rmw-zenoh``): Jazzy, namespace ``/demo``, sim time (the fake runs faster than real
    time and publishes ``/clock``), the ROS map on ``map``, and no feedback downsampling
    (its limit is wall Hz: at 20x, 10 Hz of sim time is 200 Hz); ``nav2`` overrides those."""
    flavour = {"nav2-ros2dds": "ros2dds", "nav2-rmw-zenoh": "rmw_zenoh"}[bridge]
    settings = {
        "flavour": flavour,
        "namespace": "/demo",
        "distro": "jazzy",
        "use_sim_time": True,
        "map_topic": "map",
        "pose_source": "amcl_pose",
        "feedback_max_hz": 0.0,
        **nav2,
    }
    return {"bridge": {"kind": "nav2", "nav2": settings}}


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
    lock: threading.RLock = field(default_factory=threading.RLock)  # kinds() under the lock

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
        feedback_rate_hz: float = 10.0,
    ) -> None:
        self.config = config
        self.time_scale = time_scale
        self.faults = faults or SimFaults()
        self.feedback_rate_hz = feedback_rate_hz
        self.nav2: FakeNav2 | None = None
        """The fake Nav2 (``bridge.kind: nav2``), for its fault switches."""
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

    def start_bridge(self, faults: SimFaults | None = None) -> SimBridge | FakeNav2:
        """Open the simulator's session and start the bridge (at the last pose, if any)."""
        if self.config.bridge.kind == "nav2":
            return self.start_nav2(faults)
        settings = ZenohSettings(mode="peer", listen=(), connect=(self.endpoint,), lease_ms=1000)
        self._sim_bus = ZenohBus.open(settings)
        assert self.service.active is not None
        grid = self.service.active.grid
        zones = self.service.active.plan.zones  # the keepout the daemon planned with
        config = SimConfig(
            time_scale=self.time_scale,
            limits=sim_limits(self.config),
            robot_radius_m=self.config.robot.radius_m,
            start=self._last_pose,
            faults=faults if faults is not None else self.faults,
            keepout=zones.zone_map.keepout if zones is not None else None,
        )
        self.bridge = SimBridge(self._sim_bus, grid, self.config.robot_id, config).start()
        return self.bridge

    def start_nav2(
        self, faults: SimFaults | None = None, *, active: bool = True, **overrides: Any
    ) -> FakeNav2:
        """The fake Nav2 of the config's ``bridge.nav2`` on its own session (a new session
        each time it reappears: ``bus_factory``), at the last pose, driving the daemon's map
        at the daemon's speeds and goal tolerances; ``overrides`` replace fields of its
        ``Nav2SimConfig`` (e.g. another ``distro``), ``active=False`` starts its lifecycle
        inactive (it refuses goals until ``set_active(True)``)."""
        settings = ZenohSettings(
            mode="peer", listen=(), connect=(self.endpoint,), lease_ms=1000,
            options={"timestamping/enabled": True},  # cached (transient-local) publishers
        )  # fmt: skip

        def open_bus() -> ZenohBus:
            return ZenohBus.open(settings)

        assert self.service.active is not None
        nav2, config = self.config.bridge.nav2, self.config
        fake_config = Nav2SimConfig(
            flavour=Flavour(nav2.flavour), distro=Distro(nav2.distro), namespace=nav2.namespace,
            action=nav2.action, domain_id=nav2.domain_id, bridge_namespace=nav2.bridge_namespace,
            time_scale=self.time_scale, dt_s=min(0.025, 1.0 / self.feedback_rate_hz),
            feedback_rate_hz=self.feedback_rate_hz, limits=sim_limits(config),
            robot_radius_m=config.robot.radius_m, start=self._last_pose,
            xy_goal_tolerance_m=config.patrol.xy_tolerance_m,
            yaw_goal_tolerance_rad=config.patrol.yaw_tolerance_rad,
            blocked=tuple((faults or self.faults).blocked),
        )  # fmt: skip
        fake_config = replace(fake_config, **overrides)
        self.nav2 = FakeNav2(
            open_bus(), self.service.active.grid, fake_config, bus_factory=open_bus
        )
        self.nav2.set_active(active)
        return self.nav2.start()

    def kill_bridge(self) -> None:
        """Stop the bridge and close its session (its liveliness token goes away)."""
        if self.nav2 is not None:
            self.nav2.stop()  # closes its own session
            self.nav2 = None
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
