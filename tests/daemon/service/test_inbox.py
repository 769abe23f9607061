"""daemon.service.inbox: bounded, never blocking, statuses and presence ahead of poses."""

from __future__ import annotations

from fare_patrol.daemon.clock import ManualClock
from fare_patrol.daemon.protocol import GoalStatus, RobotPose
from fare_patrol.daemon.service.inbox import (
    BridgeEvents,
    Inbox,
    JobDue,
    PoseReceived,
    PresenceChanged,
    StatusReceived,
    Wake,
)


def pose(stamp_s: float) -> RobotPose:
    return RobotPose(stamp_s=stamp_s, x_m=0.0, y_m=0.0, yaw_rad=0.0)


def test_a_full_inbox_drops_and_counts_instead_of_blocking() -> None:
    inbox = Inbox(max_items=2)
    for _ in range(5):
        inbox.put(JobDue("status"))
    assert inbox.full == 3
    assert inbox.get_nowait() == JobDue("status") and inbox.get(0.0) == JobDue("status")
    assert inbox.get(0.0) is None


def test_bridge_reports_become_items_statuses_and_presence_on_the_urgent_lane() -> None:
    inbox = Inbox()
    wall = ManualClock(7.0)
    events = BridgeEvents(inbox, wall)
    events.on_pose(pose(1.0), "fare/r1/bridge/pose")
    events.on_status(GoalStatus(goal_id="g", state="reached"), None)
    events.on_presence(False)
    assert inbox.urgent() == [
        StatusReceived(GoalStatus(goal_id="g", state="reached"), 7.0, None),
        PresenceChanged(False),
    ]
    assert inbox.get_nowait() == PoseReceived(pose(1.0), 7.0, "fare/r1/bridge/pose")
    assert inbox.get_nowait() == Wake() and inbox.get_nowait() == Wake()  # one per urgent item
    assert inbox.urgent() == [] and inbox.get_nowait() is None
