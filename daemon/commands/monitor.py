"""``fare-patrol monitor``: the live terminal view of every robot's patrol (``daemon.monitor``),
or with ``--foxglove [HOST:PORT]`` the live view for Foxglove-compatible viewers
(``daemon.recording.live``: a Foxglove WebSocket server, 127.0.0.1:8765 by default).

``--once`` prints one plain snapshot and exits; otherwise a ``rich`` live table (a plain
snapshot per change when stdout is not a terminal) until ``--timeout-s`` or Ctrl-C.
``--foxglove`` prints ``foxglove: ws://HOST:PORT`` once serving and runs until SIGTERM or
SIGINT (exit 0) or ``--timeout-s``.
"""

from __future__ import annotations

import argparse
import signal
import sys
import threading
import time
from pathlib import Path
from typing import Any, Literal

from fare_patrol.daemon.monitor import MonitorState, attach, render_rich, render_text
from fare_patrol.daemon.protocol import Keys


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--robot-id", default="*", help="robot to watch, or '*' for every robot")
    parser.add_argument("--zenoh-config", default=None, help="Zenoh json5 config file")
    parser.add_argument(
        "--connect",
        action="append",
        default=None,
        metavar="ENDPOINT",
        help="endpoint of the daemon (e.g. tcp/127.0.0.1:7447 or unixsock-stream/PATH); repeatable",
    )
    parser.add_argument("--once", action="store_true", help="print one snapshot and exit")
    parser.add_argument(
        "--foxglove",
        nargs="?",
        const="127.0.0.1:8765",
        default=None,
        metavar="HOST:PORT",
        help="serve a live view over the Foxglove WebSocket protocol instead of the table "
        "(default 127.0.0.1:8765; port 0 picks a free one)",
    )
    parser.add_argument(
        "--map", type=Path, default=None, help="--foxglove: also serve this map YAML as /map"
    )
    parser.add_argument(
        "--timeout-s",
        type=float,
        default=None,
        help="--once: how long to wait for data (default 2 s); live: stop after this long",
    )


def _open_bus(args: argparse.Namespace) -> Any:
    """The Zenoh session: with ``--connect`` a peer of those endpoints (the table) or, for
    ``--foxglove``, a *client* of them: a daemon that is a peer forwards to its clients what
    other peers (the motion bridge's poses) publish, but not to other peers."""
    from fare_patrol.daemon.bus.zenoh import ZenohBus
    from fare_patrol.daemon.bus.zenoh_config import ZenohSettings

    if args.connect:
        base = ZenohSettings(file=args.zenoh_config) if args.zenoh_config else ZenohSettings()
        mode: Literal["client", "peer"] = "client" if args.foxglove is not None else "peer"
        settings = base.with_overrides(mode=mode, listen=(), connect=tuple(args.connect))
        return ZenohBus.open(settings)
    return ZenohBus.open(args.zenoh_config)


def _wait_once(state: MonitorState, robot_id: str, timeout_s: float) -> None:
    """Bounded wait until every known robot has a status (or the deadline)."""
    deadline = time.monotonic() + timeout_s
    settle = time.monotonic() + min(0.3, timeout_s)  # let liveliness history arrive
    while time.monotonic() < deadline:
        views = state.views()
        complete = views and all(v.status is not None or v.lost for v in views)
        if complete and time.monotonic() >= settle:
            break
        state.changed.wait(0.05)
        state.changed.clear()
    if robot_id != "*":
        state.mark_absent(robot_id)


def run(args: argparse.Namespace) -> int:
    from fare_patrol.daemon.bus.zenoh_config import ZenohConfigError

    try:
        Keys(args.robot_id)
    except ValueError as error:
        print(f"fare-patrol monitor: --robot-id: {error}", file=sys.stderr)
        return 2
    try:
        bus = _open_bus(args)
    except ZenohConfigError as error:
        print(f"fare-patrol monitor: {error}", file=sys.stderr)
        return 2
    except Exception as error:  # noqa: BLE001 - zenoh.ZError and friends: one line, no traceback
        print(
            f"fare-patrol monitor: cannot open Zenoh: {' '.join(str(error).split())}",
            file=sys.stderr,
        )
        return 1
    if args.foxglove is not None:
        try:
            return _serve_foxglove(bus, args)
        finally:
            bus.close()
    state = MonitorState()
    try:
        attach(bus, state, args.robot_id)
        if args.once:
            _wait_once(state, args.robot_id, 2.0 if args.timeout_s is None else args.timeout_s)
            sys.stdout.write(render_text(state))
            sys.stdout.flush()
            return 0
        return _live(state, args)
    finally:
        bus.close()


def _live(state: MonitorState, args: argparse.Namespace) -> int:
    from rich.console import Console
    from rich.live import Live

    console = Console()
    if not console.is_terminal:
        # not a TTY: print a plain snapshot whenever something changes, no ANSI
        deadline = None if args.timeout_s is None else time.monotonic() + args.timeout_s
        while deadline is None or time.monotonic() < deadline:
            if state.changed.wait(1.0):
                state.changed.clear()
                sys.stdout.write(render_text(state) + "\n")
                sys.stdout.flush()
        return 0
    deadline = None if args.timeout_s is None else time.monotonic() + args.timeout_s
    with Live(render_rich(state), console=console, refresh_per_second=4) as live:
        while deadline is None or time.monotonic() < deadline:
            state.changed.wait(0.25)
            state.changed.clear()
            live.update(render_rich(state))
    return 0


def _serve_foxglove(bus: Any, args: argparse.Namespace) -> int:
    """The live view until SIGTERM/SIGINT (or ``--timeout-s``); 0 on a clean stop."""
    from fare_patrol.daemon.recording import live
    from fare_patrol.planner.errors import PlanningError
    from fare_patrol.planner.map_io import load_map

    try:
        host, port = live.parse_address(args.foxglove)
        grid = load_map(args.map) if args.map is not None else None
    except (ValueError, PlanningError, OSError) as error:
        print(f"fare-patrol monitor: {error}", file=sys.stderr)
        return 2
    stop = threading.Event()
    previous = {
        sig: signal.signal(sig, lambda *_: stop.set()) for sig in (signal.SIGTERM, signal.SIGINT)
    }
    views: list[live.LiveView] = []

    def relatch(topic: str) -> None:
        for view in views:
            view.relatch(topic)

    try:
        try:
            server = live.FoxgloveServer(host, port, on_subscribe=relatch)
        except ImportError:
            print(
                "fare-patrol monitor: --foxglove needs foxglove-sdk "
                "(pip install 'fare-patrol[live]')",
                file=sys.stderr,
            )
            return 2
        except Exception as error:  # noqa: BLE001 - port taken, bad host: one line
            print(f"fare-patrol monitor: --foxglove {args.foxglove}: {error}", file=sys.stderr)
            return 1
        try:
            view = live.LiveView(server, args.robot_id, grid=grid)
            views.append(view)
            print(f"foxglove: ws://{server.host}:{server.port}", flush=True)
            live.attach(bus, view, args.robot_id)
            deadline = None if args.timeout_s is None else time.monotonic() + args.timeout_s
            while not stop.wait(0.2):  # short waits: signal handlers run in between
                if deadline is not None and time.monotonic() >= deadline:
                    break
        finally:
            server.close()
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)
    return 0
