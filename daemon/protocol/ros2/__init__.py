"""The ROS 2 wire contract for Nav2 over Zenoh (no ROS installation needed).

* ``definitions``: our text of the nav2_msgs / action wrapper definitions, the rosbags
  typestore of each distro (``Distro``: humble, jazzy, kilted).
* ``messages``: the domain values (``PoseStamped``, ``Feedback``, ``GoalResult``, ...).
* ``codec``: ``encode_*`` / ``decode_*`` CDR functions; strict decoding with typed
  ``CdrError`` reasons, ``DistroMismatchError`` for a Humble/Jazzy result layout mix-up.
* ``decoder``: ``CdrDecoder``, the never-raising decoder counting rejections by reason.
* ``keys``: keys and liveliness tokens of both deployments (``Nav2Wire``, ``Flavour``).
* ``attachment``: rmw_zenoh attachments (sequence number, timestamp, GID) and GIDs.
* ``maps``: ``GridMessage`` <-> the planner's ``OccupancyGrid``.

``sim`` may import this package (it is part of ``daemon.protocol``).
"""

from fare_patrol.daemon.protocol.ros2.attachment import (
    Attachment,
    AttachmentError,
    DuplicateFilter,
    SequenceCounter,
    gid_of,
    parse_attachment,
)
from fare_patrol.daemon.protocol.ros2.codec import CdrError, DistroMismatchError
from fare_patrol.daemon.protocol.ros2.decoder import CdrDecoder
from fare_patrol.daemon.protocol.ros2.definitions import Distro
from fare_patrol.daemon.protocol.ros2.keys import Endpoint, EntityKind, Flavour, Nav2Wire
from fare_patrol.daemon.protocol.ros2.messages import (
    CancelCode,
    CancelReply,
    Feedback,
    GoalInfo,
    GoalRequest,
    GoalResult,
    GoalStatusCode,
    GoalStatusEntry,
    GridMessage,
    Nav2ErrorCode,
    Pose3,
    PoseStamped,
    PoseWithCovarianceStamped,
    SendGoalReply,
    Stamp,
    TransformStamped,
    new_goal_id,
)

__all__ = [
    "Attachment",
    "AttachmentError",
    "CancelCode",
    "CancelReply",
    "CdrDecoder",
    "CdrError",
    "Distro",
    "DistroMismatchError",
    "DuplicateFilter",
    "Endpoint",
    "EntityKind",
    "Feedback",
    "Flavour",
    "GoalInfo",
    "GoalRequest",
    "GoalResult",
    "GoalStatusCode",
    "GoalStatusEntry",
    "GridMessage",
    "Nav2ErrorCode",
    "Nav2Wire",
    "Pose3",
    "PoseStamped",
    "PoseWithCovarianceStamped",
    "SendGoalReply",
    "SequenceCounter",
    "Stamp",
    "TransformStamped",
    "gid_of",
    "new_goal_id",
    "parse_attachment",
]
