"""The report's zones: per-zone idleness measured from the driven poses, against the plan.

For a zoned plan (the ``/plan`` record carries ``PlanZones``; ``docs/report.md``), per zone
of the last plan, over the zone's *places*: its floor cells that the plan's waypoints see
(``planned_seen``, by the planner's rule from the recorded waypoints and sensor), as the
daemon's monitor counts them. A place no waypoint sees cannot be kept to any deadline, and
one the camera only glimpses on the way between stops would set the zone's worst; such
cells are counted apart (``unplanned``):

* ``worst_s``: the ``quantile`` quantile (``inverted_cdf``, default 0.95 as the daemon's
  ``revisit.zone_quantile``) over the zone's places seen during the run of each place's
  longest unseen stretch *from its first sighting on* (``worst_gap_s``: the gaps between
  sightings and the one after the last; the way to a place before the robot first reaches
  it is the start-up, not a revisit, and the idleness picture shows it); ``max_s`` the
  maximum, ``mean_s`` the mean; places never seen are counted apart (``never_seen``);
* ``planned_worst_s``: the planner's worst per-place revisit period of the zone;
* ``overdue_alerts`` and ``overdue_s``: how often the daemon raised ``zone_overdue/<name>``
  and for how long in all (an alert still active at the end counts to the end of the run);
* ``met``: ``worst_s`` within the deadline (``None`` without a deadline or a seen cell).

The robust quantile and not the maximum because the report, like the daemon, sees from
sampled poses: a few cells at the exact edge of a planned view are missed on some loops
(``docs/revisit.md``, *Zones*).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Protocol

import numpy as np
from numpy.typing import NDArray

from fare_patrol.daemon.plans import zone_map_of
from fare_patrol.daemon.report.extract import PlanInfo
from fare_patrol.daemon.revisit.zones import DEFAULT_QUANTILE
from fare_patrol.daemon.revisit.zones import alert_id as zone_alert_id
from fare_patrol.planner.grid import OccupancyGrid
from fare_patrol.planner.zones import ZoneMap


@dataclass(frozen=True, slots=True)
class ZoneStat:
    """One zone's figures in the report (see the module docstring)."""

    name: str
    plan_id: str
    deadline_s: float | None
    places: int
    unplanned: int
    never_seen: int
    worst_s: float | None
    max_s: float | None
    mean_s: float | None
    planned_worst_s: float
    overdue_alerts: int
    overdue_s: float
    met: bool | None


class _Span(Protocol):
    """The part of an ``analyse.AlertSpan`` this module reads."""

    @property
    def alert_id(self) -> str: ...

    @property
    def raised_s(self) -> float: ...

    @property
    def cleared_s(self) -> float | None: ...


def plan_zone_map(plan: PlanInfo | None, grid: OccupancyGrid | None) -> ZoneMap | None:
    """The zones of ``plan`` on ``grid`` (``None`` for a plain plan, no map, or zones made
    for a map of another size)."""
    if plan is None or plan.zones is None or grid is None:
        return None
    try:
        return zone_map_of(plan.zones, grid.shape)
    except ValueError:
        return None


def zone_stats(
    plan: PlanInfo,
    zone_map: ZoneMap,
    floor: NDArray[np.bool_],
    planned_seen: NDArray[np.bool_],
    worst_gap_s: NDArray[np.float64],
    never_seen: NDArray[np.bool_],
    alerts: Sequence[_Span],
    end_s: float,
    quantile: float = DEFAULT_QUANTILE,
) -> list[ZoneStat]:
    """Every zone's ``ZoneStat`` (grid-shaped ``floor``, ``planned_seen``, ``worst_gap_s``,
    ``never_seen``)."""
    planned = {zone.name: zone.worst_revisit_s for zone in plan.zones.zones} if plan.zones else {}
    out = []
    for zone in zone_map.zones:
        on_floor = np.asarray(zone.cells) & floor
        cells = on_floor & planned_seen
        seen = cells & ~never_seen
        values = worst_gap_s[seen]
        spans = [span for span in alerts if span.alert_id == zone_alert_id(zone.name)]
        overdue_s = sum(
            (end_s if span.cleared_s is None else span.cleared_s) - span.raised_s for span in spans
        )
        worst = float(np.quantile(values, quantile, method="inverted_cdf")) if values.size else None
        deadline = zone.revisit_deadline_s
        out.append(
            ZoneStat(
                name=zone.name,
                plan_id=plan.plan_id,
                deadline_s=deadline,
                places=int(cells.sum()),
                unplanned=int((on_floor & ~planned_seen).sum()),
                never_seen=int((cells & never_seen).sum()),
                worst_s=worst,
                max_s=float(values.max()) if values.size else None,
                mean_s=float(values.mean()) if values.size else None,
                planned_worst_s=float(planned.get(zone.name, 0.0)),
                overdue_alerts=len(spans),
                overdue_s=float(overdue_s),
                met=None if deadline is None or worst is None else worst <= deadline,
            )
        )
    return out
