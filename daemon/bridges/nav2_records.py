"""What the ``nav2`` bridge records of its Nav2 traffic: decoded, as ``fare.Nav2*`` JSON.

Every request the bridge makes and every reply, status array, feedback, AMCL pose and map it
receives is recorded decoded (not as CDR) on a fixed ``/nav2/...`` topic, whatever the
deployment's keys are (``daemon/recording/topics.py`` names them; ``docs/mcap.md`` lists
them), so a log of a zenoh-bridge-ros2dds robot and one of an rmw_zenoh robot read alike and
one viewer layout fits every robot. Goal ids are the canonical UUID text (``ros2 action``
prints them that way); ``goal_id`` is the daemon's goal the Nav2 goal was sent for; stamps
(``stamp_s``) are on the daemon's time line, ``robot_stamp_s`` is the stamp the robot put in
the message.
"""

from __future__ import annotations

from pydantic import BaseModel, ConfigDict, Field

from fare_patrol.daemon.protocol import Goal


class _Record(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)
    stamp_s: float = Field(default=0.0, ge=0.0)


class Nav2GoalSent(_Record):
    """A ``SendGoal`` request: the daemon's goal, the fresh Nav2 goal id it went out with,
    and whether it was a readiness probe (a goal sent while Nav2 refused goals)."""

    goal: Goal
    uuid: str
    server: str
    frame_id: str
    behavior_tree: str = ""
    probe: bool = False


class Nav2GoalResponse(_Record):
    """What came back for a ``SendGoal``: ``outcome`` is ``accepted``, ``refused``,
    ``no_reply`` (no server answered) or ``undecodable``; ``latency_ms`` is request to
    reply."""

    uuid: str
    goal_id: str
    outcome: str
    server_stamp_s: float = 0.0
    latency_ms: float = 0.0


class Nav2Result(_Record):
    """A ``GetResult`` answer (or the status array's word when results cannot be read) and
    what the daemon was told: ``state`` (``reached``, ``failed``, ``canceled``; empty when the
    goal was no longer the daemon's latest try, e.g. preempted by the daemon's own re-send)."""

    uuid: str
    goal_id: str
    status: int
    status_name: str
    error_code: int = -1
    """-1: the distro's result has no error code (Humble) or none was read."""
    error_msg: str = ""
    state: str = ""
    reason: str = ""
    requeries: int = 0


class Nav2Cancel(_Record):
    """A ``CancelGoal`` request and its answer (``return_code`` -1: none came)."""

    uuid: str
    goal_id: str
    return_code: int = -1
    reason: str = ""


class Nav2StatusEntry(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)
    uuid: str
    status: int
    status_name: str
    goal_id: str = ""
    """The daemon's goal id for a goal of ours, empty for another client's goal."""


class Nav2StatusArray(_Record):
    """The action's ``GoalStatusArray`` as received."""

    goals: list[Nav2StatusEntry] = Field(default_factory=list)


class Nav2Feedback(_Record):
    """A NavigateToPose feedback message (recorded at most at the bridge's pose rate)."""

    uuid: str
    goal_id: str
    x_m: float
    y_m: float
    yaw_rad: float
    frame_id: str
    robot_stamp_s: float = 0.0
    distance_remaining_m: float = 0.0
    navigation_time_s: float = 0.0
    estimated_time_remaining_s: float = 0.0
    number_of_recoveries: int = 0


class Nav2Pose(_Record):
    """A localisation estimate (``/amcl_pose``) with its main covariance terms."""

    x_m: float
    y_m: float
    yaw_rad: float
    frame_id: str
    robot_stamp_s: float = 0.0
    var_x_m2: float = 0.0
    var_y_m2: float = 0.0
    var_yaw_rad2: float = 0.0


class Nav2MapInfo(_Record):
    """A map received on the map topic: its size and placement, and whether it was handed to
    the daemon (``problem`` says why not)."""

    width: int
    height: int
    resolution_m: float
    origin_x_m: float
    origin_y_m: float
    origin_yaw_rad: float
    frame_id: str
    accepted: bool
    problem: str = ""
