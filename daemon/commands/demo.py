"""``fare-patrol demo``: the daemon and the simulator over real Zenoh on this machine.

It runs ``daemon.commands.rig.DemoRig`` with ``--bridge fare`` (the simulator speaks the
fare protocol, the default) or ``--bridge nav2-ros2dds | nav2-rmw-zenoh`` (the daemon speaks
NavigateToPose to the fake Nav2, as a robot behind zenoh-bridge-ros2dds or on rmw_zenoh
would put it on the wire, at ROS sim time, with the ROS map as map source): the command
patrols ``--loops`` loops at
``--time-scale`` x real time on the bundled map (or ``--map``), prints a status line
(rewritten in place on a TTY, one line per loop otherwise), then a summary (loops, measured
vs planned loop time, revisit figures, alerts), and leaves ``DIR/*.mcap`` and
``DIR/trajectory.png`` (the driven trajectory over the plan). ``--zones ZONES.yaml`` patrols
a zoned plan (``docs/zones.md``; the ``fare`` simulator keeps off its keepout areas, the
fake Nav2 does not, as Nav2 itself plans its own paths) and the summary adds each zone's
measured idleness against its deadline. Exit 0 after the loops, 1 when
they did not complete within the wall-time limit, 2 on bad input.

SIGTERM and SIGINT stop it cleanly at any point (exit 0, the summary of what ran, a finished
MCAP file): the handlers only set a flag (the service's stop flag, which the start-up plan
in the replanner polls) and the wait loop polls it too.
"""

from __future__ import annotations

import argparse
import contextlib
import logging
import shutil
import signal
import sys
import threading
import time
from pathlib import Path
from types import FrameType
from typing import Any

from fare_patrol.daemon import resources
from fare_patrol.daemon.commands.daemon import check_zones
from fare_patrol.daemon.commands.rig import BRIDGES, DemoRig, nav2_overrides
from fare_patrol.daemon.config import ConfigError, DaemonConfig, load_config
from fare_patrol.daemon.protocol import RevisitReport
from fare_patrol.daemon.service.startup import ServiceError
from fare_patrol.planner.errors import PlanningError
from fare_patrol.planner.map_io import load_map

DEMO_TIME_SCALE = 40.0
"""``make demo``'s speed-up: two loops of the bundled map (~1250 s of sim time each) take
about 65 s of wall time, plus ~10 s of planning."""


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
        lines.extend(zone_lines(report))
    raised = [alert for alert in rig.observed.alerts if alert.active]
    lines.append(f"alerts raised: {len(raised)}")
    lines.extend(f"  {alert.kind}: {alert.message}" for alert in raised[:10])
    skipped = rig.observed.kinds("goal_skipped")
    lines.append(
        f"goals: {service.patrol.goals_sent} sent, {service.patrol.goals_reached} reached, "
        f"{len(skipped)} skipped"
    )
    bridge = service.bridge
    stats = getattr(bridge, "stats", None)
    if bridge is not None and bridge.kind == "nav2" and callable(stats):
        figures = stats()
        nav2 = service.config.bridge.nav2
        lines.append(
            f"nav2 ({nav2.flavour}, {nav2.distro}): {figures['sent']:.0f} goals sent, "
            f"{figures['accepted']:.0f} accepted, {figures['results']:.0f} results, "
            f"{figures['decoded']['feedback']} feedback messages decoded, max SendGoal "
            f"round trip {1e3 * figures['send_latency_max_s']:.1f} ms"
        )
    return lines


def zone_lines(report: RevisitReport) -> list[str]:
    """One summary line per zone of a zoned plan's revisit report."""
    out = []
    for zone in report.zones:
        deadline = "no deadline" if zone.deadline_s is None else f"deadline {zone.deadline_s:g} s"
        late = " OVERDUE" if zone.overdue else ""
        out.append(
            f"  zone {zone.name}: worst {zone.worst_idleness_s:.1f} s (planned "
            f"{zone.planned_worst_s:.1f} s, {deadline}), now {zone.idleness_s:.1f} s{late}"
        )
    return out


def write_trajectory_png(rig: DemoRig, path: Path) -> Path:
    """The plan (seen area, footprints, loop, start, key figures) with the driven trajectory
    over it, drawn by ``planner.render.render_patrol_plan`` like ``fare-patrol plan
    --report``, so the planned and the driven loop look the same."""
    import numpy as np

    from fare_patrol.planner.figures import write_png
    from fare_patrol.planner.render import render_patrol_plan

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
    parser.add_argument(
        "--zones",
        type=Path,
        default=None,
        help="zones YAML to plan and patrol with (docs/zones.md)",
    )
    parser.add_argument("--loops", type=int, default=2, help="loops to patrol (default 2)")
    parser.add_argument(
        "--time-scale", type=float, default=DEMO_TIME_SCALE, help="sim speed-up (default 40)"
    )
    parser.add_argument("--out", type=Path, default=Path("out/demo"), help="output directory")
    parser.add_argument(
        "--max-wall-s", type=float, default=600.0, help="give up after this many wall seconds"
    )
    parser.add_argument("--quiet", action="store_true", help="no status lines, only the summary")
    parser.add_argument(
        "--bridge",
        choices=BRIDGES,
        default="fare",
        help="the robot: the fare-protocol simulator (default) or the fake Nav2 of a deployment",
    )


def _config(args: argparse.Namespace, out: Path) -> DaemonConfig:
    loaded = load_config(args.config if args.config is not None else resources.default_config())
    base: dict[str, Any] = loaded.model_dump(
        exclude={"source", "state_dir", "logging", "zenoh", "map"}, mode="json"
    )
    map_path = Path(args.map) if args.map is not None else resources.bundled_map()
    if not map_path.is_file():
        raise ConfigError(str(map_path), "map", "not found")
    base.pop("robot_id", None)
    if args.zones is not None:
        base["zones"] = str(Path(args.zones).resolve())
    base.update({"logging": {"mcap_dir": str(out)}})
    if args.bridge != "fare":
        settings = {key: value for key, value in base.get("bridge", {}).items() if key != "nav2"}
        nav2 = nav2_overrides(args.bridge)["bridge"]
        base["bridge"] = {**settings, **nav2, "use_bridge_clock": True}
    return DemoRig.config_for(out, map_path.resolve(), {"robot_id": "demo", **base})


def run(args: argparse.Namespace) -> int:
    """The demo (see the module docstring); SIGTERM/SIGINT handlers only set a flag."""
    stop = threading.Event()
    rigs: list[DemoRig] = []

    def on_signal(signum: int, _frame: FrameType | None) -> None:
        stop.set()
        for rig in rigs:
            rig.service.request_stop()  # a flag: the start-up plan polls it

    previous = {sig: signal.signal(sig, on_signal) for sig in (signal.SIGTERM, signal.SIGINT)}
    try:
        return _demo(args, stop, rigs)
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)


def _demo(args: argparse.Namespace, stop: threading.Event, rigs: list[DemoRig]) -> int:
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
        check_zones(config)  # bad zones: likewise
    except (ConfigError, PlanningError, OSError) as error:
        print(f"fare-patrol demo: {error}", file=sys.stderr)
        return 2
    tty = sys.stdout.isatty() and not args.quiet
    rig = DemoRig(config, time_scale=args.time_scale)
    rigs.append(rig)
    if stop.is_set():
        rig.service.request_stop()
    started = time.monotonic()
    try:
        try:
            rig.start()
        except ServiceError as error:
            if not stop.is_set():
                print(f"fare-patrol demo: {error}", file=sys.stderr)
                return 2
        done = stop.is_set() or rig.wait(
            lambda: stop.is_set() or _progress(rig, args, tty, started), args.max_wall_s
        )
    finally:
        rig.close()
    if tty:
        print()
    _report(rig, out, args, started, stopped=stop.is_set())
    return 0 if done else 1


def _report(
    rig: DemoRig, out: Path, args: argparse.Namespace, started: float, *, stopped: bool
) -> None:
    """The summary, the trajectory PNG and the files written (also after a signal)."""
    if stopped:
        print("fare-patrol demo: stopped by a signal")
    png: Path | None = None
    if rig.service.active is not None:
        with contextlib.suppress(OSError):
            png = write_trajectory_png(rig, out / "trajectory.png")
        for line in summary_lines(rig):
            print(line)
    else:
        print("no plan yet: stopped during start-up planning")
    files = getattr(rig.service.recorder, "files", [])
    print(f"wall time: {time.monotonic() - started:.1f} s at {args.time_scale:g}x")
    print(f"mcap: {', '.join(str(f) for f in files) or '(none)'}")
    if png is not None:
        print(f"trajectory: {png}")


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
