"""Domain values of the Nav2 wire traffic: frozen dataclasses with units in their names.

These are what the codec (``codec.py``) encodes and decodes; nothing here knows CDR or
rosbags. Goal ids are the 16 raw bytes of a ``unique_identifier_msgs/UUID``; stamps keep the
wire's integer ``sec`` / ``nanosec`` so nothing is lost in a round trip.
"""

from __future__ import annotations

import math
import uuid
from dataclasses import dataclass, field
from enum import IntEnum

import numpy as np
from numpy.typing import NDArray

UUID_BYTES = 16
ZERO_UUID = bytes(UUID_BYTES)


def new_goal_id() -> bytes:
    """A fresh random goal id (UUID version 4); never reuse one for a re-send."""
    return uuid.uuid4().bytes


def goal_id_hex(goal_id: bytes) -> str:
    """The canonical text form of a goal id (``ros2 action`` prints it this way)."""
    return str(uuid.UUID(bytes=bytes(goal_id)))


class GoalStatusCode(IntEnum):
    """``action_msgs/msg/GoalStatus`` status values."""

    UNKNOWN = 0
    ACCEPTED = 1
    EXECUTING = 2
    CANCELING = 3
    SUCCEEDED = 4
    CANCELED = 5
    ABORTED = 6

    @property
    def terminal(self) -> bool:
        return self in (GoalStatusCode.SUCCEEDED, GoalStatusCode.CANCELED, GoalStatusCode.ABORTED)


class CancelCode(IntEnum):
    """``action_msgs/srv/CancelGoal`` response return codes."""

    NONE = 0
    REJECTED = 1
    UNKNOWN_GOAL_ID = 2
    GOAL_TERMINATED = 3


class Nav2ErrorCode(IntEnum):
    """NavigateToPose result error codes (Jazzy and later; ``NONE`` means no error)."""

    NONE = 0
    UNKNOWN = 9000
    FAILED_TO_LOAD_BEHAVIOR_TREE = 9001
    TF_ERROR = 9002
    TIMEOUT = 9003


@dataclass(frozen=True, slots=True, order=True)
class Stamp:
    """``builtin_interfaces/Time`` (or ``Duration``): whole seconds and nanoseconds."""

    sec: int = 0
    nanosec: int = 0

    @classmethod
    def from_s(cls, seconds: float) -> Stamp:
        """The stamp of ``seconds`` (rounded to the nanosecond; negative values clamp to 0)."""
        total_ns = max(0, round(seconds * 1e9))
        return cls(total_ns // 1_000_000_000, total_ns % 1_000_000_000)

    @classmethod
    def from_ns(cls, nanoseconds: int) -> Stamp:
        return cls(nanoseconds // 1_000_000_000, nanoseconds % 1_000_000_000)

    def to_s(self) -> float:
        return self.sec + self.nanosec * 1e-9

    def to_ns(self) -> int:
        return self.sec * 1_000_000_000 + self.nanosec

    @property
    def is_zero(self) -> bool:
        return self.sec == 0 and self.nanosec == 0


@dataclass(frozen=True, slots=True)
class Pose3:
    """A position [m] and orientation quaternion (geometry_msgs/Pose or a Transform)."""

    x_m: float = 0.0
    y_m: float = 0.0
    z_m: float = 0.0
    qx: float = 0.0
    qy: float = 0.0
    qz: float = 0.0
    qw: float = 1.0

    @classmethod
    def planar(cls, x_m: float, y_m: float, yaw_rad: float) -> Pose3:
        """A pose in the plane: heading ``yaw_rad`` about +z."""
        return cls(x_m, y_m, 0.0, 0.0, 0.0, math.sin(yaw_rad / 2.0), math.cos(yaw_rad / 2.0))

    @property
    def yaw_rad(self) -> float:
        """Heading about +z (REP-103), from the quaternion."""
        siny = 2.0 * (self.qw * self.qz + self.qx * self.qy)
        cosy = 1.0 - 2.0 * (self.qy * self.qy + self.qz * self.qz)
        return math.atan2(siny, cosy)

    def values(self) -> tuple[float, ...]:
        return (self.x_m, self.y_m, self.z_m, self.qx, self.qy, self.qz, self.qw)

    def compose(self, other: Pose3) -> Pose3:
        """``self * other``: ``other`` expressed in ``self``'s parent frame (planar-exact, 3-D)."""
        x, y, z, w = self.qx, self.qy, self.qz, self.qw
        ox, oy, oz, ow = other.qx, other.qy, other.qz, other.qw
        tx, ty, tz = _rotate((x, y, z, w), (other.x_m, other.y_m, other.z_m))
        return Pose3(
            self.x_m + tx,
            self.y_m + ty,
            self.z_m + tz,
            w * ox + x * ow + y * oz - z * oy,
            w * oy - x * oz + y * ow + z * ox,
            w * oz + x * oy - y * ox + z * ow,
            w * ow - x * ox - y * oy - z * oz,
        )

    def inverse(self) -> Pose3:
        """The transform back: ``p.compose(p.inverse())`` is the identity."""
        conj = (-self.qx, -self.qy, -self.qz, self.qw)
        tx, ty, tz = _rotate(conj, (self.x_m, self.y_m, self.z_m))
        return Pose3(-tx, -ty, -tz, *conj)


def _rotate(
    quaternion: tuple[float, float, float, float], vector: tuple[float, float, float]
) -> tuple[float, float, float]:
    x, y, z, w = quaternion
    vx, vy, vz = vector
    # v' = v + 2w (q x v) + 2 q x (q x v)
    cx, cy, cz = y * vz - z * vy, z * vx - x * vz, x * vy - y * vx
    ccx, ccy, ccz = y * cz - z * cy, z * cx - x * cz, x * cy - y * cx
    return (vx + 2 * (w * cx + ccx), vy + 2 * (w * cy + ccy), vz + 2 * (w * cz + ccz))


@dataclass(frozen=True, slots=True)
class PoseStamped:
    """``geometry_msgs/PoseStamped``: a pose in ``frame_id`` at ``stamp``."""

    pose: Pose3
    frame_id: str = "map"
    stamp: Stamp = field(default_factory=Stamp)


@dataclass(frozen=True, slots=True)
class GoalRequest:
    """A ``SendGoal`` request: the goal id, where to go, and the behaviour tree (empty: default)."""

    goal_id: bytes
    target: PoseStamped
    behavior_tree: str = ""


@dataclass(frozen=True, slots=True)
class SendGoalReply:
    """A ``SendGoal`` response: accepted or not, and the server's acceptance stamp."""

    accepted: bool
    stamp: Stamp = field(default_factory=Stamp)


@dataclass(frozen=True, slots=True)
class GoalResult:
    """A ``GetResult`` response.

    ``error_code`` / ``error_msg`` exist on Jazzy and later; on Humble they are ``None`` (the
    result is ``std_msgs/Empty``). A server that does not know the goal id (never seen, or its
    result expired) answers ``status=UNKNOWN``.
    """

    status: GoalStatusCode
    error_code: int | None = None
    error_msg: str | None = None


@dataclass(frozen=True, slots=True)
class Feedback:
    """A ``NavigateToPose`` feedback message of goal ``goal_id``."""

    goal_id: bytes
    current_pose: PoseStamped
    navigation_time_s: float = 0.0
    estimated_time_remaining_s: float = 0.0
    number_of_recoveries: int = 0
    distance_remaining_m: float = 0.0


@dataclass(frozen=True, slots=True)
class GoalInfo:
    """``action_msgs/GoalInfo``: a goal id and its acceptance stamp."""

    goal_id: bytes
    stamp: Stamp = field(default_factory=Stamp)


@dataclass(frozen=True, slots=True)
class GoalStatusEntry:
    """One entry of ``action_msgs/GoalStatusArray``."""

    goal_id: bytes
    stamp: Stamp
    status: GoalStatusCode


@dataclass(frozen=True, slots=True)
class CancelReply:
    """A ``CancelGoal`` response: a return code and the goals now canceling."""

    return_code: CancelCode
    goals_canceling: tuple[GoalInfo, ...] = ()


@dataclass(frozen=True, slots=True)
class PoseWithCovarianceStamped:
    """``geometry_msgs/PoseWithCovarianceStamped`` (e.g. ``/amcl_pose``); 36 covariance terms."""

    pose: PoseStamped
    covariance: tuple[float, ...] = (0.0,) * 36


@dataclass(frozen=True, slots=True)
class TransformStamped:
    """``geometry_msgs/TransformStamped``: ``child_frame`` expressed in ``parent_frame``."""

    parent_frame: str
    child_frame: str
    transform: Pose3
    stamp: Stamp = field(default_factory=Stamp)


@dataclass(frozen=True, slots=True, eq=False)
class GridMessage:
    """``nav_msgs/OccupancyGrid``.

    ``data`` is ``int8`` of shape ``(height, width)`` in ROS order: row 0 is the *bottom*
    (the row at the origin), values -1 (unknown) and 0..100 (occupancy probability in %).
    ``origin`` is the pose of cell (0, 0)'s lower-left corner in ``frame_id``.
    """

    data: NDArray[np.int8]
    resolution_m: float
    origin: Pose3 = field(default_factory=Pose3)
    frame_id: str = "map"
    stamp: Stamp = field(default_factory=Stamp)
    map_load_time: Stamp = field(default_factory=Stamp)

    @property
    def width(self) -> int:
        return int(self.data.shape[1])

    @property
    def height(self) -> int:
        return int(self.data.shape[0])
