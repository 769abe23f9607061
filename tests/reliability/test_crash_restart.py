"""Crash safety and reconnection with real processes: SIGKILL of the daemon mid-patrol, and a
Zenoh router restarted between a client-mode daemon and a monitor.

The simulator runs in the test process (it listens on a unix socket; the daemon connects to
it), so the robot keeps its pose while the daemon dies and comes back, as on a real robot.
"""

from __future__ import annotations

import json
import os
import signal
import threading
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import pytest
import yaml

from fare_patrol.daemon.bus.zenoh import ZenohBus
from fare_patrol.daemon.bus.zenoh_config import ZenohSettings
from fare_patrol.daemon.protocol import Alert, Keys, PatrolEvent, PatrolStatus
from fare_patrol.daemon.recording.logread import read_all
from fare_patrol.daemon.service.service import PatrolService
from fare_patrol.planner.map_io import load_map
from fare_patrol.sim.bridge import SimBridge, SimConfig
from fare_patrol.sim.kinematics import Limits
from tests.helpers.maps import write_room
from tests.helpers.processes import Processes
from tests.helpers.rig import FAST_OVERRIDES
from tests.helpers.zenoh import listener, unix_endpoint, wait_until

pytestmark = pytest.mark.integration

ROBOT = "r1"
KEYS = Keys(ROBOT)
TIME_SCALE = 40.0
FLUSH_INTERVAL_S = 0.5
DAEMON = ["-c", "from daemon.cli import main; raise SystemExit(main())", "daemon", "--config"]


@dataclass
class Watch:
    """Statuses and events seen by a monitor session."""

    statuses: list[PatrolStatus] = field(default_factory=list)
    events: list[PatrolEvent] = field(default_factory=list)
    alerts: list[Alert] = field(default_factory=list)
    lock: threading.Lock = field(default_factory=threading.Lock)

    def attach(self, bus: ZenohBus) -> None:
        def on_status(_key: str, payload: bytes) -> None:
            with self.lock:
                self.statuses.append(PatrolStatus.model_validate_json(payload))

        def on_event(_key: str, payload: bytes) -> None:
            with self.lock:
                self.events.append(PatrolEvent.model_validate_json(payload))

        def on_alert(_key: str, payload: bytes) -> None:
            with self.lock:
                self.alerts.append(Alert.model_validate_json(payload))

        bus.subscribe(KEYS.patrol_status, on_status)
        bus.subscribe(KEYS.patrol_event, on_event)
        bus.subscribe(KEYS.patrol_alert, on_alert)

    def last(self) -> PatrolStatus | None:
        with self.lock:
            return self.statuses[-1] if self.statuses else None

    def count(self, kind: str) -> int:
        with self.lock:
            return sum(1 for event in self.events if event.kind == kind)


def _loops(watch: Watch) -> int:
    status = watch.last()
    return status.loop_count if status is not None else -1


def _daemon_config(directory: Path, map_path: Path, zenoh: dict[str, Any]) -> Path:
    data: dict[str, Any] = {
        **FAST_OVERRIDES,
        "robot_id": ROBOT,
        "map": str(map_path),
        "state_dir": str(directory / "state"),
        "logging": {"mcap_dir": str(directory / "logs"), "flush_interval_s": FLUSH_INTERVAL_S},
        "zenoh": zenoh,
        "status_interval_s": 0.2,
        "revisit": {"check_interval_s": 0.5},
    }
    path = directory / "daemon.yaml"
    path.write_text(yaml.safe_dump(data))
    return path


def _bridge(bus: ZenohBus, map_path: Path) -> SimBridge:
    config = SimConfig(
        time_scale=TIME_SCALE, limits=Limits(max_speed_mps=0.3, max_turn_rate_radps=0.52)
    )
    return SimBridge(bus, load_map(map_path), ROBOT, config).start()


@pytest.fixture
def hub(tmp_path: Path) -> Iterator[tuple[str, ZenohBus, SimBridge, Watch, Path]]:
    """A listening session in the test process carrying the simulator and a monitor."""
    endpoint = unix_endpoint(tmp_path, "hub")
    bus = ZenohBus.open(listener(endpoint))
    map_path = write_room(tmp_path / "maps")
    bridge = _bridge(bus, map_path)
    watch = Watch()
    watch.attach(bus)
    try:
        yield endpoint, bus, bridge, watch, map_path
    finally:
        bridge.stop()
        bus.close()


def test_sigkill_loses_at_most_the_last_flush_and_restart_resumes_persisted_state(
    tmp_path: Path, processes: Processes, hub: tuple[str, ZenohBus, SimBridge, Watch, Path]
) -> None:
    """SIGKILL mid-patrol: every MCAP file the daemon wrote is readable up to its last flush
    (records lost cover at most ~flush interval + 1 s), and the restarted daemon carries on
    with the same plan id and loop count (persisted state) instead of planning afresh and
    counting from zero. Fails without the periodic flush (nothing on disk) or without the
    persisted state (loop count back to 0)."""
    endpoint, _bus, sim, watch, map_path = hub
    zenoh = {"mode": "peer", "listen": [], "connect": [endpoint], "lease_ms": 1000}
    config = _daemon_config(tmp_path, map_path, zenoh)
    log = tmp_path / "daemon.log"
    first = processes.start([*DAEMON, str(config)], log=log)
    assert wait_until(lambda: _loops(watch) >= 2, 90.0), log.read_text()[-2000:]
    status = watch.last()
    assert status is not None
    plan_id = status.plan_id
    reached = watch.count("goal_reached")
    assert wait_until(lambda: watch.count("goal_reached") >= reached + 2, 30.0)
    killed_sim_s = sim.time_s
    os.kill(first.pid, signal.SIGKILL)
    first.wait(timeout=10)
    loops_before = max(s.loop_count for s in watch.statuses)

    files = sorted((tmp_path / "logs").glob("*.mcap"))
    assert files, "no MCAP file on disk"
    records, result = read_all(files)
    assert result.salvaged  # the open file had no footer
    assert not result.errors or all("truncat" in e or "lost" in e for e in result.errors)
    topics = {record.topic for record in records}
    assert {KEYS.pose, KEYS.goal, KEYS.patrol_status} <= topics
    # log_time is the daemon's bridge (sim) time line (docs/mcap.md): the records lost, in
    # wall seconds, are the sim time between the last one and the kill over the time scale
    last_s = max(r.log_time_ns for r in records) / 1e9
    lost_s = (killed_sim_s - last_s) / TIME_SCALE
    assert lost_s < FLUSH_INTERVAL_S + 1.5, f"{lost_s:.2f} s of records lost"

    state = json.loads((tmp_path / "state" / "state.json").read_text())
    assert state["plan_id"] == plan_id and state["loop_count"] >= 2

    with watch.lock:
        watch.statuses.clear()
    processes.start([*DAEMON, str(config)], log=log)
    assert wait_until(lambda: watch.last() is not None, 60.0), log.read_text()[-2000:]
    resumed = watch.last()
    assert resumed is not None
    assert resumed.plan_id == plan_id
    assert resumed.loop_count >= state["loop_count"]
    assert resumed.loop_count >= loops_before - 1  # at most the loop in progress is lost
    assert wait_until(lambda: watch.count("goal_reached") >= reached + 4, 60.0)


def test_a_daemon_started_after_the_bridge_raises_no_false_overdue_alerts(
    tmp_path: Path, processes: Processes, hub: tuple[str, ZenohBus, SimBridge, Watch, Path]
) -> None:
    """On a robot the bridge runs long before the daemon starts (or restarts): idleness must
    count from when the daemon started watching, not from bridge time 0. Fails when the
    revisit monitor's baseline is taken before the bridge clock is synced (every waypoint
    then looks idle for the bridge's whole uptime)."""
    endpoint, _bus, bridge, watch, map_path = hub
    assert wait_until(lambda: bridge.time_s > 200.0, 30.0)  # > 1 deadline (73 s) of sim time
    zenoh = {"mode": "peer", "listen": [], "connect": [endpoint], "lease_ms": 1000}
    config = _daemon_config(tmp_path, map_path, zenoh)
    processes.start([*DAEMON, str(config)], log=tmp_path / "daemon.log")
    assert wait_until(lambda: _loops(watch) >= 1, 90.0)
    with watch.lock:
        overdue = [a for a in watch.alerts if a.kind == "waypoint_overdue" and a.active]
    assert overdue == [], [a.message for a in overdue[:3]]


ROUTER_SCRIPT = """
import json, sys, time, zenoh
endpoint = sys.argv[1]
config = zenoh.Config.from_json5(json.dumps({
    "mode": "router", "listen": {"endpoints": [endpoint]}, "connect": {"endpoints": []},
    "scouting": {"multicast": {"enabled": False}, "delay": 0},
    "transport": {"link": {"tx": {"lease": 1000}}},
}))
session = zenoh.open(config)
print("ready", flush=True)
while True:
    time.sleep(1.0)
"""


def _start_router(processes: Processes, script: Path, endpoint: str, log: Path) -> Any:
    socket_path = Path(endpoint.split("/", 1)[1])
    socket_path.unlink(missing_ok=True)  # a SIGKILLed router leaves its socket file behind
    child = processes.start([str(script), endpoint], log=log)
    assert wait_until(lambda: "ready" in log.read_text() and socket_path.exists(), 20.0)
    return child


def test_router_restart_between_client_daemon_and_monitor_reconnects_both(
    tmp_path: Path, processes: Processes
) -> None:
    """Daemon, bridge and monitor are clients of one router; the router is SIGKILLed and
    restarted: the monitor gets statuses again and the patrol resumes, with neither the
    daemon nor the monitor restarted. Fails if a client session does not reconnect (the
    monitor would hear nothing after the restart)."""
    endpoint = unix_endpoint(tmp_path, "router")
    script = tmp_path / "router.py"
    script.write_text(ROUTER_SCRIPT)
    router_log = tmp_path / "router.log"
    router = _start_router(processes, script, endpoint, router_log)

    def client() -> ZenohBus:
        retry = {"period_init_ms": 100, "period_max_ms": 500, "period_increase_factor": 2}
        settings = ZenohSettings(
            mode="client", connect=(endpoint,), lease_ms=1000, options={"connect/retry": retry}
        )
        return ZenohBus.open(settings)

    map_path = write_room(tmp_path / "maps")
    config_path = _daemon_config(
        tmp_path,
        map_path,
        {"mode": "client", "connect": [endpoint], "listen": [], "lease_ms": 1000},
    )
    from fare_patrol.daemon.config import load_config

    config = load_config(config_path)
    config = config.model_copy(
        update={
            "zenoh": config.zenoh.model_copy(
                update={
                    "options": {
                        "connect/retry": {
                            "period_init_ms": 100,
                            "period_max_ms": 500,
                            "period_increase_factor": 2,
                        }
                    }
                }
            )
        }
    )
    service = PatrolService(config)
    sim_bus, monitor_bus = client(), client()
    bridge = _bridge(sim_bus, map_path)
    watch = Watch()
    watch.attach(monitor_bus)
    service.start()
    loop = threading.Thread(target=service.run, name="patrol-loop", daemon=True)
    loop.start()
    try:
        assert wait_until(lambda: watch.count("goal_reached") >= 2, 60.0)
        processes.kill(router)
        assert wait_until(lambda: service.patrol.state.value == "paused", 15.0)
        with watch.lock:
            watch.statuses.clear()
            reached = sum(1 for e in watch.events if e.kind == "goal_reached")
        _start_router(processes, script, endpoint, router_log)
        assert wait_until(lambda: watch.last() is not None, 20.0), "monitor heard nothing"
        assert wait_until(lambda: service.patrol.state.value == "patrolling", 20.0)
        assert wait_until(lambda: watch.count("goal_reached") >= reached + 2, 60.0)
        assert loop.is_alive()
    finally:
        service.request_stop()
        loop.join(timeout=5.0)
        service.stop()
        bridge.stop()
        sim_bus.close()
        monitor_bus.close()
