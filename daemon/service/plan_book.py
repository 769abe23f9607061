"""The plans the service knows: the one being patrolled and those waiting to be swapped in.

A finished replan becomes an ``ActivePlan`` (``from_result``) and waits in ``pending`` until
the state machine says to activate it (``ActivatePlan``, at a goal boundary); activating one
plan drops older pending ones. ``requests`` numbers the ``PlanRequest``s sent to the
replanner.
"""

from __future__ import annotations

import logging
import threading
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from fare_patrol.daemon import patrol as pm
from fare_patrol.daemon.service.replanner import PlanRequest, PlanResult
from fare_patrol.daemon.service.uploads import AcceptedUpload
from fare_patrol.planner.grid import OccupancyGrid
from fare_patrol.planner.nearest import GeodesicNearest
from fare_patrol.planner.types import PatrolPlan, PlanOptions

log = logging.getLogger("fare-patrol")


class WarmNearest:
    """``GeodesicNearest`` whose free-space graph is built on a background thread.

    The graph of a big map takes long to build (tens of seconds at 16 M cells): until it is
    ready the state machine's nearest-waypoint question gets ``None`` and uses straight-line
    distance, so resuming or swapping plans never stalls the patrol loop. Other callers
    (``reachable``, ``on_free_space``: the map check on the replanner's result thread) wait
    for it. One lock serialises every use of the underlying, not thread-safe, object.
    """

    def __init__(self, nearest: GeodesicNearest) -> None:
        self._nearest = nearest
        self._lock = threading.Lock()
        self._ready = threading.Event()
        threading.Thread(target=self._build, name="nearest-graph", daemon=True).start()

    def _build(self) -> None:
        try:
            with self._lock:
                self._nearest.reachable()
        except Exception:
            log.exception("building the nearest-waypoint graph failed")
        finally:
            self._ready.set()

    @property
    def ready(self) -> bool:
        return self._ready.is_set()

    def __call__(self, x_m: float, y_m: float) -> int | None:
        if not self._ready.is_set():
            return None
        with self._lock:
            return self._nearest(x_m, y_m)

    def reachable(self) -> NDArray[np.bool_]:
        with self._lock:
            return self._nearest.reachable()

    def on_free_space(self, x_m: float, y_m: float) -> bool:
        with self._lock:
            return self._nearest.on_free_space(x_m, y_m)


@dataclass(frozen=True, slots=True, eq=False)
class ActivePlan:
    """A plan with what is needed to publish, record and persist it."""

    plan_id: str
    plan: PatrolPlan
    grid: OccupancyGrid
    map_sha256: str
    content_digest: str
    map_path: str
    nearest: WarmNearest | None = None
    zones_digest: str = ""
    """``map_watch.zones_digest`` of the zones file it was planned with ('' without zones)."""

    @property
    def ref(self) -> pm.PlanRef:
        """What the state machine needs of it (with the geodesic nearest-waypoint rule)."""
        return pm.PlanRef.from_plan(self.plan, self.plan_id, self.nearest)


class PlanBook:
    """``active`` (patrolled now) and ``pending`` plans; numbered ``PlanRequest``s (every one
    with the zones file ``zones_path``, if any)."""

    def __init__(
        self, options: PlanOptions, planner: str | None = None, zones_path: str | None = None
    ) -> None:
        self.options = options
        self.planner = planner
        self.zones_path = zones_path
        self.active: ActivePlan | None = None
        self.pending: dict[str, ActivePlan] = {}
        self._requests = 0
        self.plans_made = 0

    def request(
        self,
        reason: str,
        *,
        map_path: str | None = None,
        yaml_text: str | None = None,
        image: bytes | None = None,
        label: str = "<uploaded map>",
        save_to: str | None = None,
    ) -> PlanRequest:
        """The next ``PlanRequest`` (a map file, or an upload's YAML text and image)."""
        self._requests += 1
        extra: dict[str, str] = {"planner": self.planner} if self.planner else {}
        if self.zones_path is not None:
            extra["zones_path"] = self.zones_path
        return PlanRequest(
            self._requests,
            self.options,
            reason,
            map_path=map_path,
            yaml_text=yaml_text,
            image=image,
            label=label,
            save_to=save_to,
            **extra,
        )

    def upload_request(self, upload: AcceptedUpload) -> PlanRequest:
        """The request that plans an accepted upload and saves its map in the state dir."""
        return self.request(
            "upload",
            yaml_text=upload.yaml_text,
            image=upload.image,
            label=f"upload:{upload.name}",
            save_to=str(upload.target),
        )

    def from_result(self, result: PlanResult, default_map_path: str) -> ActivePlan:
        """The ``ActivePlan`` of a successful job (its plan's warnings are logged)."""
        assert result.plan is not None and result.grid is not None
        self.plans_made += 1
        for warning in result.plan.warnings:  # e.g. walls greyed into unknown (docs/maps.md)
            log.warning("plan %s: %s", result.plan_id, warning.message)
        return ActivePlan(
            result.plan_id,
            result.plan,
            result.grid,
            result.map_sha256,
            result.content_digest,
            result.map_path or default_map_path,
            WarmNearest(GeodesicNearest(result.plan)),
            result.zones_digest,
        )

    def hold(self, plan: ActivePlan) -> None:
        """Keep ``plan`` until it is activated."""
        self.pending[plan.plan_id] = plan

    def activate(self, plan_id: str) -> tuple[ActivePlan | None, ActivePlan] | None:
        """Make pending ``plan_id`` active; ``(previous, new)``, or ``None`` if unknown."""
        plan = self.pending.pop(plan_id, None)
        if plan is None:
            return None
        self.pending.clear()  # older pending plans were superseded
        previous, self.active = self.active, plan
        return previous, plan
