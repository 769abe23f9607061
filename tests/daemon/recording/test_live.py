"""The live view's model (``daemon.recording.live.LiveView``) over the in-memory bus with a
recording sink, and ``fare-patrol monitor --foxglove`` as a process: loopback, clean exit on
SIGTERM/SIGINT."""

from __future__ import annotations

import json
import re
import signal
import subprocess
import sys
from dataclasses import dataclass, field
from pathlib import Path

import psutil
import pytest
from google.protobuf import descriptor_pb2

from fare_patrol.daemon.bus.memory import InMemoryBus
from fare_patrol.daemon.bus.zenoh import ZenohBus
from fare_patrol.daemon.plans import plan_message
from fare_patrol.daemon.protocol import Alert, Keys, PatrolEvent, PatrolStatus, RobotPose
from fare_patrol.daemon.recording import foxglove
from fare_patrol.daemon.recording.live import LiveView, attach, parse_address
from fare_patrol.daemon.recording.schemas import viewer_rules
from fare_patrol.planner.grid import OccupancyGrid
from tests.helpers.maps import ROOT, room_grid
from tests.helpers.zenoh import listener, unix_endpoint, wait_until


@dataclass
class Sink:
    """A ``LiveSink`` that keeps what it was given (and checks each schema once)."""

    logged: list[tuple[str, str, str, bytes, int]] = field(default_factory=list)
    schemas: dict[str, tuple[str, str, bytes]] = field(default_factory=dict)

    def log(
        self,
        topic: str,
        schema_name: str,
        schema_encoding: str,
        schema_data: bytes,
        data: bytes,
        log_ns: int,
    ) -> None:
        known = self.schemas.setdefault(topic, (schema_name, schema_encoding, schema_data))
        assert known == (schema_name, schema_encoding, schema_data), topic  # one schema a topic
        self.logged.append((topic, schema_name, schema_encoding, data, log_ns))

    def topics(self) -> set[str]:
        return {topic for topic, *_ in self.logged}

    def last(self, topic: str) -> dict[str, object]:
        _, name, encoding, data, _ = [item for item in self.logged if item[0] == topic][-1]
        if encoding == "protobuf":
            return foxglove.to_json_dict(foxglove.decode(name, data))
        return dict(json.loads(data))


class Wall:
    def __init__(self) -> None:
        self.ns = 1_000_000_000_000

    def __call__(self) -> int:
        return self.ns


def demo_plan(grid: OccupancyGrid, robot_id: str = "r1") -> bytes:
    from fare_patrol.planner.pipeline import plan_patrol

    plan = plan_patrol(grid)
    return plan_message(plan, "plan-1", robot_id, grid.sha256, 1.0).to_bytes()


def test_live_channels_are_the_recordings(tmp_path: Path) -> None:
    grid = room_grid()
    sink, wall = Sink(), Wall()
    bus = InMemoryBus()
    view = LiveView(sink, "r1", grid=grid, wall_ns=wall)
    keys = Keys("r1")
    attach(bus, view, "r1", query_timeout_s=0.1)
    bus.publish(keys.patrol_plan, demo_plan(grid))
    for i in range(5):
        wall.ns += 10**9 // 10
        pose = RobotPose(stamp_s=0.1 * i, x_m=1.0 + 0.1 * i, y_m=1.0, yaw_rad=0.0)
        bus.publish(keys.pose, pose.to_bytes())
    status = PatrolStatus(robot_id="r1", stamp_s=2.0, state="patrolling", goal_id="g-1")
    bus.publish(keys.patrol_status, status.model_copy(update={"waypoint_index": 1}).to_bytes())
    alert = Alert(
        robot_id="r1",
        alert_id="w/1",
        kind="waypoint_overdue",
        active=True,
        stamp_s=3.0,
        message="late",
        waypoint_index=1,
    )
    bus.publish(keys.patrol_alert, alert.to_bytes())
    bus.publish(keys.patrol_event, PatrolEvent(robot_id="r1", stamp_s=3.0, kind="k").to_bytes())
    bus.publish(keys.patrol_event, b"{not json")  # counted and dropped
    expected = {
        "/map",
        "/plan/path",
        "/plan/waypoints",
        "/robot/fov",
        "/robot/pose",
        "/tf",
        "/patrol/goal",
        "/patrol/alerts",
        "/patrol/status",
        "/log",
        keys.patrol_plan,
        keys.pose,
        keys.patrol_status,
        keys.patrol_alert,
        keys.patrol_event,
    }
    assert sink.topics() == expected
    assert view.decoders["event"].rejected_total == 1
    for topic, (name, encoding, data) in sink.schemas.items():
        if encoding == "protobuf":
            files = descriptor_pb2.FileDescriptorSet.FromString(data)
            assert name.startswith("foxglove.") and files.file, topic
        else:
            assert encoding == "jsonschema"
            viewer_rules(json.loads(data), name)
    assert sink.last("/tf")["child_frame_id"] == "base_link"
    assert sink.last("/robot/pose")["pose"]["position"]["x"] == pytest.approx(1.4)  # type: ignore[index]
    goal = sink.last("/patrol/goal")["entities"][0]  # type: ignore[index]
    assert goal["texts"][0]["text"] == "goal: waypoint 1"
    alerts = sink.last("/patrol/alerts")["entities"]  # type: ignore[index]
    assert [e["texts"][0]["text"] for e in alerts] == ["waypoint_overdue #1"]
    lines = [
        foxglove.decode("foxglove.Log", d).message
        for t, _n, _e, d, _l in sink.logged
        if t == "/log"
    ]
    assert lines == ["alert raised: waypoint_overdue: late", "k: "]
    # every live message is stamped with the wall time it arrived
    assert {log_ns for *_, log_ns in sink.logged} <= {wall.ns - k * 10**8 for k in range(20)}


def test_every_robot_gets_its_own_pictures_and_poses_are_thinned() -> None:
    sink, wall = Sink(), Wall()
    bus = InMemoryBus()
    view = LiveView(sink, "*", wall_ns=wall, max_pose_hz=10.0)
    attach(bus, view, "*", query_timeout_s=0.1)
    for robot in ("a", "b"):
        for i in range(20):  # 20 poses in 0.19 s: 2 pass at 10 Hz
            wall.ns += 10**7
            pose = RobotPose(stamp_s=0.01 * i, x_m=1.0, y_m=2.0, yaw_rad=0.0)
            bus.publish(Keys(robot).pose, pose.to_bytes())
    assert {"/a/robot/pose", "/b/robot/pose", "/a/tf", "/b/tf"} <= sink.topics()
    assert sink.last("/b/tf")["child_frame_id"] == "b/base_link"
    poses = [item for item in sink.logged if item[0] == "/a/robot/pose"]
    assert len(poses) == 2 and view.poses_thinned == 2 * 18


def test_relatch_logs_the_latched_picture_again() -> None:
    grid = room_grid()
    sink = Sink()
    view = LiveView(sink, "r1", grid=grid, wall_ns=Wall())
    before = len([item for item in sink.logged if item[0] == "/map"])
    view.relatch("/map")
    view.relatch("/robot/pose")  # not latched: nothing
    assert len([item for item in sink.logged if item[0] == "/map"]) == before + 1 == 2


@pytest.mark.parametrize(
    "text, expected",
    [
        ("127.0.0.1:8765", ("127.0.0.1", 8765)),
        (":0", ("127.0.0.1", 0)),
        ("9000", ("127.0.0.1", 9000)),
    ],
)
def test_parse_address(text: str, expected: tuple[str, int]) -> None:
    assert parse_address(text) == expected


def test_parse_address_rejects_garbage() -> None:
    with pytest.raises(ValueError, match="expected HOST:PORT"):
        parse_address("localhost:http")


@pytest.mark.integration
@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT])
def test_monitor_foxglove_serves_on_loopback_and_exits_0_on_a_signal(
    tmp_path: Path, sig: signal.Signals
) -> None:
    endpoint = unix_endpoint(tmp_path)
    daemon_side = ZenohBus.open(listener(endpoint))
    process = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "fare_patrol.daemon.cli",
            "monitor",
            "--foxglove",
            "127.0.0.1:0",
            "--connect",
            endpoint,
        ],
        cwd=ROOT,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )
    try:
        assert process.stdout is not None
        line = process.stdout.readline()  # blocks until the server is up (bounded below)
        match = re.search(r"ws://127\.0\.0\.1:(\d+)", line)
        assert match, line
        port = int(match.group(1))

        def listening() -> list[str]:
            return [
                c.laddr.ip
                for c in psutil.Process(process.pid).net_connections(kind="tcp")
                if c.status == psutil.CONN_LISTEN and c.laddr.port == port
            ]

        assert wait_until(listening, 10.0)
        assert listening() == ["127.0.0.1"]  # loopback only
        process.send_signal(sig)
        assert process.wait(timeout=15.0) == 0
    finally:
        if process.poll() is None:
            process.kill()
            process.wait()
        if process.stdout is not None:
            process.stdout.close()
        daemon_side.close()


@pytest.mark.integration
def test_monitor_foxglove_on_a_taken_port_says_so_in_one_line(tmp_path: Path) -> None:
    import socket

    endpoint = unix_endpoint(tmp_path)
    daemon_side = ZenohBus.open(listener(endpoint))
    taken = socket.socket()
    try:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        port = taken.getsockname()[1]
        result = subprocess.run(
            [
                sys.executable,
                "-m",
                "fare_patrol.daemon.cli",
                "monitor",
                "--foxglove",
                f"127.0.0.1:{port}",
                "--connect",
                endpoint,
            ],
            cwd=ROOT,
            capture_output=True,
            text=True,
            timeout=60,
            check=False,
        )
    finally:
        taken.close()
        daemon_side.close()
    assert result.returncode == 1
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(
        f"fare-patrol monitor: --foxglove 127.0.0.1:{port}"
    )


def test_a_burst_on_a_channel_is_spaced_so_a_viewer_reads_no_high_rate() -> None:
    """Lichtblick rates a live topic by (messages - 1) / (last - first log time) and warns
    above 60 Hz: two events in the same millisecond read as 1000 Hz. Log times of a channel
    are kept 20 ms apart (never before the receipt), and a topic that stays above 50 Hz for
    over a second loses the excess, counted."""
    sink, wall = Sink(), Wall()
    bus = InMemoryBus()
    view = LiveView(sink, "*", wall_ns=wall)
    attach(bus, view, "*", query_timeout_s=0.1)
    key = Keys("r1").patrol_event
    for kind in ("goal_reached", "goal_sent", "goal_reached"):  # one millisecond
        event = PatrolEvent(robot_id="r1", stamp_s=1.0, kind=kind, data={"seq": 1})
        bus.publish(key, event.to_bytes())
    times = [item[4] for item in sink.logged if item[0] == key]
    assert times == [wall.ns, wall.ns + 20_000_000, wall.ns + 40_000_000]
    assert (len(times) - 1) / ((times[-1] - times[0]) / 1e9) <= 60.0
    for _ in range(200):  # 200 in one instant: 50 fit in the next second
        bus.publish(key, event.to_bytes())
    assert view.spaced_out == 200 - 48 and max(item[4] for item in sink.logged) <= wall.ns + 10**9
    wall.ns += 5 * 10**9  # later messages go at their receipt again
    bus.publish(key, event.to_bytes())
    assert sink.logged[-1][4] == wall.ns
