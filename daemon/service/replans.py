"""Where new plans come from: the map the daemon patrols and every way it may change.

``Replans`` owns the patrolled map's path and its ``MapWatcher``, the ``Replanner`` (plans in
a worker process) and the intake of new maps: the watched file changing (``map_changed``),
an operator's upload (``accept_upload``), a map from the robot's navigation
(``map_received``, saved as map_server files in the state dir) and an operator's ``replan``.

A finished job is prepared on the replanner's result thread, off the patrol loop: its
``ActivePlan`` is built and checked against the robot's current position and the old plan
(``map_check.refusal``: robot not on the new free space, or most of the old coverage gone),
then queued as ``PlanFinished``. The loop thread calls ``finished``: a failed job raises
``replan_failed``, a refused map ``map_rejected`` (the old plan stays), a good one clears both
and is returned for the state machine (``NewPlan``).
"""

from __future__ import annotations

import logging
import threading
from collections.abc import Callable
from pathlib import Path

import numpy as np

from fare_patrol.daemon.config import DaemonConfig
from fare_patrol.daemon.protocol import Decoder, MapUpload
from fare_patrol.daemon.service import map_check, uploads
from fare_patrol.daemon.service.effects import Alerts, Events
from fare_patrol.daemon.service.inbox import Inbox, MapChanged, PlanFinished
from fare_patrol.daemon.service.map_watch import MapWatcher
from fare_patrol.daemon.service.plan_book import ActivePlan, PlanBook
from fare_patrol.daemon.service.replanner import PlanResult, Replanner
from fare_patrol.planner.errors import PlanningError
from fare_patrol.planner.grid import OccupancyGrid
from fare_patrol.planner.map_io import save_map

log = logging.getLogger("fare-patrol")


class Replans:
    """The patrolled map and the new plans (see the module docstring)."""

    def __init__(
        self,
        config: DaemonConfig,
        plans: PlanBook,
        state_dir: Path,
        alerts: Alerts,
        events: Events,
        inbox: Inbox,
        robot_xy: Callable[[], tuple[float, float] | None],
    ) -> None:
        self.config = config
        self.plans = plans
        self.state_dir = state_dir
        self.alerts = alerts
        self.events = events
        self.inbox = inbox
        self.robot_xy = robot_xy
        self.map_path = Path(config.map)
        self.watcher: MapWatcher | None = None
        self.replanner: Replanner | None = None
        self.map_decoder = Decoder(
            MapUpload, max_bytes=config.remote_commands.max_map_bytes * 4 // 3 + 65536
        )
        self.failed = 0

    def start(self, stop: threading.Event | None = None) -> Replanner:
        """The replanner (a worker process kept warm between jobs); ``stop`` set means the
        daemon is stopping: a plan that runs then is abandoned."""
        self.replanner = Replanner(self._prepare, stop)
        return self.replanner

    def watch(self, active: ActivePlan) -> None:
        """Patrol ``active``'s map from now on (watching its file for changes)."""
        self.map_path = Path(active.map_path)
        self.watcher = MapWatcher(self.map_path, active.content_digest)

    def close(self) -> None:
        if self.replanner is not None:
            self.replanner.close(wait=False)

    # --- intake -----------------------------------------------------------------------------
    def submit(self, reason: str) -> None:
        """Plan the patrolled map again in the background."""
        assert self.replanner is not None
        self.replanner.submit(self.plans.request(reason, map_path=str(self.map_path)))

    def check_map_file(self) -> None:
        """Job thread: queue ``MapChanged`` when the watched file's content changed."""
        watcher = self.watcher
        if watcher is not None and watcher.check():
            self.inbox.put(MapChanged(str(watcher.path)))

    def map_changed(self, path: str) -> None:
        self.events.emit("map_changed", f"map file {path} changed; replanning")
        self.submit("map_changed")

    def map_received(self, grid: OccupancyGrid, label: str) -> None:
        """A map from the robot's navigation: saved as map_server files in the state dir (a
        restart without the navigation stack still has it) and planned like a changed file;
        the same map again, or the map the active plan was made from, is not replanned."""
        try:
            saved = save_map(grid, uploads.upload_path(self.state_dir, label))
        except (OSError, ValueError, PlanningError) as error:
            self.alerts.raise_alert("state_problem", "state_problem", f"map {label}: {error}")
            return
        if self.watcher is not None and saved == self.map_path and not self.watcher.check():
            return
        active = self.plans.active
        if active is not None and same_cells(active.grid, grid):
            return  # e.g. the robot publishing the map the daemon was configured with
        self.map_path = saved
        self.watcher = MapWatcher(saved)
        self.events.emit("map_received", f"map {label} ({grid.cols} x {grid.rows}) received")
        self.submit("map_received")

    def accept_upload(self, payload: bytes) -> tuple[bool, str]:
        """An operator's map upload: checked, then planned (``ok``, the reply's text)."""
        limit = self.config.remote_commands.max_map_bytes
        checked = uploads.check_upload(
            self.map_decoder, payload, max_bytes=limit, state_dir=self.state_dir
        )
        if not isinstance(checked, uploads.AcceptedUpload):
            return False, checked
        assert self.replanner is not None
        self.replanner.submit(self.plans.upload_request(checked))
        size = len(checked.image)
        self.events.emit("map_uploaded", f"map {checked.name} ({size} bytes) accepted for planning")
        return True, "accepted; planning"

    # --- results ----------------------------------------------------------------------------
    def _prepare(self, result: PlanResult) -> None:
        """The replanner's result thread: build and check the plan, then queue it."""
        if not result.ok:
            self.inbox.put(PlanFinished(result))
            return
        try:
            active = self.plans.from_result(result, str(self.map_path))
            upload = result.request.reason == "upload"
            refusal = map_check.refusal(
                active, self.plans.active, self.robot_xy(), check_coverage=not upload
            )
        except Exception as error:
            log.exception("preparing plan %s failed", result.plan_id)
            refusal = f"the new plan could not be checked: {error}"
            active = None
        self.inbox.put(PlanFinished(result, active, refusal))

    def finished(self, item: PlanFinished) -> ActivePlan | None:
        """Loop thread: the prepared plan to hand to the state machine, or ``None``."""
        result, reason = item.result, item.result.request.reason
        if not result.ok or item.active is None:
            self.failed += 1
            message = f"replan ({reason}) failed, keeping the old plan: {result.error}"
            self.alerts.raise_alert("replan_failed", "replan_failed", message)
            self.events.emit("replan_failed", message)
            return None
        active = item.active
        if item.refusal is not None:
            message = f"new map rejected ({reason}), keeping the old plan: {item.refusal}"
            self.alerts.raise_alert("map_rejected", "map_rejected", message)
            self.events.emit("map_rejected", message, {"plan_id": active.plan_id})
            return None
        if result.request.save_to is not None and result.map_path:
            # an accepted upload becomes the map the daemon watches from now on
            self.map_path = Path(result.map_path)
            self.watcher = MapWatcher(self.map_path)
        self.alerts.clear("replan_failed", "replan_failed", f"new plan {active.plan_id}")
        self.alerts.clear("map_rejected", "map_rejected", f"new plan {active.plan_id}")
        self.plans.hold(active)
        data = {"plan_id": active.plan_id, "map_sha256": active.map_sha256, "reason": reason}
        text = f"plan {active.plan_id} ({reason}) in {result.compute_s:.1f} s"
        self.events.emit("plan_ready", text, data)
        return active


def same_cells(first: OccupancyGrid, second: OccupancyGrid, tolerance: float = 1e-6) -> bool:
    """Whether two grids hold the same cells at the same place (resolution and origin equal
    within ``tolerance``: a ROS map carries them as float32)."""
    a, b = first.origin, second.origin
    return (
        first.occupancy.shape == second.occupancy.shape
        and abs(first.resolution_m - second.resolution_m) <= tolerance
        and max(abs(a.x_m - b.x_m), abs(a.y_m - b.y_m), abs(a.yaw_rad - b.yaw_rad)) <= tolerance
        and bool(np.array_equal(first.occupancy, second.occupancy))
    )
