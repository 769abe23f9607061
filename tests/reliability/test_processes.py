"""Process hygiene with real processes: signals, children, bounded stops, the memory budget.

* ``fare-patrol demo``, ``sim`` and ``daemon`` exit 0 on SIGTERM and on SIGINT, while
  planning and while running, with finished MCAP files (``daemon.recording.logread``);
* no child (the planner worker, multiprocessing's resource tracker) outlives a SIGKILLed
  daemon, planning or idle (checked with psutil over every descendant);
* a stop takes at most ``stop_timeout_s + 2 s`` on a 4000 x 4000 map, during the start-up
  plan and during a background replan (``slow``);
* a map that would not fit in the memory the daemon may use is refused before planning with
  one line; config errors (the ``zenoh`` section) exit 2 before anything is planned;
* the ``Replanner`` itself: ``plan_now(should_stop)`` kills its worker, ``close()`` kills a
  busy one, a dead worker is replaced, a replanner made in a short-lived thread keeps its
  worker (the death signal is tied to the replanner's own keeper thread).
"""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import psutil
import pytest
import yaml

from fare_patrol.daemon.bus.zenoh_config import socket_endpoint
from fare_patrol.daemon.recording.logread import read_all
from fare_patrol.daemon.service.memory_budget import planning_peak_bytes
from fare_patrol.daemon.service.replanner import PlanRequest, PlanResult, Replanner
from fare_patrol.planner.map_io import save_map
from fare_patrol.planner.sitegen import generate_site
from fare_patrol.planner.types import PlanOptions
from tests.helpers.maps import BUNDLED_MAP, ROOT, write_room
from tests.helpers.processes import Processes
from tests.helpers.systemd import NotifyServer
from tests.helpers.zenoh import wait_until

pytestmark = pytest.mark.integration

CLI = ["-m", "fare_patrol.daemon.cli"]
FAST = {"planner": {"time_budget_s": 0.3, "heading_step_deg": 30.0}, "sensor": {"range_m": 2.5}}
STOP_TIMEOUT_S = 4.0
STOP_MARGIN_S = 2.0
SIGNALS = [signal.SIGTERM, signal.SIGINT]


# --- helpers ----------------------------------------------------------------------------------
class Family:
    """Every descendant ever seen of the processes a test started; SIGKILLed at teardown so a
    failing test leaves no orphan behind either."""

    def __init__(self) -> None:
        self.seen: dict[int, psutil.Process] = {}

    def record(self, pid: int) -> list[psutil.Process]:
        try:
            children = psutil.Process(pid).children(recursive=True)
        except psutil.NoSuchProcess:
            return list(self.seen.values())
        for child in children:
            self.seen.setdefault(child.pid, child)
        return children

    def alive_after(self, timeout_s: float) -> list[str]:
        """Descendants still running after ``timeout_s`` (zombies count as gone)."""
        _gone, alive = psutil.wait_procs(list(self.seen.values()), timeout=timeout_s)
        names = []
        for process in alive:
            try:
                if process.status() != psutil.STATUS_ZOMBIE:
                    names.append(f"{process.pid} {' '.join(process.cmdline())[:100]}")
            except psutil.NoSuchProcess:
                continue
        return names

    def close(self) -> None:
        for process in self.seen.values():
            try:
                process.kill()
            except psutil.NoSuchProcess:
                pass


@pytest.fixture
def family() -> Iterator[Family]:
    group = Family()
    yield group
    group.close()


def planning_worker(family: Family, pid: int, cpu_s: float, timeout_s: float) -> psutil.Process:
    """The planner worker of process ``pid`` once it has used ``cpu_s`` of CPU (it is planning:
    its imports take about 1.5 s); fails the test after ``timeout_s``."""
    found: list[psutil.Process] = []

    def busy() -> bool:
        for child in family.record(pid):
            try:
                if "multiprocessing.spawn" in " ".join(child.cmdline()):
                    times = child.cpu_times()
                    if times.user + times.system >= cpu_s:
                        found[:] = [child]
                        return True
            except psutil.NoSuchProcess:
                continue
        return False

    assert wait_until(busy, timeout_s, interval_s=0.05), f"no busy planner worker of {pid}"
    return found[0]


def daemon_config(directory: Path, map_path: Path, **overrides: Any) -> Path:
    data: dict[str, Any] = {
        "robot_id": "hyg",
        "map": str(map_path),
        "state_dir": str(directory / "state"),
        "logging": {"mcap_dir": str(directory / "logs"), "flush_interval_s": 0.5},
        "zenoh": {"mode": "peer", "listen": [socket_endpoint(directory)], "lease_ms": 1000},
        "stop_timeout_s": STOP_TIMEOUT_S,
        "status_interval_s": 0.3,
        "map_watch_interval_s": 0.5,
        **overrides,
    }
    path = directory / "daemon.yaml"
    path.write_text(yaml.safe_dump(data))
    return path


def complete_logs(directory: Path) -> int:
    """The number of messages in ``directory``'s MCAP files; asserts every file was finished."""
    files = sorted(directory.glob("*.mcap"))
    assert files, f"no MCAP file in {directory}"
    records, result = read_all(files)
    assert not result.salvaged and result.lost_bytes == 0, [f.summary() for f in result.files]
    assert all(item.complete for item in result.files), [f.summary() for f in result.files]
    return len(records)


def stop_and_time(child: subprocess.Popen[bytes], signum: int, bound_s: float) -> float:
    started = time.monotonic()
    child.send_signal(signum)
    try:
        child.wait(timeout=bound_s + 30.0)
    except subprocess.TimeoutExpired:
        child.kill()
        child.wait(timeout=10.0)
    return time.monotonic() - started


@pytest.fixture(scope="module")
def big_map(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A valid 4000 x 4000 site (200 m x 200 m at 5 cm, ``planner.sitegen``)."""
    directory = tmp_path_factory.mktemp("big")
    return save_map(generate_site(200.0, 200.0, 0.05, seed=7), directory / "site4000.yaml")


# --- no orphans -------------------------------------------------------------------------------
@pytest.mark.parametrize("phase", ["planning", "patrolling"])
def test_a_sigkilled_daemon_leaves_no_child_behind(
    tmp_path: Path, processes: Processes, family: Family, phase: str
) -> None:
    """SIGKILL of the daemon while its worker plans the bundled map, or after start-up (the
    worker idle, as in test_crash_restart.py): the worker and the resource tracker are gone
    within seconds. Without the worker's death signal both lived on indefinitely (a worker
    at 1.7 GB was still planning 10 min after its daemon was killed)."""
    map_path = BUNDLED_MAP if phase == "planning" else write_room(tmp_path / "maps")
    config = daemon_config(tmp_path, map_path, **({} if phase == "planning" else FAST))
    notify = NotifyServer(tmp_path / "notify.sock")
    try:
        child = processes.start(
            [*CLI, "daemon", "--config", str(config)],
            log=tmp_path / "daemon.log",
            env={"NOTIFY_SOCKET": notify.address},
        )
        if phase == "planning":
            planning_worker(family, child.pid, cpu_s=2.5, timeout_s=60.0)
        else:
            assert wait_until(lambda: "READY=1" in notify.lines(), 60.0)
        assert len(family.record(child.pid)) >= 2  # the worker and the resource tracker
        processes.kill(child)
    finally:
        notify.close()
    assert family.alive_after(10.0) == []


# --- signals ----------------------------------------------------------------------------------
@pytest.mark.parametrize("signum", SIGNALS, ids=["SIGTERM", "SIGINT"])
def test_the_demo_stops_cleanly_on_signals(
    tmp_path: Path, processes: Processes, family: Family, signum: int
) -> None:
    """``fare-patrol demo`` mid-patrol: exit 0, a finished MCAP, its summary, no child left.
    Before: SIGTERM killed it (rc 143, MCAP without footer or index, worker and tracker
    orphaned) and SIGINT exited 1."""
    out = tmp_path / "demo"
    args = [*CLI, "demo", "--map", str(write_room(tmp_path / "maps")), "--out", str(out)]
    log = tmp_path / "demo.log"
    child = processes.start([*args, "--loops", "1000", "--quiet"], log=log)

    sizes: set[int] = set()

    def flushed_twice() -> bool:  # the first flush holds map and plan, later ones the patrol
        family.record(child.pid)
        sizes.update(path.stat().st_size for path in out.glob("*.mcap"))
        return len(sizes - {0}) >= 2

    assert wait_until(flushed_twice, 90.0, interval_s=0.05), log.read_text()[-2000:]
    stop_and_time(child, signum, 10.0)
    assert child.returncode == 0, log.read_text()[-2000:]
    text = log.read_text()
    assert "stopped by a signal" in text and "goals:" in text
    assert complete_logs(out) > 0
    assert family.alive_after(5.0) == []


def test_the_demo_stops_cleanly_during_start_up_planning(
    tmp_path: Path, processes: Processes, family: Family
) -> None:
    """SIGTERM while the demo plans the bundled map: exit 0 at once, worker gone."""
    log = tmp_path / "demo.log"
    child = processes.start([*CLI, "demo", "--out", str(tmp_path / "demo"), "--quiet"], log=log)
    planning_worker(family, child.pid, cpu_s=2.5, timeout_s=60.0)
    took_s = stop_and_time(child, signal.SIGTERM, 10.0)
    assert child.returncode == 0, log.read_text()[-2000:]
    assert "stopped during start-up planning" in log.read_text()
    assert took_s <= 10.0 + STOP_MARGIN_S
    assert family.alive_after(5.0) == []


@pytest.mark.parametrize("signum", SIGNALS, ids=["SIGTERM", "SIGINT"])
def test_the_simulator_stops_cleanly_on_signals(
    tmp_path: Path, processes: Processes, signum: int
) -> None:
    map_path = write_room(tmp_path / "maps")
    endpoint = socket_endpoint(tmp_path, "sim")
    log = tmp_path / "sim.log"
    args = [*CLI, "sim", "--map", str(map_path), "--listen", endpoint, "--time-scale", "10"]
    child = processes.start(args, log=log)
    assert wait_until(lambda: "ready" in log.read_text(), 60.0, interval_s=0.05)
    stop_and_time(child, signum, 5.0)
    assert child.returncode == 0, log.read_text()
    assert "stopped at sim t=" in log.read_text()


@pytest.mark.parametrize("signum", SIGNALS, ids=["SIGTERM", "SIGINT"])
def test_the_daemon_stops_cleanly_on_signals_during_start_up_planning(
    tmp_path: Path, processes: Processes, family: Family, signum: int
) -> None:
    """A signal while the start-up plan runs: exit 0 within ``stop_timeout_s`` + 2 s, nothing
    left. Before: the daemon planned to the end first (260 s for the 4000 x 4000 map here)."""
    config = daemon_config(tmp_path, BUNDLED_MAP)
    log = tmp_path / "daemon.log"
    child = processes.start([*CLI, "daemon", "--config", str(config)], log=log)
    planning_worker(family, child.pid, cpu_s=2.5, timeout_s=60.0)
    took_s = stop_and_time(child, signum, STOP_TIMEOUT_S)
    assert child.returncode == 0, log.read_text()[-2000:]
    assert "stopped during start-up" in log.read_text()
    assert took_s <= STOP_TIMEOUT_S + STOP_MARGIN_S
    assert family.alive_after(5.0) == []


def test_the_daemon_stops_cleanly_on_sigint_while_running(
    tmp_path: Path, processes: Processes, family: Family
) -> None:
    """SIGINT (Ctrl-C) after start-up: exit 0, finished MCAP (SIGTERM: test_daemon_lifecycle)."""
    config = daemon_config(tmp_path, write_room(tmp_path / "maps"), **FAST)
    log = tmp_path / "daemon.log"
    with NotifyServer(tmp_path / "notify.sock") as notify:
        env = {"NOTIFY_SOCKET": notify.address}
        child = processes.start([*CLI, "daemon", "--config", str(config)], log=log, env=env)
        assert wait_until(lambda: "READY=1" in notify.lines(), 60.0), log.read_text()
        family.record(child.pid)
        took_s = stop_and_time(child, signal.SIGINT, STOP_TIMEOUT_S)
    assert child.returncode == 0, log.read_text()[-2000:]
    assert took_s <= STOP_TIMEOUT_S + STOP_MARGIN_S
    assert complete_logs(tmp_path / "logs") > 0
    assert family.alive_after(5.0) == []


# --- bounded stop on a 4000 x 4000 map --------------------------------------------------------
@pytest.mark.slow
def test_stop_during_start_up_planning_of_a_4000_map_is_bounded(
    tmp_path: Path, processes: Processes, family: Family, big_map: Path
) -> None:
    """SIGTERM while the 4000 x 4000 map is planned at start-up: exit 0 within
    ``stop_timeout_s`` + 2 s (before: 260 s, the whole plan), no child left."""
    config = daemon_config(tmp_path, big_map)
    log = tmp_path / "daemon.log"
    child = processes.start([*CLI, "daemon", "--config", str(config)], log=log)
    planning_worker(family, child.pid, cpu_s=5.0, timeout_s=120.0)
    took_s = stop_and_time(child, signal.SIGTERM, STOP_TIMEOUT_S)
    assert child.returncode == 0, log.read_text()[-2000:]
    assert took_s <= STOP_TIMEOUT_S + STOP_MARGIN_S, took_s
    assert family.alive_after(5.0) == []


@pytest.mark.slow
def test_stop_during_a_background_replan_of_a_4000_map_is_bounded(
    tmp_path: Path, processes: Processes, family: Family, big_map: Path
) -> None:
    """The daemon patrols a small room; its map file is replaced by the 4000 x 4000 site (the
    map watch starts a background replan); SIGTERM while the worker plans it: exit 0 within
    ``stop_timeout_s`` + 2 s, a finished MCAP, no child left."""
    room = write_room(tmp_path / "maps")
    config = daemon_config(tmp_path, room, **FAST)
    log = tmp_path / "daemon.log"
    with NotifyServer(tmp_path / "notify.sock") as notify:
        env = {"NOTIFY_SOCKET": notify.address}
        child = processes.start([*CLI, "daemon", "--config", str(config)], log=log, env=env)
        assert wait_until(lambda: "READY=1" in notify.lines(), 60.0), log.read_text()
        worker = planning_worker(family, child.pid, cpu_s=0.0, timeout_s=10.0)
        idle_cpu_s = sum(worker.cpu_times()[:2])
        staged = tmp_path / "staged"  # the map changes on disk: image, then its YAML
        staged.mkdir()
        shutil.copy(big_map.with_suffix(".pgm"), staged / "room.pgm")
        text = big_map.read_text().replace(big_map.with_suffix(".pgm").name, "room.pgm")
        (staged / "room.yaml").write_text(text)
        os.replace(staged / "room.pgm", room.with_suffix(".pgm"))
        os.replace(staged / "room.yaml", room)
        planning_worker(family, child.pid, cpu_s=idle_cpu_s + 5.0, timeout_s=120.0)
        took_s = stop_and_time(child, signal.SIGTERM, STOP_TIMEOUT_S)
    assert child.returncode == 0, log.read_text()[-2000:]
    assert took_s <= STOP_TIMEOUT_S + STOP_MARGIN_S, took_s
    assert complete_logs(tmp_path / "logs") > 0
    assert family.alive_after(5.0) == []


# --- memory and config refusals ---------------------------------------------------------------
UNDER_LIMIT = (
    "import resource, sys\n"
    "limit = int(sys.argv.pop(1))\n"
    "resource.setrlimit(resource.RLIMIT_AS, (limit, limit))\n"
    "from fare_patrol.daemon.cli import main\n"
    "raise SystemExit(main(sys.argv[1:]))\n"
)
"""``python -c UNDER_LIMIT <bytes> daemon ...``: the CLI under an address-space limit (like
``ulimit -v`` or systemd's ``LimitAS=``), inherited by the planner worker."""


def test_a_map_that_would_not_fit_in_memory_is_refused_before_planning(
    tmp_path: Path, big_map: Path
) -> None:
    """The daemon under an address-space limit (``ulimit -v``, systemd's ``LimitAS=``) too
    small to plan the 4000 x 4000 map: one line naming the map, its size and the estimate,
    exit 1, nothing planned. Before: it planned until an allocation failed."""
    limit = 3 * 2**30
    assert planning_peak_bytes(4000 * 4000) > limit  # the estimate cannot fit under it
    config = daemon_config(tmp_path, big_map)
    args = ["daemon", "--config", str(config), "--log-level", "WARNING"]
    done = subprocess.run(
        [sys.executable, "-c", UNDER_LIMIT, str(limit), *args],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert done.returncode == 1, done.stderr
    lines = [line for line in done.stderr.splitlines() if line.startswith("fare-patrol daemon:")]
    assert len(lines) == 1, done.stderr
    line = lines[0]
    assert str(big_map) in line and "4000 x 4000 cells" in line, line
    assert "GiB to plan" in line and "RLIMIT_AS" in line, line
    assert not (tmp_path / "state" / "plan.json").exists()


def _daemon_to_the_end(config: Path) -> subprocess.CompletedProcess[str]:
    """``fare-patrol daemon --config CONFIG`` run until it exits by itself (at most 120 s)."""
    return subprocess.run(
        [sys.executable, *CLI, "daemon", "--config", str(config), "--log-level", "WARNING"],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=120,
    )


@pytest.mark.parametrize(
    ("zenoh", "expect"),
    [
        ({"options": {"transport/link/tx/lease": "soon"}}, "error parsing number"),
        ({"file": "bad.json5"}, "bad.json5: json5: line 1, column"),
        ({"listen": ["tcp/0.0.0.0:7447"]}, "is not loopback"),
        ({"options": {"scouting/gossip/enabled": True}}, "gossip links to"),
    ],
    ids=["bad-option", "bad-json5", "not-loopback", "gossip"],
)
def test_zenoh_config_errors_exit_2_before_planning(
    tmp_path: Path, zenoh: dict[str, Any], expect: str
) -> None:
    """One line, exit 2, no Rust source path, and nothing planned (no plan cache, no MCAP).
    Before: the bundled map was planned first (12-16 s), then exit 1 with Zenoh's raw text."""
    (tmp_path / "bad.json5").write_text("{mode: peer, transport: {link: {tx: {lease: 10x}}}}")
    section = {"mode": "peer", "listen": [socket_endpoint(tmp_path)], **zenoh}
    if "file" in zenoh:
        section = {"file": zenoh["file"]}
    config = daemon_config(tmp_path, BUNDLED_MAP, zenoh=section)
    done = _daemon_to_the_end(config)
    assert done.returncode == 2, done.stderr
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1, done.stderr
    assert lines[0].startswith(f"fare-patrol daemon: {config}: zenoh: ") and expect in lines[0]
    assert ".rs:" not in lines[0] and "Json5Err" not in lines[0]
    assert not (tmp_path / "state" / "plan.json").exists()
    assert not list(tmp_path.glob("logs/*.mcap"))


def test_a_listen_port_in_use_is_one_line_before_any_planning(tmp_path: Path) -> None:
    """The bus opens before the start-up plan: a port another process holds is found at
    once (exit 1, one line naming the endpoint), nothing is planned or recorded. Before: the
    bundled map was planned first (7-16 s here, minutes on a large site), then the daemon
    failed on the bind."""
    import socket

    holder = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    holder.bind(("127.0.0.1", 0))
    holder.listen(1)
    try:
        endpoint = f"tcp/127.0.0.1:{holder.getsockname()[1]}"
        config = daemon_config(tmp_path, BUNDLED_MAP, zenoh={"mode": "peer", "listen": [endpoint]})
        done = _daemon_to_the_end(config)
    finally:
        holder.close()
    assert done.returncode == 1, done.stderr
    lines = [line for line in done.stderr.splitlines() if line.startswith("fare-patrol daemon:")]
    assert len(lines) == 1 and ": zenoh: " in lines[0], done.stderr
    assert ".rs:" not in lines[0]
    assert not (tmp_path / "state" / "plan.json").exists()
    assert not list(tmp_path.glob("logs/*.mcap"))


def test_the_systemd_unit_takes_the_whole_cgroup_at_the_stop_timeout() -> None:
    """SIGTERM to the daemon alone, then SIGKILL to every process left in the unit's cgroup
    (``KillMode=mixed``; ``process`` would leave the worker running), after a timeout the
    daemon's own bounded stop fits in (docs/systemd.md, *Stopping*)."""
    settings: dict[str, str] = {}
    for line in (ROOT / "systemd" / "fare-patrol.service").read_text().splitlines():
        key, sep, value = line.partition("=")
        if sep and not line.lstrip().startswith("#"):
            settings[key.strip()] = value.strip()
    assert settings["KillMode"] == "mixed" and settings["KillSignal"] == "SIGTERM"
    assert settings.get("SendSIGKILL", "yes") == "yes"
    assert settings.get("FinalKillSignal", "SIGKILL") == "SIGKILL"
    assert float(settings["TimeoutStopSec"]) >= 10.0 + STOP_MARGIN_S  # stop_timeout_s default


# --- the Replanner's worker -------------------------------------------------------------------
QUICK = PlanOptions(time_budget_s=0.2, heading_step_deg=30.0)


def _alive(pid: int) -> bool:
    try:
        return psutil.Process(pid).status() != psutil.STATUS_ZOMBIE
    except psutil.NoSuchProcess:
        return False


def test_plan_now_stops_when_asked_and_the_next_job_gets_a_fresh_worker(tmp_path: Path) -> None:
    """``plan_now(should_stop=...)`` on the bundled map (9 s of planning): the worker is killed
    as soon as the flag is up, the result says ``stopped``; the next job still plans."""
    replanner = Replanner()
    try:
        (first_pid,) = replanner.worker_pids
        worker = psutil.Process(first_pid)
        request = PlanRequest(1, PlanOptions(), "startup", map_path=str(BUNDLED_MAP))
        asked: list[float] = []

        def should_stop() -> bool:  # up once the worker has been planning for a while
            if not asked and sum(worker.cpu_times()[:2]) >= 2.5:
                asked.append(time.monotonic())
            return bool(asked)

        result = replanner.plan_now(request, should_stop=should_stop)
        assert result.stopped and not result.ok and "stopped" in result.error
        assert time.monotonic() - asked[0] <= STOP_MARGIN_S
        assert wait_until(lambda: not _alive(first_pid), 5.0)
        room = write_room(tmp_path / "maps")
        again = replanner.plan_now(PlanRequest(2, QUICK, "test", map_path=str(room)), 120.0)
        assert again.ok, again.error
        assert replanner.worker_pids and replanner.worker_pids != [first_pid]
    finally:
        replanner.close()


def test_close_kills_a_busy_worker_and_reports_nothing() -> None:
    results: list[PlanResult] = []
    replanner = Replanner(results.append)
    (pid,) = replanner.worker_pids
    replanner.submit(PlanRequest(1, PlanOptions(), "test", map_path=str(BUNDLED_MAP)))
    assert wait_until(lambda: sum(psutil.Process(pid).cpu_times()[:2]) >= 2.5, 60.0)
    started = time.monotonic()
    replanner.close()
    assert time.monotonic() - started <= STOP_MARGIN_S
    assert wait_until(lambda: not _alive(pid), 5.0)
    assert results == [] and replanner.worker_pids == []


def test_a_worker_that_died_is_replaced_for_the_next_job(tmp_path: Path) -> None:
    """The worker SIGKILLed mid-job (as by the OOM killer): that job reports the failure, the
    next one plans in a fresh worker."""
    results: list[PlanResult] = []
    replanner = Replanner(results.append)
    try:
        (pid,) = replanner.worker_pids
        replanner.submit(PlanRequest(1, PlanOptions(), "test", map_path=str(BUNDLED_MAP)))
        assert wait_until(lambda: sum(psutil.Process(pid).cpu_times()[:2]) >= 2.5, 60.0)
        os.kill(pid, signal.SIGKILL)
        assert wait_until(lambda: len(results) == 1, 30.0)
        assert "planner process failed" in results[0].error
        room = write_room(tmp_path / "maps")
        replanner.submit(PlanRequest(2, QUICK, "test", map_path=str(room)))
        assert wait_until(lambda: len(results) == 2, 120.0)
        assert results[1].ok, results[1].error
        assert replanner.workers_replaced == 1
    finally:
        replanner.close()


def test_a_replanner_made_in_a_short_lived_thread_keeps_its_worker(tmp_path: Path) -> None:
    """The worker's death signal follows the thread that forked it: the replanner forks from a
    keeper thread of its own, so the thread that built it may end (before: a worker spawned
    by an ended thread would be killed with it)."""
    made: list[Replanner] = []
    builder = threading.Thread(target=lambda: made.append(Replanner()))
    builder.start()
    builder.join(timeout=60.0)
    (replanner,) = made
    try:
        (pid,) = replanner.worker_pids
        room = write_room(tmp_path / "maps")
        result = replanner.plan_now(PlanRequest(1, QUICK, "test", map_path=str(room)), 120.0)
        assert result.ok, result.error
        assert replanner.worker_pids == [pid] and _alive(pid)
    finally:
        replanner.close()
