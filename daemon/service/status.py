"""What the daemon shows of itself: ``PatrolStatus``, the plan, and late-joiner answers.

``build_status`` makes the status: ``deadline_s`` is the revisit deadline
(``deadline_factor`` x the plan's revisit time); ``bridge_alive`` is true once a pose was heard
and the bridge's presence is not gone. ``Publications`` publishes status and plan and answers
the ``patrol/status`` and ``patrol/plan`` queryables with the latest of each (a monitor that
joins late asks instead of waiting).
"""

from __future__ import annotations

import math
from collections.abc import Collection

from fare_patrol.daemon import patrol as pm
from fare_patrol.daemon.bus.base import Bus, Subscription
from fare_patrol.daemon.config import DaemonConfig
from fare_patrol.daemon.protocol import Keys, PatrolStatus, PlanMessage
from fare_patrol.daemon.revisit import RevisitMonitor
from fare_patrol.daemon.service.effects import Outbox
from fare_patrol.daemon.service.plan_book import ActivePlan


def build_status(
    config: DaemonConfig,
    stamp_s: float,
    patrol: pm.Patrol,
    active: ActivePlan | None,
    monitor: RevisitMonitor | None,
    active_alerts: Collection[str],
) -> PatrolStatus:
    """The ``PatrolStatus`` of the patrol now (a non-finite worst idleness is sent as 0)."""
    planned = float(active.plan.metrics.revisit_time_s) if active else 0.0
    worst = monitor.worst_idleness_s() if monitor is not None else 0.0
    worst = worst if math.isfinite(worst) else 0.0
    return PatrolStatus(
        robot_id=config.robot_id,
        stamp_s=stamp_s,
        state=patrol.state.value,
        plan_id=active.plan_id if active else "",
        map_sha256=active.map_sha256 if active else "",
        waypoint_index=patrol.index,
        waypoint_count=len(active.plan.waypoints) if active else 0,
        goal_id=patrol.goal_id,
        loop_count=patrol.loop_count,
        last_loop_time_s=patrol.last_loop_time_s,
        planned_revisit_s=planned,
        worst_idleness_s=worst,
        deadline_s=planned * config.revisit.deadline_factor,
        bridge_alive=patrol.bridge_alive is not False and patrol.last_pose is not None,
        active_alerts=sorted(active_alerts),
        detail=", ".join(sorted(patrol.pause_reasons)),
        goals_sent=patrol.goals_sent,
        goals_resent=patrol.goals_resent,
        goals_reached_by_pose=patrol.goals_reached_by_pose,
    )


def status_line(patrol: pm.Patrol, active: ActivePlan | None, alerts: int) -> str:
    """``patrolling wp 3/27 loops 2 alerts 0`` (systemd's STATUS=)."""
    count = len(active.plan.waypoints) if active else 0
    return (
        f"{patrol.state.value} wp {patrol.index}/{count} loops {patrol.loop_count} alerts {alerts}"
    )


class Publications:
    """Publishes status and plan and answers late joiners' queries with the latest of each."""

    def __init__(self, outbox: Outbox, keys: Keys) -> None:
        self._outbox = outbox
        self._keys = keys
        self._status = b""
        self._plan = b""

    def declare(self, bus: Bus) -> list[Subscription]:
        """The ``patrol/status`` and ``patrol/plan`` queryables."""
        return [
            bus.declare_queryable(self._keys.patrol_status, lambda _k, _p: self._status),
            bus.declare_queryable(self._keys.patrol_plan, lambda _k, _p: self._plan),
        ]

    def publish_status(self, status: PatrolStatus) -> None:
        self._status = status.to_bytes()
        self._outbox.publish(self._keys.patrol_status, status, status.stamp_s)
        self._outbox.recorder.record_status(status)  # /patrol/status, for viewers

    def publish_plan(self, message: PlanMessage) -> None:
        self._plan = message.to_bytes()
        self._outbox.publish(self._keys.patrol_plan, message, message.stamp_s)
