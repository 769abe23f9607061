"""The daemon as a process: ``fare-patrol daemon --config F`` under a fake systemd.

SIGTERM ends it cleanly (exit 0) with a complete, readable MCAP holding plan, map, goals,
poses, statuses and alerts; READY/STATUS/WATCHDOG/STOPPING arrive on NOTIFY_SOCKET.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

from fare_patrol.daemon.bus.zenoh import ZenohBus
from fare_patrol.daemon.bus.zenoh_config import socket_endpoint
from fare_patrol.daemon.commands.rig import sim_limits
from fare_patrol.daemon.config import load_config
from fare_patrol.daemon.protocol import Keys, PatrolStatus
from fare_patrol.daemon.recording.logread import read_all
from fare_patrol.planner.map_io import load_map
from fare_patrol.sim.bridge import SimBridge, SimConfig
from tests.helpers.maps import ROOT, write_room
from tests.helpers.rig import spawn_daemon
from tests.helpers.systemd import NotifyServer
from tests.helpers.zenoh import connector, wait_until

pytestmark = pytest.mark.integration


def write_config(tmp_path: Path) -> Path:
    map_path = write_room(tmp_path / "maps")
    data = {
        "robot_id": "life",
        "map": str(map_path),
        "sensor": {"range_m": 2.5},
        "planner": {"time_budget_s": 0.3, "heading_step_deg": 30.0},
        "zenoh": {"mode": "peer", "listen": [socket_endpoint(tmp_path)], "lease_ms": 1000},
        "bridge": {"lost_after_s": 4.0, "lost_after_wall_s": 0.3},
        "logging": {"mcap_dir": "logs", "flush_interval_s": 0.5},
        "state_dir": "state",
        "status_interval_s": 0.3,
    }
    path = tmp_path / "daemon.yaml"
    path.write_text(yaml.safe_dump(data))
    return path


def test_sigterm_stops_cleanly_with_a_complete_mcap_and_sd_notify(tmp_path: Path) -> None:
    config_path = write_config(tmp_path)
    config = load_config(config_path)
    notify = NotifyServer(tmp_path / "notify.sock")
    env = {**os.environ, "NOTIFY_SOCKET": notify.address, "WATCHDOG_USEC": "400000"}
    env.pop("WATCHDOG_PID", None)
    log_path = tmp_path / "daemon.log"
    log_file = log_path.open("wb")
    process = spawn_daemon(config_path, log_file, env)
    bridge = None
    bus = None
    try:
        ready = wait_until(lambda: any(line == "READY=1" for line in notify.lines()), 60.0)
        assert ready, log_path.read_text()
        endpoint = (config.zenoh.listen or [""])[0]
        bus = ZenohBus.open(connector(endpoint))
        statuses: list[PatrolStatus] = []
        keys = Keys("life")
        bus.subscribe(
            keys.patrol_status, lambda _k, p: statuses.append(PatrolStatus.model_validate_json(p))
        )
        grid = load_map(config.map)
        sim_config = SimConfig(time_scale=40.0, limits=sim_limits(config))
        bridge = SimBridge(bus, grid, "life", sim_config).start()
        assert wait_until(
            lambda: any(s.state == "patrolling" and s.goal_id for s in statuses), 30.0
        )
        assert wait_until(lambda: bridge.world.goals_received >= 3, 60.0)
        # a late joiner gets the current status and plan by query
        replies = bus.get(keys.patrol_plan, timeout_s=2.0)
        assert replies and b'"waypoints"' in replies[0]
        bridge.stop()  # the bridge goes away: an alert
        bridge = None
        assert wait_until(lambda: any("bridge_lost" in s.active_alerts for s in statuses), 15.0)
        assert wait_until(lambda: any(line == "WATCHDOG=1" for line in notify.lines()), 10.0)
        process.send_signal(signal.SIGTERM)
        code = process.wait(timeout=30.0)
        assert code == 0, log_path.read_text()
    finally:
        if bridge is not None:
            bridge.stop()
        if bus is not None:
            bus.close()
        if process.poll() is None:
            process.kill()
            process.wait(timeout=10.0)
        log_file.close()
        notify.close()
    lines = notify.lines()
    assert "READY=1" in lines and "STOPPING=1" in lines
    assert any(line.startswith("STATUS=") for line in lines)
    assert lines.index("STOPPING=1") > lines.index("READY=1")

    files = sorted((tmp_path / "logs").glob("*.mcap"))
    assert files
    records, result = read_all(files)
    assert not result.salvaged and result.lost_bytes == 0  # finished, indexed files
    topics = {record.topic for record in records}
    for wanted in (
        "/map",
        "/plan",
        keys.goal,
        keys.pose,
        keys.patrol_status,
        keys.patrol_alert,
    ):
        assert wanted in topics, (wanted, sorted(topics))
    alerts = [r.json() for r in records if r.topic == keys.patrol_alert]
    assert any(a["kind"] == "bridge_lost" for a in alerts)


def test_config_errors_are_one_line_and_exit_2(tmp_path: Path) -> None:
    bad = tmp_path / "bad.yaml"
    bad.write_text("robot_id: r1\nmap: m.yaml\nfailure:\n  retries: -1\n")
    result = subprocess.run(
        [sys.executable, "-m", "fare_patrol.daemon.cli", "daemon", "--config", str(bad)],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=60,
        env=dict(os.environ),
    )
    assert result.returncode == 2
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1, result.stderr
    assert str(bad) in lines[0] and "failure.retries" in lines[0]
