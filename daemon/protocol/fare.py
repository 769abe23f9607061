"""The fare protocol: the JSON wire contract between the daemon, fare bridges and monitors.

Every message is a pydantic model serialised as UTF-8 JSON with a ``version`` field and
published under ``fare/<robot_id>/...`` (see ``Keys`` and ``docs/protocol.md``). Decoding
never raises (``daemon.protocol.decoder.Decoder``), so a malformed, oversized or
wrong-version payload can never crash a callback.

Units are in the field names; poses are in the map frame (REP-103). Times named ``stamp_s``
are on the bridge clock (sim time when the simulator is the bridge).
"""

from __future__ import annotations

import re
from typing import Annotated, Any, Literal

from pydantic import BaseModel, ConfigDict, Field

PROTOCOL_VERSION = 1
MAX_MESSAGE_BYTES = 64 * 1024
"""Default size limit of one message; map uploads have their own (``MAX_MAP_UPLOAD_BYTES``)."""
MAX_MAP_UPLOAD_BYTES = 16 * 1024 * 1024

ROBOT_ID_PATTERN = r"^[A-Za-z0-9_\-]{1,64}$"
_ROBOT_ID_RE = re.compile(ROBOT_ID_PATTERN)

MAX_STAMP_S = 1e9
"""Upper bound of every time on the wire [s] (~31.7 years of bridge time): a stamp beyond it
is a rejected message, never a clock that overflows a log record's nanoseconds."""
MAX_TIME_SCALE = 1000.0
"""Upper bound of a bridge clock's ``time_scale`` (sim seconds per wall second)."""
MAX_COORDINATE_M = 1e6
"""Upper bound of the magnitude of a map coordinate [m]."""

Finite = Annotated[float, Field(allow_inf_nan=False)]
NonNegative = Annotated[float, Field(ge=0.0, allow_inf_nan=False)]
Stamp = Annotated[float, Field(ge=0.0, le=MAX_STAMP_S, allow_inf_nan=False)]
"""A time on the bridge clock [s]: finite, 0 .. ``MAX_STAMP_S``."""
Coordinate = Annotated[float, Field(ge=-MAX_COORDINATE_M, le=MAX_COORDINATE_M, allow_inf_nan=False)]
Session = Annotated[str, Field(max_length=64, pattern=r"^[A-Za-z0-9_\-.:]*$")]
"""A bridge's session (boot) id: new every time the bridge starts; empty if it sends none."""


class Keys:
    """Key expressions of one robot. ``Keys("r1").goal == "fare/r1/bridge/goal"``.

    ``robot_id`` may be ``"*"`` for subscribers that watch every robot.
    """

    def __init__(self, robot_id: str) -> None:
        if robot_id != "*" and not _ROBOT_ID_RE.match(robot_id):
            raise ValueError(f"robot_id {robot_id!r} must match {ROBOT_ID_PATTERN}")
        self.robot_id = robot_id
        base = f"fare/{robot_id}"
        self.base = base
        # daemon -> bridge
        self.goal = f"{base}/bridge/goal"
        self.cancel = f"{base}/bridge/cancel"
        # bridge -> daemon
        self.status = f"{base}/bridge/status"
        self.pose = f"{base}/bridge/pose"
        self.clock = f"{base}/bridge/clock"
        # liveliness tokens
        self.alive_bridge = f"{base}/alive/bridge"
        self.alive_daemon = f"{base}/alive/daemon"
        # daemon -> monitors (pub/sub); plan and patrol_status are also queryables
        self.patrol_status = f"{base}/patrol/status"
        self.patrol_plan = f"{base}/patrol/plan"
        self.patrol_revisit = f"{base}/patrol/revisit"
        self.patrol_alert = f"{base}/patrol/alert"
        self.patrol_event = f"{base}/patrol/event"
        # operators -> daemon (only when remote commands are enabled)
        self.map_upload = f"{base}/map"
        self.cmd_pause = f"{base}/cmd/pause"
        self.cmd_resume = f"{base}/cmd/resume"
        self.cmd_replan = f"{base}/cmd/replan"

    @staticmethod
    def robot_of(key_expr: str) -> str | None:
        """The robot id in a ``fare/<robot_id>/...`` key, or ``None``."""
        parts = str(key_expr).split("/")
        return parts[1] if len(parts) > 2 and parts[0] == "fare" else None


class Message(BaseModel):
    """Base of every wire message: strict about unknown fields, no NaN/inf, immutable."""

    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)
    version: Literal[1] = 1

    def to_bytes(self) -> bytes:
        return self.model_dump_json().encode()


# --- daemon -> bridge ------------------------------------------------------------------
class Goal(Message):
    """Drive to (x_m, y_m) and face yaw_rad. ``seq`` is the waypoint's index in the plan."""

    goal_id: str = Field(min_length=1, max_length=128)
    seq: int = Field(ge=0)
    plan_id: str = Field(min_length=1, max_length=128)
    x_m: Coordinate
    y_m: Coordinate
    yaw_rad: Finite
    xy_tolerance_m: NonNegative = 0.10
    yaw_tolerance_rad: NonNegative = 0.10
    stamp_s: Stamp = 0.0


class Cancel(Message):
    """Cancel a goal; ``goal_id`` of ``None`` cancels whatever the bridge is doing."""

    goal_id: str | None = Field(default=None, max_length=128)
    reason: str = Field(default="", max_length=512)


# --- bridge -> daemon ------------------------------------------------------------------
GoalState = Literal["accepted", "active", "reached", "failed", "canceled"]


class GoalStatus(Message):
    """A goal's state as the bridge reports it (``session``: the bridge's session id)."""

    goal_id: str = Field(min_length=1, max_length=128)
    state: GoalState
    reason: str = Field(default="", max_length=512)
    stamp_s: Stamp = 0.0
    session: Session = ""


class RobotPose(Message):
    """The robot's pose and velocities at ``stamp_s`` (bridge clock); ``session``: the bridge's
    session id."""

    stamp_s: Stamp
    x_m: Coordinate
    y_m: Coordinate
    yaw_rad: Finite
    v_mps: Finite = 0.0
    w_radps: Finite = 0.0
    session: Session = ""


class Clock(Message):
    """The bridge's clock: ``sim_time_s`` now, running at ``time_scale`` x real time.

    ``session`` names the bridge's run: a new session id is a restart (its clock may start
    again from 0); without one, a restart is known by the bridge's presence going and coming
    back (``daemon.bridges.fare``)."""

    sim_time_s: Stamp
    time_scale: Annotated[float, Field(gt=0.0, le=MAX_TIME_SCALE, allow_inf_nan=False)] = 1.0
    session: Session = ""


# --- daemon -> monitors ----------------------------------------------------------------
class PatrolStatus(Message):
    robot_id: str
    stamp_s: Stamp
    state: str
    plan_id: str = ""
    map_sha256: str = ""
    waypoint_index: int = -1
    waypoint_count: int = 0
    goal_id: str = ""
    loop_count: int = 0
    last_loop_time_s: NonNegative | None = None
    planned_revisit_s: NonNegative = 0.0
    worst_idleness_s: NonNegative = 0.0
    deadline_s: NonNegative = 0.0
    bridge_alive: bool = False
    active_alerts: list[str] = Field(default_factory=list)
    detail: str = ""
    goals_sent: int = 0
    goals_resent: int = 0
    goals_reached_by_pose: int = 0


class PlanWaypoint(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)
    x_m: Finite
    y_m: Finite
    yaw_rad: Finite


CellRun = tuple[Annotated[int, Field(ge=0)], Annotated[int, Field(gt=0)]]
"""``[start, length]``: ``length`` cells from flat index ``start`` (row-major over the map's
``rows x cols``, row 0 the top image row, as ``planner.zones.encode_cells``)."""


class PlanZone(BaseModel):
    """One zone of a zoned plan: its name, deadline, cells and the planner's figures for it
    (``planner.types.ZoneMetrics``; ``docs/zones.md``). ``cells`` are the zone's map cells as
    row-major runs (plan.json's form); the figures are over the cells the loop sees."""

    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)
    name: str = Field(min_length=1, max_length=64)
    revisit_deadline_s: NonNegative | None = None
    weight: NonNegative = 1.0
    cells: list[CellRun] = Field(default_factory=list)
    floor_cells: int = Field(default=0, ge=0)
    seen_cells: int = Field(default=0, ge=0)
    worst_revisit_s: NonNegative = 0.0
    mean_revisit_s: NonNegative = 0.0
    lateness: NonNegative | None = None
    miss_s: NonNegative = 0.0
    sightings_per_cycle: int = Field(default=0, ge=0)


class PlanKeepout(BaseModel):
    """A keepout area of a zoned plan: never driven (inflated by the robot radius), may be seen."""

    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)
    name: str = Field(min_length=1, max_length=64)
    cells: list[CellRun] = Field(default_factory=list)


class PlanZones(BaseModel):
    """The zones a plan was made for (``PlanMessage.zones``): the map size the cell runs are
    over, the zones and keepout areas, and ``stop_index[k]``, the distinct stop that waypoint
    ``k`` is (a zone with a deadline may make the loop visit a stop several times)."""

    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)
    rows: int = Field(ge=1)
    cols: int = Field(ge=1)
    source: str = Field(default="", max_length=4096)
    zones: list[PlanZone] = Field(default_factory=list)
    keepout: list[PlanKeepout] = Field(default_factory=list)
    stop_index: list[Annotated[int, Field(ge=0)]] = Field(default_factory=list)


class PlanMessage(Message):
    """The plan the daemon patrols: waypoints in order, the path and the planner's metrics.

    Built by ``daemon.plans.plan_message`` alone; published on ``patrol/plan``, recorded on
    ``/plan`` and read back by the report with this model. The sensor and robot model let a
    reader recompute coverage from driven poses; ``waypoint_path_index[i]`` is the index in
    ``path_m`` where waypoint ``i`` is reached; ``metrics`` holds the finite
    ``PlanMetrics`` figures by name. ``zones`` is set for a plan made with zones only.
    ``warnings``: the messages of ``PatrolPlan.warnings`` (what makes the plan mislead).
    """

    robot_id: str
    plan_id: str
    map_sha256: str
    stamp_s: Stamp
    waypoints: list[PlanWaypoint]
    path_m: list[tuple[Finite, Finite]] = Field(default_factory=list)
    leg_times_s: list[NonNegative] = Field(default_factory=list)
    metrics: dict[str, Finite] = Field(default_factory=dict)
    sensor_fov_rad: NonNegative = 0.0
    sensor_range_m: NonNegative = 0.0
    robot_radius_m: NonNegative = 0.0
    v_lin_mps: NonNegative = 0.0
    v_ang_radps: NonNegative = 0.0
    waypoint_path_index: list[int] = Field(default_factory=list)
    notes: list[str] = Field(default_factory=list)
    warnings: list[str] = Field(default_factory=list)
    zones: PlanZones | None = None


class ZoneRevisit(BaseModel):
    """One zone's idleness now (``daemon.revisit.zones``; ``docs/revisit.md``).

    Over the zone's cells the plan sees (``cells``): ``idleness_s`` is the zone's robust worst
    idleness now (the ``revisit.zone_quantile`` quantile of now minus last seen over those
    cells), ``mean_idleness_s`` their mean, ``worst_idleness_s`` the same quantile of each
    cell's longest unseen stretch since the plan started (the measured counterpart of the
    planner's ``planned_worst_s``). ``overdue``: ``idleness_s`` is over the deadline (the
    ``zone_overdue/<name>`` alert is active, when zone alerts are on).
    """

    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)
    name: str = Field(min_length=1, max_length=64)
    deadline_s: NonNegative | None = None
    cells: int = Field(default=0, ge=0)
    idleness_s: NonNegative = 0.0
    mean_idleness_s: NonNegative = 0.0
    worst_idleness_s: NonNegative = 0.0
    planned_worst_s: NonNegative = 0.0
    overdue: bool = False


class RevisitReport(Message):
    """Idleness figures: ``waypoint_idleness_s[i]`` is now minus the last time waypoint i was seen.

    ``average_idleness_s`` / ``worst_idleness_s`` follow the patrolling literature: the
    time-average and the maximum of idleness over waypoints since the plan started.
    Cell figures are over the plan's seen cells; ``zones`` has one entry per zone of a zoned
    plan (empty otherwise).
    """

    robot_id: str
    plan_id: str
    stamp_s: Stamp
    planned_revisit_s: NonNegative
    deadline_s: NonNegative
    waypoint_idleness_s: list[NonNegative]
    current_idleness_s: NonNegative
    average_idleness_s: NonNegative
    worst_idleness_s: NonNegative
    cell_worst_idleness_s: NonNegative = 0.0
    cell_mean_idleness_s: NonNegative = 0.0
    cells_seen_fraction: Annotated[float, Field(ge=0.0, le=1.0)] = 0.0
    overdue_waypoints: list[int] = Field(default_factory=list)
    zones: list[ZoneRevisit] = Field(default_factory=list)


AlertKind = Literal[
    "waypoint_overdue",
    "zone_overdue",
    "goal_skipped",
    "bridge_lost",
    "bridge_conflict",
    "implausible_motion",
    "replan_failed",
    "map_rejected",
    "state_problem",
    "logging_degraded",
    "bad_input",
    "bridge_not_ready",
    "bridge_config",
    "clock_skew",
]
"""``bridge_not_ready``: the navigation refuses goals (Nav2's lifecycle nodes inactive);
``bridge_config``: the bridge and the robot disagree (distro, type hashes, frames, no
``/clock`` with ``use_sim_time``); ``clock_skew``: the robot's stamps are off the daemon's
clock (docs/daemon.md lists every kind)."""


class Alert(Message):
    """An alert raised (``active=True``) or cleared (``active=False``); ``alert_id`` pairs them."""

    robot_id: str
    alert_id: str
    kind: AlertKind
    active: bool
    stamp_s: Stamp
    message: str = Field(max_length=2048)
    waypoint_index: int | None = None


class PatrolEvent(Message):
    """Something that happened: a goal sent/reached/failed, a loop completed, a plan swapped."""

    robot_id: str
    stamp_s: Stamp
    kind: str
    message: str = Field(default="", max_length=2048)
    data: dict[str, Any] = Field(default_factory=dict)


# --- operators -> daemon ---------------------------------------------------------------
class MapUpload(Message):
    """A new map: the map_server YAML text and its image (base64 PGM or PNG)."""

    name: str = Field(min_length=1, max_length=64, pattern=r"^[A-Za-z0-9_\-.]+$")
    yaml_text: str = Field(max_length=16 * 1024)
    image_b64: str
    image_format: Literal["pgm", "png"]


class CommandReply(Message):
    ok: bool
    command: str
    state: str = ""
    message: str = ""
