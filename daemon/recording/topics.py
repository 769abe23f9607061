"""The MCAP topics the recorder writes and the schema name each must carry (docs/mcap.md).

Topics that start with ``/`` are the recorder's own (map, plan, pose, log and the other
pictures for Foxglove-compatible viewers); everything sent or received on the bus is recorded
under its key, ``fare/<robot_id>/...``, with the ``fare.<Message>`` schema of its protocol
message — except the ``nav2`` bridge's Nav2 traffic, recorded decoded on fixed ``/nav2/...``
topics whatever the deployment's keys (``daemon/bridges/nav2_records.py``).
"""

from __future__ import annotations

TOPIC_MAP = "/map"
TOPIC_MAP_INFO = "/map/info"
TOPIC_PLAN = "/plan"
TOPIC_PLAN_PATH = "/plan/path"
TOPIC_PLAN_WAYPOINTS = "/plan/waypoints"
TOPIC_ROBOT_POSE = "/robot/pose"
TOPIC_ROBOT_FOV = "/robot/fov"
TOPIC_TF = "/tf"
TOPIC_LOG = "/log"
TOPIC_GOAL = "/patrol/goal"
TOPIC_ALERTS = "/patrol/alerts"
TOPIC_STATUS = "/patrol/status"
TOPIC_REVISIT = "/patrol/revisit"
TOPIC_IDLENESS = "/revisit/idleness"
# the nav2 bridge's traffic, decoded (daemon/bridges/nav2_records.py)
TOPIC_NAV2_GOAL = "/nav2/goal"
TOPIC_NAV2_GOAL_RESPONSE = "/nav2/goal_response"
TOPIC_NAV2_RESULT = "/nav2/result"
TOPIC_NAV2_CANCEL = "/nav2/cancel"
TOPIC_NAV2_STATUS = "/nav2/status"
TOPIC_NAV2_FEEDBACK = "/nav2/feedback"
TOPIC_NAV2_AMCL = "/nav2/amcl_pose"
TOPIC_NAV2_MAP = "/nav2/map"

FOREIGN_PROFILES = frozenset({"ros1", "ros2"})
SCHEMA_PREFIXES = ("fare.", "foxglove.")

EXPECTED_SCHEMAS: dict[str, str] = {
    TOPIC_MAP: "foxglove.Grid",
    TOPIC_MAP_INFO: "fare.MapInfo",
    TOPIC_PLAN: "fare.Plan",
    TOPIC_PLAN_PATH: "foxglove.PosesInFrame",
    TOPIC_PLAN_WAYPOINTS: "foxglove.SceneUpdate",
    TOPIC_ROBOT_POSE: "foxglove.PoseInFrame",
    TOPIC_ROBOT_FOV: "foxglove.SceneUpdate",
    TOPIC_TF: "foxglove.FrameTransform",
    TOPIC_LOG: "foxglove.Log",
    TOPIC_GOAL: "foxglove.SceneUpdate",
    TOPIC_ALERTS: "foxglove.SceneUpdate",
    TOPIC_STATUS: "fare.PatrolStatus",
    TOPIC_REVISIT: "fare.RevisitReport",
    TOPIC_IDLENESS: "foxglove.Grid",
    TOPIC_NAV2_GOAL: "fare.Nav2GoalSent",
    TOPIC_NAV2_GOAL_RESPONSE: "fare.Nav2GoalResponse",
    TOPIC_NAV2_RESULT: "fare.Nav2Result",
    TOPIC_NAV2_CANCEL: "fare.Nav2Cancel",
    TOPIC_NAV2_STATUS: "fare.Nav2StatusArray",
    TOPIC_NAV2_FEEDBACK: "fare.Nav2Feedback",
    TOPIC_NAV2_AMCL: "fare.Nav2Pose",
    TOPIC_NAV2_MAP: "fare.Nav2MapInfo",
    "bridge/goal": "fare.Goal",
    "bridge/cancel": "fare.Cancel",
    "bridge/status": "fare.GoalStatus",
    "bridge/pose": "fare.RobotPose",
    "bridge/clock": "fare.Clock",
    "patrol/status": "fare.PatrolStatus",
    "patrol/plan": "fare.PlanMessage",
    "patrol/revisit": "fare.RevisitReport",
    "patrol/alert": "fare.Alert",
    "patrol/event": "fare.PatrolEvent",
}
"""Topic (or the part after ``fare/<robot_id>/``) -> the schema name it must carry."""


def expected_schema(topic: str) -> str | None:
    """The schema name a known topic must carry, or ``None`` for topics we do not know."""
    if topic in EXPECTED_SCHEMAS:
        return EXPECTED_SCHEMAS[topic]
    parts = topic.split("/")
    if len(parts) >= 4 and parts[0] == "fare":
        return EXPECTED_SCHEMAS.get("/".join(parts[2:]))
    return None
