"""sd_notify over a real AF_UNIX datagram socket, watchdog settings, and the unit file."""

from __future__ import annotations

import os
import shutil
import socket
import subprocess
import time
import uuid
from collections.abc import Iterator
from pathlib import Path

import pytest

from fare_patrol.daemon.service.systemd import Watchdog, notify, watchdog_interval_s
from tests.helpers.maps import ROOT
from tests.helpers.systemd import NotifyServer

UNIT = ROOT / "systemd" / "fare-patrol.service"


@pytest.fixture(params=["path", "abstract"])
def server(request: pytest.FixtureRequest, tmp_path: Path) -> Iterator[NotifyServer]:
    address = str(tmp_path / "notify.sock") if request.param == "path" else f"@fare-{uuid.uuid4()}"
    with NotifyServer(address) as srv:
        yield srv


def test_notify_sends_one_datagram_per_call(server: NotifyServer) -> None:
    env = {"NOTIFY_SOCKET": server.address}
    assert notify("READY=1", "STATUS=patrolling", env=env)
    assert notify("WATCHDOG=1", env=env)
    assert server.wait_for(2) == ["READY=1\nSTATUS=patrolling", "WATCHDOG=1"]


def test_watchdog_helper_messages(server: NotifyServer) -> None:
    dog = Watchdog(env={"NOTIFY_SOCKET": server.address, "WATCHDOG_USEC": "30000000"})
    assert dog.enabled and dog.interval_s == 15.0
    assert dog.ready("plan p1: 12 waypoints")
    assert dog.status("patrolling\nwaypoint 3")  # a newline must not start a new assignment
    assert dog.watchdog()
    assert dog.stopping("shutting down")
    messages = server.wait_for(4)
    assert messages[0] == f"READY=1\nMAINPID={os.getpid()}\nSTATUS=plan p1: 12 waypoints"
    assert messages[1:] == [
        "STATUS=patrolling waypoint 3",
        "WATCHDOG=1",
        "STOPPING=1\nSTATUS=shutting down",
    ]
    assert dog.sent == 4


def test_no_notify_socket_is_a_no_op() -> None:
    assert notify("READY=1", env={}) is False
    dog = Watchdog(env={})
    assert not dog.enabled and dog.interval_s is None
    assert dog.ready() is False and dog.sent == 0


def test_missing_socket_and_relative_path_do_not_raise(tmp_path: Path) -> None:
    assert notify("READY=1", env={"NOTIFY_SOCKET": str(tmp_path / "absent.sock")}) is False
    assert notify("READY=1", env={"NOTIFY_SOCKET": "relative.sock"}) is False


def test_a_full_queue_never_hangs(tmp_path: Path) -> None:
    address = str(tmp_path / "stuck.sock")
    stuck = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    stuck.bind(address)  # bound, never read: the queue fills after ~10 datagrams
    try:
        env = {"NOTIFY_SOCKET": address}
        started = time.monotonic()
        results = [notify("WATCHDOG=1", env=env, timeout_s=0.05) for _ in range(30)]
        assert time.monotonic() - started < 10.0
        assert results[0] is True and results[-1] is False
    finally:
        stuck.close()


@pytest.mark.parametrize(
    "env, expected",
    [
        ({"WATCHDOG_USEC": "30000000"}, 15.0),
        ({"WATCHDOG_USEC": "30000000", "WATCHDOG_PID": str(os.getpid())}, 15.0),
        ({"WATCHDOG_USEC": "30000000", "WATCHDOG_PID": "1"}, None),
        ({"WATCHDOG_USEC": "junk"}, None),
        ({"WATCHDOG_USEC": "0"}, None),
        ({}, None),
    ],
)
def test_watchdog_interval(env: dict[str, str], expected: float | None) -> None:
    assert watchdog_interval_s(env) == expected


def parse_unit(text: str) -> dict[str, dict[str, list[str]]]:
    """systemd unit syntax: [Section], Key=Value, keys may repeat, '#'/';' comments."""
    sections: dict[str, dict[str, list[str]]] = {}
    current: dict[str, list[str]] | None = None
    for raw in text.splitlines():
        line = raw.strip()
        if not line or line[0] in "#;":
            continue
        if line.startswith("[") and line.endswith("]"):
            current = sections.setdefault(line[1:-1], {})
            continue
        assert current is not None, f"key outside a section: {line}"
        key, _, value = line.partition("=")
        current.setdefault(key.strip(), []).append(value.strip())
    return sections


def test_unit_file_has_the_required_settings() -> None:
    unit = parse_unit(UNIT.read_text())
    service = {k: v[-1] for k, v in unit["Service"].items()}
    assert service["Type"] == "notify"
    assert service["NotifyAccess"] == "main"
    assert service["WatchdogSec"] == "30"
    assert service["Restart"] == "on-failure"
    assert "RestartSec" in service
    assert service["ExecStart"].startswith("/usr/local/bin/fare-patrol daemon --config ")
    assert service["KillSignal"] == "SIGTERM"
    assert int(service["TimeoutStopSec"]) >= 30
    assert service["StateDirectory"] == "fare-patrol"
    assert service["LogsDirectory"] == "fare-patrol"
    assert service["ConfigurationDirectory"] == "fare-patrol"
    assert service.get("DynamicUser") == "yes" or service.get("User") == "fare-patrol"
    for key in (
        "NoNewPrivileges",
        "ProtectHome",
        "PrivateTmp",
        "PrivateDevices",
        "ProtectKernelTunables",
        "ProtectKernelModules",
        "ProtectKernelLogs",
        "ProtectControlGroups",
        "RestrictNamespaces",
        "LockPersonality",
        "RestrictRealtime",
        "RestrictSUIDSGID",
    ):
        assert service[key] == "yes", key
    assert service["ProtectSystem"] == "strict"
    assert service["CapabilityBoundingSet"] == ""
    assert set(service["RestrictAddressFamilies"].split()) <= {
        "AF_UNIX",
        "AF_INET",
        "AF_INET6",
        "AF_NETLINK",
    }
    assert "@system-service" in unit["Service"]["SystemCallFilter"][0]
    assert unit["Install"]["WantedBy"] == ["multi-user.target"]


def test_systemd_analyze_verify_accepts_the_unit(tmp_path: Path) -> None:
    analyze = shutil.which("systemd-analyze")
    if analyze is None:
        pytest.skip("systemd-analyze is not installed")
    # verify checks that ExecStart exists; point it at a stand-in executable
    fake_bin = tmp_path / "fare-patrol"
    fake_bin.write_text("#!/bin/sh\nexit 0\n")
    fake_bin.chmod(0o755)
    unit = tmp_path / "fare-patrol.service"
    unit.write_text(UNIT.read_text().replace("/usr/local/bin/fare-patrol", str(fake_bin)))
    result = subprocess.run(
        [analyze, "verify", "--man=no", str(unit)],
        capture_output=True,
        text=True,
        timeout=60,
        check=False,
    )
    output = (result.stdout + result.stderr).strip()
    if "Failed to" in output and "bus" in output.lower():
        pytest.skip(f"systemd-analyze cannot run here: {output.splitlines()[0]}")
    problems = [line for line in output.splitlines() if "fare-patrol" in line]
    assert result.returncode == 0 and not problems, output
