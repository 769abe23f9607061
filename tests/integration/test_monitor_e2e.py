"""``fare-patrol monitor --once`` against a running daemon (real Zenoh), then a stopped one."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from fare_patrol.daemon.bus.zenoh import ZenohBus
from fare_patrol.daemon.bus.zenoh_config import ZenohSettings
from fare_patrol.daemon.monitor import MonitorState, attach, rows
from tests.helpers.rig import make_rig
from tests.helpers.zenoh import wait_until

pytestmark = pytest.mark.integration


def monitor_once(endpoint: str, *extra: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [
            sys.executable,
            "-m",
            "fare_patrol.daemon.cli",
            "monitor",
            "--once",
            "--connect",
            endpoint,
            "--timeout-s",
            "3",
            *extra,
        ],
        capture_output=True,
        text=True,
        timeout=60,
        check=False,
    )


def test_monitor_once_shows_the_patrol_and_marks_a_stopped_daemon_lost(tmp_path: Path) -> None:
    rig = make_rig(tmp_path)
    rig.start()
    watcher: ZenohBus | None = None
    try:
        assert rig.wait(lambda: len(rig.observed.kinds("goal_reached")) >= 2, 60.0)
        plan_id = rig.service.active.plan_id  # type: ignore[union-attr]
        result = monitor_once(rig.endpoint, "--robot-id", "demo")
        assert result.returncode == 0, result.stderr
        assert "\x1b" not in result.stdout
        line = next(row for row in result.stdout.splitlines() if row.startswith("demo"))
        assert "patrolling" in line and plan_id in line and "LOST" not in line
        # every robot with '*'
        result = monitor_once(rig.endpoint)
        assert result.returncode == 0 and "demo" in result.stdout
        # a live model that sees the daemon go away
        watcher = ZenohBus.open(
            ZenohSettings(mode="peer", listen=(), connect=(rig.endpoint,), lease_ms=1000)
        )
        state = MonitorState()
        attach(watcher, state, "*")
        assert wait_until(lambda: rows(state) and rows(state)[0][1] == "patrolling", 10.0)
    finally:
        rig.close()
    assert wait_until(lambda: rows(state)[0][1].startswith("LOST"), 10.0)
    watcher.close()
    # a fresh --once for the named robot: no liveliness token any more, so LOST
    result = monitor_once(rig.endpoint, "--robot-id", "demo", "--timeout-s", "1")
    assert result.returncode == 0, result.stderr
    line = next(row for row in result.stdout.splitlines() if row.startswith("demo"))
    assert "LOST" in line
