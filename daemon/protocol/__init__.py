"""The wire contracts: what crosses the bus between the daemon, motion bridges and monitors.

* ``fare`` (re-exported here): our JSON protocol under ``fare/<robot_id>/...`` — goals,
  poses, statuses, clock, and the daemon's status, plan, revisit, alert and event messages.
* ``decoder``: ``Decoder``, which validates one message type and never raises.

``sim`` may import this package and nothing else of ``daemon`` (``.ci/check_layers.py``).
"""

from fare_patrol.daemon.protocol.decoder import Decoder
from fare_patrol.daemon.protocol.fare import (
    MAX_MAP_UPLOAD_BYTES,
    MAX_MESSAGE_BYTES,
    PROTOCOL_VERSION,
    ROBOT_ID_PATTERN,
    Alert,
    AlertKind,
    Cancel,
    Clock,
    CommandReply,
    Finite,
    Goal,
    GoalState,
    GoalStatus,
    Keys,
    MapUpload,
    Message,
    NonNegative,
    PatrolEvent,
    PatrolStatus,
    PlanMessage,
    PlanWaypoint,
    RevisitReport,
    RobotPose,
)

__all__ = [
    "MAX_MAP_UPLOAD_BYTES",
    "MAX_MESSAGE_BYTES",
    "PROTOCOL_VERSION",
    "ROBOT_ID_PATTERN",
    "Alert",
    "AlertKind",
    "Cancel",
    "Clock",
    "CommandReply",
    "Decoder",
    "Finite",
    "Goal",
    "GoalState",
    "GoalStatus",
    "Keys",
    "MapUpload",
    "Message",
    "NonNegative",
    "PatrolEvent",
    "PatrolStatus",
    "PlanMessage",
    "PlanWaypoint",
    "RevisitReport",
    "RobotPose",
]
