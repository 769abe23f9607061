"""The wire contracts: what crosses the bus between the daemon, motion bridges and monitors.

* ``fare`` (re-exported here): our JSON protocol under ``fare/<robot_id>/...`` — goals,
  poses, statuses, clock, and the daemon's status, plan, revisit, alert and event messages.
* ``decoder``: ``Decoder``, which validates one message type and never raises.

``sim`` may import this package and nothing else of ``daemon`` (``.ci/check_layers.py``).
"""

from fare_patrol.daemon.protocol.decoder import Decoder, Rejections
from fare_patrol.daemon.protocol.fare import (
    MAX_COORDINATE_M,
    MAX_MAP_UPLOAD_BYTES,
    MAX_MESSAGE_BYTES,
    MAX_STAMP_S,
    MAX_TIME_SCALE,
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
    Session,
    Stamp,
)

__all__ = [
    "MAX_COORDINATE_M",
    "MAX_MAP_UPLOAD_BYTES",
    "MAX_MESSAGE_BYTES",
    "MAX_STAMP_S",
    "MAX_TIME_SCALE",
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
    "Rejections",
    "RevisitReport",
    "RobotPose",
    "Session",
    "Stamp",
]
