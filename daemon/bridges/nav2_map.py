"""The ROS map as a map source: ``nav_msgs/OccupancyGrid`` on ``map_topic`` -> the daemon's map.

``MapIntake`` subscribes the map topic with history (it is transient local: map_server and
SLAM publish it latched, so a late joiner gets the current map) and hands each payload to a
thread of its own through a one-slot mailbox (the newest map wins; the bus callback only
stores bytes). That thread decodes it (``CdrDecoder``, payloads beyond the cell limit refused
unread), checks it (at most ``max_cells`` cells, in the configured frame), converts it to the
planner's grid (``protocol.ros2.maps.to_planner_grid``) and calls ``on_map(grid, label)``
— unless it holds the same cells as the last map handed over (map_server republishing,
a SLAM update that changed nothing). A refused map is ``on_refused(problem)`` (one line; the
decoder counts it) and never reaches the daemon, which keeps its plan.

``wait_for_map`` is the same intake at start-up, for a daemon with no map file yet: it waits
(bounded) for the first good map on the topic.

Decoding a 4000 x 4000 grid takes a few ms, converting it tens of ms (benchmarks/): neither
runs on a bus thread.
"""

from __future__ import annotations

import hashlib
import threading
import time
from collections.abc import Callable

from fare_patrol.daemon.bridges.nav2_records import Nav2MapInfo
from fare_patrol.daemon.bus.base import Bus, Sample, Subscription
from fare_patrol.daemon.protocol import Rejections
from fare_patrol.daemon.protocol.ros2 import CdrDecoder, GridMessage, codec
from fare_patrol.daemon.protocol.ros2.definitions import Distro
from fare_patrol.daemon.protocol.ros2.maps import to_planner_grid
from fare_patrol.planner.grid import OccupancyGrid

HEADER_BYTES = 4096
"""Room for everything of an OccupancyGrid but its cells (header, metadata, lengths)."""

MapHandler = Callable[[OccupancyGrid, GridMessage], None]


def map_label(ros_name: str) -> str:
    """The file-name-safe label of a map topic: ``/bot1/map`` -> ``ros_bot1_map``."""
    return "ros_" + "_".join(part for part in ros_name.split("/") if part)


class MapCheck:
    """Decoding and checking of map payloads (shared by the intake and ``wait_for_map``)."""

    def __init__(self, distro: Distro, frame_id: str, max_cells: int, label: str) -> None:
        self.frame_id = frame_id.lstrip("/")
        self.max_cells = max_cells
        self.label = label
        self.decoder = CdrDecoder(
            "OccupancyGrid", lambda p: codec.decode_grid(distro, p), max_cells + HEADER_BYTES
        )
        self.refused = Rejections("ros map")
        """Maps that decoded but are not usable (empty, too many cells, another frame)."""

    def grid_of(self, payload: bytes) -> tuple[OccupancyGrid, GridMessage] | str:
        """The planner grid of a payload, or the problem (one line, counted)."""
        message = self.decoder.decode(payload)
        if message is None:
            detail = self.decoder.last_error
            if "oversized" in detail:
                detail += f" (bridge.nav2.max_map_cells is {self.max_cells})"
            return f"map {self.label} refused: {detail}"
        cells = message.width * message.height
        problem = ""
        if cells == 0:
            problem = "the grid has no cells"
        elif cells > self.max_cells:
            problem = f"{message.width} x {message.height} cells > max_map_cells {self.max_cells}"
        elif message.frame_id.lstrip("/") != self.frame_id:
            problem = f"frame {message.frame_id!r} is not the goal frame {self.frame_id!r}"
        if problem:
            self.refused.reject("invalid", problem)
            return f"map {self.label} refused: {problem}"
        return to_planner_grid(message, source=f"ros:{self.label}"), message


def _digest(message: GridMessage) -> str:
    origin = message.origin
    head = f"{message.width}x{message.height}@{message.resolution_m:.9g}:{origin.values()}"
    return hashlib.sha256(head.encode() + message.data.tobytes()).hexdigest()


class MapIntake:
    """The map topic's subscription and the thread that turns maps into planner grids."""

    def __init__(
        self,
        bus: Bus,
        key: str,
        check: MapCheck,
        on_map: MapHandler,
        on_refused: Callable[[str, GridMessage | None], None],
    ) -> None:
        self.key = key
        self.check = check
        self._on_map = on_map
        self._on_refused = on_refused
        self._bus = bus
        self._slot: bytes | None = None
        self._lock = threading.Lock()
        self._wake = threading.Event()
        self._closed = False
        self._last_digest = ""
        self._handle: Subscription | None = None
        self._thread = threading.Thread(target=self._run, name="nav2-map", daemon=True)
        self.received = 0
        self.delivered = 0

    def open(self) -> None:
        self._thread.start()
        self._handle = self._bus.subscribe_samples(self.key, self._on_sample, history=1)

    def _on_sample(self, sample: Sample) -> None:
        with self._lock:
            self._slot = sample.payload
            self.received += 1
        self._wake.set()

    def _run(self) -> None:
        while True:
            self._wake.wait()
            self._wake.clear()
            with self._lock:
                payload, self._slot = self._slot, None
            if self._closed:
                return
            if payload is not None:
                self._take(payload)

    def _take(self, payload: bytes) -> None:
        checked = self.check.grid_of(payload)
        if isinstance(checked, str):
            self._on_refused(checked, None)
            return
        grid, message = checked
        digest = _digest(message)
        if digest == self._last_digest:
            return
        self._last_digest = digest
        self.delivered += 1
        self._on_map(grid, message)

    def close(self) -> None:
        self._closed = True
        self._wake.set()
        if self._handle is not None:
            try:
                self._handle.undeclare()
            except Exception:  # noqa: BLE001 - the session may already be closed
                pass
            self._handle = None


def map_info(message: GridMessage | None, problem: str, stamp_s: float) -> Nav2MapInfo:
    """The record of a received map (``message`` is ``None`` when it did not decode)."""
    if message is None:
        return Nav2MapInfo(
            stamp_s=stamp_s, width=0, height=0, resolution_m=0.0, origin_x_m=0.0,
            origin_y_m=0.0, origin_yaw_rad=0.0, frame_id="", accepted=False,
            problem=problem[:512],
        )  # fmt: skip
    origin = message.origin
    return Nav2MapInfo(
        stamp_s=stamp_s, width=message.width, height=message.height,
        resolution_m=message.resolution_m, origin_x_m=origin.x_m, origin_y_m=origin.y_m,
        origin_yaw_rad=origin.yaw_rad, frame_id=message.frame_id, accepted=not problem,
        problem=problem[:512],
    )  # fmt: skip


class MapWaitError(Exception):
    """No good map arrived in time (one-line message)."""


def wait_for_map(bus: Bus, key: str, check: MapCheck, timeout_s: float) -> OccupancyGrid:
    """The first good map on ``key`` within ``timeout_s`` of wall time (``MapWaitError``)."""
    got: list[OccupancyGrid] = []
    problems: list[str] = []
    done = threading.Event()

    def on_map(grid: OccupancyGrid, _message: GridMessage) -> None:
        got.append(grid)
        done.set()

    intake = MapIntake(bus, key, check, on_map, lambda problem, _m: problems.append(problem))
    intake.open()
    try:
        deadline = time.monotonic() + timeout_s
        while not done.wait(0.05) and time.monotonic() < deadline:
            pass
    finally:
        intake.close()
    if got:
        return got[0]
    latest = f"; the last one: {problems[-1]}" if problems else ""
    raise MapWaitError(f"no good map on {key} within {timeout_s:g} s{latest}")
