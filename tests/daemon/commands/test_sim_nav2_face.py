"""``fare-patrol sim --face nav2-ros2dds | nav2-rmw-zenoh``: the fake Nav2 as a process over real
Zenoh — ready line, a goal driven to SUCCEEDED by a raw client, SIGTERM -> exit 0, bad
options -> one line and exit 2."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
from pathlib import Path

import pytest

from fare_patrol.daemon.bus.zenoh import ZenohBus
from fare_patrol.daemon.protocol.ros2 import Distro, Flavour, GoalResult, GoalStatusCode, Nav2Wire
from fare_patrol.planner.map_io import save_map
from tests.helpers.maps import ROOT, room_grid
from tests.helpers.nav2 import RawNav2Client
from tests.helpers.zenoh import connector, unix_endpoint, wait_until

pytestmark = pytest.mark.integration


def spawn(tmp_path: Path, *extra: str) -> subprocess.Popen[str]:
    map_yaml = save_map(room_grid(), tmp_path / "room.yaml")
    command = [
        sys.executable, "-m", "fare_patrol.daemon.cli", "sim", "--map", str(map_yaml),
        "--radius", "0.1", "--start", "1", "1", "0", "--time-scale", "20", *extra,
    ]  # fmt: skip
    return subprocess.Popen(
        command, cwd=ROOT, env=dict(os.environ), stdout=subprocess.PIPE,
        stderr=subprocess.PIPE, text=True,
    )  # fmt: skip


@pytest.mark.parametrize(
    ("face", "flavour", "distro"),
    [
        ("nav2-ros2dds", Flavour.ROS2DDS, Distro.HUMBLE),
        ("nav2-rmw-zenoh", Flavour.RMW_ZENOH, Distro.JAZZY),
    ],
)
def test_the_fake_nav2_runs_standalone(
    tmp_path: Path, face: str, flavour: Flavour, distro: Distro
) -> None:
    endpoint = unix_endpoint(tmp_path, "nav2")
    proc = spawn(
        tmp_path, "--face", face, "--distro", distro.value, "--namespace", "/bot1",
        "--listen", endpoint, "--feedback-rate", "50",
    )  # fmt: skip
    try:
        assert proc.stdout is not None
        line = proc.stdout.readline()  # bounded: the process prints it or exits
        assert "ready" in line and f"face={face}" in line, line
        bus = ZenohBus.open(connector(endpoint))
        try:
            wire = Nav2Wire(flavour, distro, namespace="/bot1")
            assert wait_until(lambda: bus.liveliness_get(wire.presence_pattern(), 1.0), 10.0)
            client = RawNav2Client(bus, wire)
            goal_id, reply = client.send_goal(2.0, 1.5)
            assert reply.accepted
            expected = GoalResult(
                GoalStatusCode.SUCCEEDED, *((0, "") if distro.has_error_code else ())
            )
            assert client.get_result(goal_id, 60.0) == expected
            assert client.feedback
        finally:
            bus.close()
        proc.send_signal(signal.SIGTERM)
        out, err = proc.communicate(timeout=20)
        assert proc.returncode == 0, err
        assert "stopped at sim t=" in out
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate(timeout=10)


def test_bad_namespace_is_one_line_and_exit_2(tmp_path: Path) -> None:
    proc = spawn(tmp_path, "--face", "nav2-ros2dds", "--namespace", "bot1", "--listen",
                 unix_endpoint(tmp_path, "bad"))  # fmt: skip
    _out, err = proc.communicate(timeout=60)
    assert proc.returncode == 2
    assert err.strip().count("\n") == 0 and "namespace 'bot1'" in err
