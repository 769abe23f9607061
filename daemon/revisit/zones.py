"""Per-zone idleness for the revisit monitor: figures and ``zone_overdue`` alerts.

For a zoned plan (``PatrolPlan.zones``, ``docs/zones.md``) the monitor keeps, per zone, the
zone's cells that the plan sees (``plan.seen & zone.cells``: a place the loop never sees
cannot be kept to any deadline) and reads their last-seen times from the monitor's cell
history. Definitions (``docs/revisit.md``, *Zones*), with ``q`` = ``revisit.zone_quantile``
(default 0.95):

* a zone's **idleness** now is the ``q`` quantile (``inverted_cdf``: the idleness of an
  actual cell, at or above which lie no more than ``1 - q`` of the cells) of ``now - last
  seen`` over those cells. A quantile and not the maximum, because the plan counts a cell
  as seen by the exact rule from the exact waypoint pose, while the monitor sees from the
  pose the bridge reports, snapped to its cell centre: a few cells exactly at the edge of a
  planned view (the FoV edge, the range) are missed on some loops, and one such cell would
  hold the whole zone overdue;
* its **mean idleness**: the mean of ``now - last seen`` over those cells;
* its **worst idleness**: the same quantile, over the cells, of each cell's longest unseen
  stretch since the plan started (the gaps between the sightings the monitor processed, the
  open one included): the measured counterpart of the planner's per-zone
  ``worst_revisit_s``;
* a zone with a deadline is **overdue** while its idleness is over its deadline (not the
  waypoint rule's ``deadline_factor`` x loop time): ``check`` raises
  ``Alert(kind="zone_overdue", alert_id="zone_overdue/<name>")`` when it becomes so and
  clears it (same id) when it is back within the deadline. Zone alerts can be switched off
  (``revisit.zone_alerts``); the figures are reported either way.

``install`` re-targets the watch to a new plan (a swap): each cell's longest gap restarts,
the cell history (the monitor's) is kept, alerts of zones the new plan still has with a
deadline stay raised until a check clears them, the others are cleared. Cost: per
visibility set one ``searchsorted`` of its cells into the zones' cells; per check or report
one quantile per zone.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from fare_patrol.daemon.protocol import Alert, ZoneRevisit
from fare_patrol.planner.types import PatrolPlan

ALERT_KIND = "zone_overdue"
DEFAULT_QUANTILE = 0.95

FloatArray = NDArray[np.float64]
IndexArray = NDArray[np.intp]


def alert_id(name: str) -> str:
    """The alert id of zone ``name``'s overdue alert."""
    return f"{ALERT_KIND}/{name}"


@dataclass(frozen=True, slots=True, eq=False)
class WatchedZone:
    """One zone as the monitor watches it: ``cells`` are the flat indices (sorted) of its
    cells the plan sees, ``slots`` their positions in the watch's union of zone cells."""

    name: str
    deadline_s: float | None
    planned_worst_s: float
    cells: IndexArray
    slots: IndexArray


class ZoneWatch:
    """The zones of the monitored plan (see the module docstring); not thread-safe (the
    monitor calls it under its lock)."""

    def __init__(
        self, robot_id: str, *, quantile: float = DEFAULT_QUANTILE, alerts: bool = True
    ) -> None:
        if not 0.0 < quantile <= 1.0:
            raise ValueError(f"quantile must be in (0, 1], got {quantile}")
        self.robot_id = robot_id
        self.quantile = float(quantile)
        self.alerts_enabled = alerts
        self.zones: tuple[WatchedZone, ...] = ()
        self.plan_id = ""
        self._cells: IndexArray = np.zeros(0, dtype=np.intp)
        self._longest_s: FloatArray = np.zeros(0, dtype=np.float64)
        self._overdue: set[str] = set()

    # --- plans --------------------------------------------------------------------------
    def install(self, plan: PatrolPlan, plan_id: str, now_s: float) -> list[Alert]:
        """Watch ``plan``'s zones from ``now_s``; returns the clears of raised alerts whose
        zone the new plan no longer has with a deadline."""
        zone_map = plan.zones.zone_map if plan.zones is not None else None
        planned = {zone.name: zone.worst_revisit_s for zone in plan.metrics.zones}
        seen = np.asarray(plan.seen).reshape(-1)
        per_zone = []
        for zone in zone_map.zones if zone_map is not None else ():
            cells = np.flatnonzero(np.asarray(zone.cells).reshape(-1) & seen).astype(np.intp)
            per_zone.append((zone.name, zone.revisit_deadline_s, cells))
        union = np.unique(np.concatenate([c for _, _, c in per_zone] or [np.zeros(0, np.intp)]))
        self._cells = union.astype(np.intp)
        self._longest_s = np.zeros(union.size, dtype=np.float64)
        self.zones = tuple(
            WatchedZone(
                name,
                deadline,
                _finite(planned.get(name, 0.0)),
                cells,
                np.searchsorted(self._cells, cells).astype(np.intp),
            )
            for name, deadline, cells in per_zone
        )
        self.plan_id = plan_id
        keep = {zone.name for zone in self.zones if zone.deadline_s is not None}
        cleared = sorted(self._overdue - keep)
        self._overdue &= keep
        return [
            self._alert(name, False, now_s, f"zone {name!r}: plan replaced by {plan_id}")
            for name in cleared
        ]

    # --- sightings ----------------------------------------------------------------------
    def seen(self, visible: IndexArray, cell_last_s: FloatArray, now_s: float) -> None:
        """Cells ``visible`` are seen at ``now_s``: called before the monitor writes ``now_s``
        into ``cell_last_s``, so the gap each zone cell among them closes is known."""
        cells = self._cells
        if not cells.size or not visible.size:
            return
        at = np.minimum(np.searchsorted(cells, visible), cells.size - 1)
        hit = cells[at] == visible
        if not hit.any():
            return
        slots = at[hit]
        gaps = now_s - cell_last_s[visible[hit]]
        self._longest_s[slots] = np.maximum(self._longest_s[slots], gaps)

    # --- figures and alerts -------------------------------------------------------------
    def _idleness(self, zone: WatchedZone, cell_last_s: FloatArray, now_s: float) -> FloatArray:
        return np.maximum(now_s - cell_last_s[zone.cells], 0.0)

    def _robust(self, values: FloatArray) -> float:
        if not values.size:
            return 0.0
        return float(np.quantile(values, self.quantile, method="inverted_cdf"))

    def figures(self, cell_last_s: FloatArray, now_s: float) -> list[ZoneRevisit]:
        """Every zone's figures now (``cell_last_s`` freshly stamped by the monitor)."""
        out = []
        for zone in self.zones:
            idle = self._idleness(zone, cell_last_s, now_s)
            current = self._robust(idle)
            longest = np.maximum(self._longest_s[zone.slots], idle)
            deadline = zone.deadline_s
            out.append(
                ZoneRevisit(
                    name=zone.name,
                    deadline_s=deadline,
                    cells=int(zone.cells.size),
                    idleness_s=current,
                    mean_idleness_s=float(idle.mean()) if idle.size else 0.0,
                    worst_idleness_s=self._robust(longest),
                    planned_worst_s=zone.planned_worst_s,
                    overdue=deadline is not None and current > deadline,
                )
            )
        return out

    def check(self, cell_last_s: FloatArray, now_s: float) -> list[Alert]:
        """``zone_overdue`` alerts raised or cleared since the last call (none when zone
        alerts are off)."""
        if not self.alerts_enabled:
            return []
        alerts = []
        for zone in self.zones:
            deadline = zone.deadline_s
            if deadline is None:
                continue
            idleness = self._robust(self._idleness(zone, cell_last_s, now_s))
            late = idleness > deadline
            if late and zone.name not in self._overdue:
                self._overdue.add(zone.name)
                text = (
                    f"zone {zone.name!r} not seen for {idleness:.1f} s (deadline {deadline:g} s; "
                    f"{_which(self.quantile)} of its {zone.cells.size} places)"
                )
                alerts.append(self._alert(zone.name, True, now_s, text))
            elif not late and zone.name in self._overdue:
                self._overdue.discard(zone.name)
                text = f"zone {zone.name!r} seen again ({idleness:.1f} s, deadline {deadline:g} s)"
                alerts.append(self._alert(zone.name, False, now_s, text))
        return alerts

    @property
    def active_alerts(self) -> list[str]:
        return [alert_id(name) for name in sorted(self._overdue)]

    def _alert(self, name: str, active: bool, now_s: float, message: str) -> Alert:
        return Alert(
            robot_id=self.robot_id,
            alert_id=alert_id(name),
            kind=ALERT_KIND,
            active=active,
            stamp_s=max(0.0, now_s),
            message=message[:2048],
        )


def _finite(value: float) -> float:
    return float(value) if math.isfinite(value) and value > 0 else 0.0


def _which(quantile: float) -> str:
    """``"95th percentile"`` (``"92nd"``, ``"81st"``, ``"97.5th"``), or ``"worst"`` for 1."""
    if quantile >= 1.0:
        return "worst"
    number = f"{100 * quantile:g}"
    suffix = "th"
    if number.isdigit() and not 11 <= int(number) % 100 <= 13:
        suffix = {"1": "st", "2": "nd", "3": "rd"}.get(number[-1], "th")
    return f"{number}{suffix} percentile"
