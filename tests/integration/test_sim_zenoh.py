"""The simulator as a motion bridge over real Zenoh on unix sockets (no ports, no collisions).

The "daemon side" here is a plain ZenohBus peer that sends goals and decodes what comes back.
"""

from __future__ import annotations

import math
import os
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pytest

from fare_patrol.daemon.bus.zenoh import ZenohBus
from fare_patrol.daemon.protocol import Clock, Decoder, Goal, GoalStatus, Keys, RobotPose
from fare_patrol.planner.grid import OCCUPIED, Cell, OccupancyGrid
from fare_patrol.planner.map_io import load_map, save_map
from fare_patrol.sim.bridge import SimBridge, SimConfig
from tests.helpers.maps import BUNDLED_MAP, ROOMS, ROOT, grid_of, shared_map
from tests.helpers.zenoh import connector, listener, unix_endpoint, wait_until

pytestmark = pytest.mark.integration
KEYS = Keys("r1")


@dataclass
class DaemonSide:
    """Sends goals, decodes pose/clock/status with wall receive times, watches liveliness."""

    bus: ZenohBus
    poses: list[RobotPose] = field(default_factory=list)
    clocks: list[tuple[float, Clock]] = field(default_factory=list)
    statuses: list[GoalStatus] = field(default_factory=list)
    alive: list[tuple[float, bool]] = field(default_factory=list)
    lock: threading.Lock = field(default_factory=threading.Lock)

    def __post_init__(self) -> None:
        pose, clock, status = Decoder(RobotPose), Decoder(Clock), Decoder(GoalStatus)

        def on_pose(_key: str, payload: bytes) -> None:
            message = pose.decode(payload)
            if message is not None:
                with self.lock:
                    self.poses.append(message)

        def on_clock(_key: str, payload: bytes) -> None:
            message = clock.decode(payload)
            if message is not None:
                with self.lock:
                    self.clocks.append((time.monotonic(), message))

        def on_status(_key: str, payload: bytes) -> None:
            message = status.decode(payload)
            if message is not None:
                with self.lock:
                    self.statuses.append(message)

        self.bus.subscribe(KEYS.pose, on_pose)
        self.bus.subscribe(KEYS.clock, on_clock)
        self.bus.subscribe(KEYS.status, on_status)
        self.bus.watch_liveliness(
            KEYS.alive_bridge, lambda k, alive: self.alive.append((time.monotonic(), alive))
        )

    def states(self, goal_id: str) -> list[GoalStatus]:
        with self.lock:
            return [s for s in self.statuses if s.goal_id == goal_id]

    def send_goal(self, goal_id: str, x_m: float, y_m: float, yaw_rad: float) -> None:
        goal = Goal(goal_id=goal_id, seq=0, plan_id="test", x_m=x_m, y_m=y_m, yaw_rad=yaw_rad)
        self.bus.publish(KEYS.goal, goal.to_bytes())

    def wait_terminal(self, goal_id: str, timeout_s: float) -> GoalStatus:
        terminal = ("reached", "failed", "canceled")
        assert wait_until(
            lambda: any(s.state in terminal for s in self.states(goal_id)), timeout_s
        ), f"{goal_id}: no terminal status within {timeout_s} s: {self.states(goal_id)}"
        return next(s for s in self.states(goal_id) if s.state in terminal)


@pytest.fixture
def buses(tmp_path: Path) -> Iterator[tuple[ZenohBus, ZenohBus]]:
    endpoint = unix_endpoint(tmp_path, "sim")
    sim_bus = ZenohBus.open(listener(endpoint))
    daemon_bus = ZenohBus.open(connector(endpoint))
    assert wait_until(lambda: sim_bus.peers() and daemon_bus.peers(), 5.0)
    yield sim_bus, daemon_bus
    daemon_bus.close()
    sim_bus.close()


def start_bridge(bus: ZenohBus, grid: OccupancyGrid, time_scale: float, **kw: object) -> SimBridge:
    bridge = SimBridge(bus, grid, "r1", SimConfig(time_scale=time_scale, **kw))  # type: ignore[arg-type]
    return bridge.start()


def drive_sequence(
    grid: OccupancyGrid, buses: tuple[ZenohBus, ZenohBus], goals: list[tuple[float, float, float]]
) -> None:
    """Send goals one after the other; each is reached in the predicted time, never in a wall."""
    sim_bus, daemon_bus = buses
    daemon = DaemonSide(daemon_bus)
    bridge = start_bridge(sim_bus, grid, 50.0)
    try:
        assert wait_until(lambda: daemon_bus.has_subscribers(KEYS.goal), 5.0)
        for index, (x_m, y_m, yaw_rad) in enumerate(goals):
            goal_id = f"g{index}"
            daemon.send_goal(goal_id, x_m, y_m, yaw_rad)
            reached = daemon.wait_terminal(goal_id, 60.0)
            assert reached.state == "reached", reached.reason
            active = next(s for s in daemon.states(goal_id) if s.state == "active")
            predicted = bridge.world.predictions[goal_id]
            assert f"predicted {predicted:.2f} s" in active.reason
            measured = reached.stamp_s - active.stamp_s
            assert measured == pytest.approx(predicted, rel=0.10), (goal_id, measured, predicted)
        assert bridge.stats()["slipped_wall_s"] < 1.0
    finally:
        bridge.stop()
    with daemon.lock:
        poses = list(daemon.poses)
    assert len(poses) > 100
    for pose in poses:
        cell = grid.world_to_cell((pose.x_m, pose.y_m))
        assert grid.in_bounds(cell) and grid.occupancy[cell.row, cell.col] != OCCUPIED, pose
    stamps = [pose.stamp_s for pose in poses]
    assert stamps == sorted(stamps)


def spread_goals(grid: OccupancyGrid, count: int, seed: int) -> list[tuple[float, float, float]]:
    """``count`` reachable goals, well clear of walls, from a seeded draw."""
    from fare_patrol.planner.free_space import compute_free_space

    free_space = compute_free_space(grid, 0.15)
    mask = free_space.reachable & (free_space.clearance_m > 0.35)
    rows, cols = np.nonzero(mask)
    rng = np.random.default_rng(seed)
    picks = rng.choice(rows.size, size=count, replace=False)
    out = []
    for pick in picks:
        point = grid.cell_to_world(Cell(int(rows[pick]), int(cols[pick])))
        out.append((point.x_m, point.y_m, float(rng.uniform(-math.pi, math.pi))))
    return out


@pytest.mark.slow
def test_goal_sequence_on_the_house_map(buses: tuple[ZenohBus, ZenohBus]) -> None:
    grid = load_map(shared_map("house"))
    drive_sequence(grid, buses, spread_goals(grid, 5, seed=11))


@pytest.mark.slow
def test_goal_sequence_on_the_bundled_map(buses: tuple[ZenohBus, ZenohBus]) -> None:
    if not BUNDLED_MAP.exists():
        pytest.skip(f"bundled map {BUNDLED_MAP} not generated yet")
    grid = load_map(BUNDLED_MAP)
    drive_sequence(grid, buses, spread_goals(grid, 5, seed=5))


def test_goals_failures_and_junk_on_a_small_map(buses: tuple[ZenohBus, ZenohBus]) -> None:
    grid = grid_of(ROOMS)
    sim_bus, daemon_bus = buses
    daemon = DaemonSide(daemon_bus)
    bridge = start_bridge(sim_bus, grid, 50.0, robot_radius_m=0.1)
    try:
        assert wait_until(lambda: daemon_bus.has_subscribers(KEYS.goal), 5.0)
        junk = [
            (b"\x00\x01\x02", "not_json"),
            (b"{]", "not_json"),
            (b'{"version": 1}', "invalid"),
            (b"{" * 100_000, "oversized"),
        ]
        for payload, reason in junk:
            # Zenoh's DROP congestion control may lose a put (under load, or right after the
            # 100 kB one): send each piece until the bridge has counted it, a bounded few times
            before = bridge.stats()["goal"]["rejected"].get(reason, 0)
            for _ in range(10):
                daemon_bus.publish(KEYS.goal, payload)
                counted = lambda: bridge.stats()["goal"]["rejected"].get(reason, 0) > before  # noqa: E731, B023
                if wait_until(counted, 1.0):
                    break
            assert bridge.stats()["goal"]["rejected"].get(reason, 0) > before, reason
        daemon.send_goal("unreachable", 2.25, 0.65, 0.0)
        assert daemon.wait_terminal("unreachable", 5.0).reason.startswith("unreachable")
        daemon.send_goal("wall", 1.25, 1.0, 0.0)
        assert daemon.wait_terminal("wall", 5.0).reason.startswith("goal inside an obstacle")
        daemon.send_goal("ok", 1.65, 0.25, 1.0)
        assert daemon.wait_terminal("ok", 10.0).state == "reached"
        stats = bridge.stats()
        assert set(stats["goal"]["rejected"]) == {"not_json", "invalid", "oversized"}
        assert stats["goal"]["rejected"]["not_json"] >= 2
        assert stats["goal"]["accepted"] == 3  # each goal was answered: none was lost
    finally:
        bridge.stop()


def test_time_scale_holds_at_50x(buses: tuple[ZenohBus, ZenohBus]) -> None:
    sim_bus, daemon_bus = buses
    daemon = DaemonSide(daemon_bus)
    bridge = start_bridge(sim_bus, grid_of(ROOMS), 50.0, robot_radius_m=0.1)
    try:
        assert wait_until(lambda: len(daemon.clocks) >= 2, 5.0)
        with daemon.lock:
            wall0, clock0 = daemon.clocks[-1]
        assert wait_until(lambda: daemon.clocks[-1][1].sim_time_s >= clock0.sim_time_s + 50.0, 5.0)
        with daemon.lock:
            wall1, clock1 = daemon.clocks[-1]
    finally:
        bridge.stop()
    ratio = (clock1.sim_time_s - clock0.sim_time_s) / (wall1 - wall0)
    assert clock1.time_scale == 50.0
    assert 25.0 < ratio < 65.0, ratio  # generous: the machine is shared


def spawn_sim(tmp_path: Path, endpoint: str, *extra: str) -> subprocess.Popen[str]:
    """``fare-patrol sim`` on the ROOMS map; returns once it printed ``ready``."""
    map_yaml = save_map(grid_of(ROOMS), tmp_path / "rooms.yaml")
    command = [
        sys.executable, "-m", "fare_patrol.daemon.cli", "sim", "--map", str(map_yaml),
        "--radius", "0.1", "--listen", endpoint, "--robot-id", "r1", *extra,
    ]  # fmt: skip
    env = dict(os.environ)
    proc = subprocess.Popen(
        command, cwd=ROOT, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
    )
    assert proc.stdout is not None
    line = proc.stdout.readline()  # bounded: the process prints it or exits
    if "ready" not in line:
        proc.kill()
        _, err = proc.communicate(timeout=10)
        raise AssertionError(f"sim did not start: {line!r} {err!r}")
    return proc


def reap(proc: subprocess.Popen[str]) -> None:
    if proc.poll() is None:
        proc.kill()
    proc.communicate(timeout=10)


def test_liveliness_of_a_killed_sim_process(tmp_path: Path) -> None:
    endpoint = unix_endpoint(tmp_path, "proc")
    proc = spawn_sim(tmp_path, endpoint, "--time-scale", "20")
    try:
        daemon_bus = ZenohBus.open(connector(endpoint))
        try:
            daemon = DaemonSide(daemon_bus)
            assert wait_until(lambda: any(alive for _, alive in daemon.alive), 5.0)
            assert wait_until(lambda: len(daemon.poses) > 3, 5.0)
            killed_at = time.monotonic()
            proc.send_signal(signal.SIGKILL)
            assert wait_until(lambda: any(not alive for _, alive in daemon.alive), 2.0)
            gone_at = next(t for t, alive in daemon.alive if not alive)
            assert gone_at - killed_at < 2.0
        finally:
            daemon_bus.close()
    finally:
        reap(proc)


def test_injected_death_closes_the_session_and_comes_back(tmp_path: Path) -> None:
    faults = tmp_path / "faults.yaml"
    faults.write_text("deaths: [{at_s: 5.0, down_s: 10.0}]\n")
    endpoint = unix_endpoint(tmp_path, "die")
    proc = spawn_sim(tmp_path, endpoint, "--time-scale", "10", "--faults", str(faults))
    try:
        daemon_bus = ZenohBus.open(connector(endpoint))
        try:
            daemon = DaemonSide(daemon_bus)
            assert wait_until(lambda: [a for _, a in daemon.alive] == [True, False, True], 8.0), (
                daemon.alive
            )
            with daemon.lock:
                stamps = [pose.stamp_s for pose in daemon.poses]
            assert not any(5.0 < stamp < 15.0 for stamp in stamps)
            assert wait_until(lambda: daemon.poses[-1].stamp_s > 15.5, 3.0)
            proc.send_signal(signal.SIGTERM)
            assert proc.wait(timeout=10) == 0
        finally:
            daemon_bus.close()
    finally:
        reap(proc)
