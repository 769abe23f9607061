"""CDR encoding and strict decoding of the Nav2 payloads, over rosbags' typestores.

Every payload is a CDR body behind the 4-byte encapsulation header: ``00 01 00 00`` (little
endian, what ROS 2 sends) or ``00 00 00 00`` (big endian, accepted on input). ``encode_*``
functions return bytes; ``decode_*`` functions return a ``messages`` value or raise a
``CdrError`` whose ``reason`` names what is wrong:

* ``too_short`` — fewer than 4 bytes; ``bad_header`` — not a plain CDR encapsulation;
* ``truncated`` — the body ends inside a field (or a length points past the end);
* ``wrong_layout`` — bytes left over after the type (more than 3 zero padding bytes);
* ``distro_mismatch`` — a ``GetResult`` response in the other distro's layout
  (``DistroMismatchError``; Humble's result is ``std_msgs/Empty``, Jazzy's ``error_code`` +
  ``error_msg``): the consumed length does not match the payload in the configured layout
  and does in the other, so it is reported as one clear error, never misread;
* ``not_finite`` — NaN or infinite coordinates; ``invalid`` — anything else (bad UTF-8,
  a zero quaternion, a wrong-sized id).

Never-raising use goes through ``decoder.CdrDecoder``.
"""

from __future__ import annotations

import functools
import math
import struct
from collections.abc import Iterable, Sequence
from typing import Any

import numpy as np
from rosbags.serde import SerdeError

from fare_patrol.daemon.protocol.ros2 import definitions as defs
from fare_patrol.daemon.protocol.ros2.definitions import Distro, store_name, typestore
from fare_patrol.daemon.protocol.ros2.messages import (
    UUID_BYTES,
    CancelCode,
    CancelReply,
    Feedback,
    GoalInfo,
    GoalRequest,
    GoalResult,
    GoalStatusCode,
    GoalStatusEntry,
    GridMessage,
    Pose3,
    PoseStamped,
    PoseWithCovarianceStamped,
    SendGoalReply,
    Stamp,
    TransformStamped,
)

CDR_LE_HEADER = b"\x00\x01\x00\x00"
_MAX_PADDING = 3


class CdrError(ValueError):
    """A payload that is not the expected CDR message; ``reason`` is one word (see module)."""

    def __init__(self, reason: str, type_name: str, detail: str) -> None:
        self.reason = reason
        self.type_name = type_name
        self.detail = " ".join(detail.split())[:240]
        super().__init__(f"{type_name}: {reason}: {self.detail}")


class DistroMismatchError(CdrError):
    """The payload has the layout of ``actual`` while the bridge is configured for another."""

    def __init__(self, type_name: str, configured: Distro, actual: Distro) -> None:
        self.configured = configured
        self.actual = actual
        layout = "error_code + error_msg" if actual.has_error_code else "std_msgs/Empty"
        super().__init__(
            "distro_mismatch",
            type_name,
            f"configured distro is {configured.value} but the server sends the "
            f"{actual.value} result layout ({layout}); set distro: {actual.value}",
        )


# --- the two primitives --------------------------------------------------------------------
def _encode(distro: Distro, ros_type: str, message: object) -> bytes:
    store = typestore(distro)
    return bytes(store.serialize_cdr(message, store_name(ros_type), little_endian=True))


def _decode(distro: Distro, ros_type: str, payload: bytes | bytearray | memoryview) -> Any:
    """Deserialize strictly: the type must consume the whole body (up to 3 zero pad bytes)."""
    raw = memoryview(payload)
    if len(raw) < 4:
        raise CdrError("too_short", ros_type, f"{len(raw)} bytes, a CDR payload has >= 4")
    if raw[0] != 0 or raw[1] > 1:
        raise CdrError("bad_header", ros_type, f"encapsulation {bytes(raw[:4]).hex(' ')}")
    store = typestore(distro)
    msgdef = store.get_msgdef(store_name(ros_type))
    deserialize = msgdef.deserialize_cdr_le if raw[1] else msgdef.deserialize_cdr_be
    body = raw[4:]
    try:
        message, consumed = deserialize(body, 0, msgdef.cls, store)
    except (struct.error, IndexError) as error:
        raise CdrError("truncated", ros_type, f"{len(raw)} bytes: {error}") from None
    except SerdeError as error:
        raise CdrError("truncated", ros_type, str(error)) from None
    except (UnicodeDecodeError, ValueError, TypeError) as error:
        raise CdrError("invalid", ros_type, f"{type(error).__name__}: {error}") from None
    left = len(body) - consumed
    if left < 0:
        raise CdrError("truncated", ros_type, f"needs {consumed} body bytes, has {len(body)}")
    if left > _MAX_PADDING or any(body[consumed:]):
        raise CdrError(
            "wrong_layout", ros_type, f"{left} bytes left over after {consumed} of {len(body)}"
        )
    return message


@functools.cache
def _types(distro: Distro) -> Any:
    """Attribute access to rosbags' message classes: ``_types(d).geometry_msgs__msg__Pose``."""
    return _TypeNamespace(distro)


class _TypeNamespace:
    """Resolves ``pkg__kind__Name`` once, then serves it as a plain attribute."""

    def __init__(self, distro: Distro) -> None:
        self._types = typestore(distro).types

    def __getattr__(self, name: str) -> Any:
        cls = self._types[name.replace("__", "/")]
        setattr(self, name, cls)  # later lookups skip __getattr__
        return cls


# --- building blocks -----------------------------------------------------------------------
def _time(distro: Distro, stamp: Stamp) -> Any:
    return _types(distro).builtin_interfaces__msg__Time(sec=stamp.sec, nanosec=stamp.nanosec)


def _duration(distro: Distro, seconds: float) -> Any:
    stamp = Stamp.from_s(seconds)
    return _types(distro).builtin_interfaces__msg__Duration(sec=stamp.sec, nanosec=stamp.nanosec)


def _stamp(value: Any) -> Stamp:
    return Stamp(int(value.sec), int(value.nanosec))


def _uuid(distro: Distro, goal_id: bytes) -> Any:
    if len(goal_id) != UUID_BYTES:
        raise ValueError(f"a goal id is {UUID_BYTES} bytes, got {len(goal_id)}")
    return _types(distro).unique_identifier_msgs__msg__UUID(
        uuid=np.frombuffer(bytes(goal_id), dtype=np.uint8)  # read-only is fine to serialise
    )


def _goal_id(value: Any) -> bytes:
    return bytes(np.asarray(value.uuid, dtype=np.uint8).tobytes())


def _pose(distro: Distro, pose: Pose3) -> Any:
    t = _types(distro)
    return t.geometry_msgs__msg__Pose(
        position=t.geometry_msgs__msg__Point(x=pose.x_m, y=pose.y_m, z=pose.z_m),
        orientation=t.geometry_msgs__msg__Quaternion(x=pose.qx, y=pose.qy, z=pose.qz, w=pose.qw),
    )


def _header(distro: Distro, frame_id: str, stamp: Stamp) -> Any:
    return _types(distro).std_msgs__msg__Header(stamp=_time(distro, stamp), frame_id=frame_id)


def _pose_stamped(distro: Distro, pose: PoseStamped) -> Any:
    return _types(distro).geometry_msgs__msg__PoseStamped(
        header=_header(distro, pose.frame_id, pose.stamp), pose=_pose(distro, pose.pose)
    )


def _checked_pose(ros_type: str, position: Any, orientation: Any) -> Pose3:
    pose = Pose3(
        float(position.x),
        float(position.y),
        float(position.z),
        float(orientation.x),
        float(orientation.y),
        float(orientation.z),
        float(orientation.w),
    )
    _check_finite(ros_type, pose.values())
    if pose.qx == pose.qy == pose.qz == pose.qw == 0.0:
        raise CdrError("invalid", ros_type, "orientation quaternion is all zeros")
    return pose


def _check_finite(ros_type: str, values: Iterable[float]) -> None:
    if not all(math.isfinite(value) for value in values):
        raise CdrError("not_finite", ros_type, "NaN or infinite value")


def _from_pose_stamped(ros_type: str, value: Any) -> PoseStamped:
    pose = _checked_pose(ros_type, value.pose.position, value.pose.orientation)
    return PoseStamped(pose, str(value.header.frame_id), _stamp(value.header.stamp))


# --- NavigateToPose action -----------------------------------------------------------------
def encode_send_goal(
    distro: Distro, goal_id: bytes, target: PoseStamped, behavior_tree: str = ""
) -> bytes:
    """A ``SendGoal`` request for ``goal_id`` (a fresh id per send) to ``target``."""
    t = _types(distro)
    goal = t.nav2_msgs__action__NavigateToPose_Goal(
        pose=_pose_stamped(distro, target), behavior_tree=behavior_tree
    )
    message = t.nav2_msgs__action__NavigateToPose_SendGoal_Request(
        goal_id=_uuid(distro, goal_id), goal=goal
    )
    return _encode(distro, f"{defs.SEND_GOAL}_Request", message)


def decode_send_goal(distro: Distro, payload: bytes) -> GoalRequest:
    ros_type = f"{defs.SEND_GOAL}_Request"
    message = _decode(distro, ros_type, payload)
    return GoalRequest(
        _goal_id(message.goal_id),
        _from_pose_stamped(ros_type, message.goal.pose),
        str(message.goal.behavior_tree),
    )


def encode_send_goal_reply(distro: Distro, reply: SendGoalReply) -> bytes:
    message = _types(distro).nav2_msgs__action__NavigateToPose_SendGoal_Response(
        accepted=reply.accepted, stamp=_time(distro, reply.stamp)
    )
    return _encode(distro, f"{defs.SEND_GOAL}_Response", message)


def decode_send_goal_reply(distro: Distro, payload: bytes) -> SendGoalReply:
    message = _decode(distro, f"{defs.SEND_GOAL}_Response", payload)
    return SendGoalReply(bool(message.accepted), _stamp(message.stamp))


def encode_get_result(distro: Distro, goal_id: bytes) -> bytes:
    """A ``GetResult`` request (re-query with the same id when a wait times out)."""
    message = _types(distro).nav2_msgs__action__NavigateToPose_GetResult_Request(
        goal_id=_uuid(distro, goal_id)
    )
    return _encode(distro, f"{defs.GET_RESULT}_Request", message)


def decode_get_result(distro: Distro, payload: bytes) -> bytes:
    """The goal id of a ``GetResult`` request."""
    return _goal_id(_decode(distro, f"{defs.GET_RESULT}_Request", payload).goal_id)


def encode_result(distro: Distro, result: GoalResult) -> bytes:
    """A ``GetResult`` response in ``distro``'s layout (Humble drops error code and message)."""
    t = _types(distro)
    if distro.has_error_code:
        body = t.nav2_msgs__action__NavigateToPose_Result(
            error_code=int(result.error_code or 0), error_msg=result.error_msg or ""
        )
    else:
        empty = t.std_msgs__msg__Empty(structure_needs_at_least_one_member=0)
        body = t.nav2_msgs__action__NavigateToPose_Result(result=empty)
    message = t.nav2_msgs__action__NavigateToPose_GetResult_Response(
        status=int(result.status), result=body
    )
    return _encode(distro, f"{defs.GET_RESULT}_Response", message)


def decode_result(distro: Distro, payload: bytes) -> GoalResult:
    """A ``GetResult`` response; ``DistroMismatchError`` when it has the other layout."""
    ros_type = f"{defs.GET_RESULT}_Response"
    try:
        message = _decode(distro, ros_type, payload)
    except CdrError as error:
        if error.reason not in ("truncated", "wrong_layout"):
            raise
        other = Distro.HUMBLE if distro.has_error_code else Distro.JAZZY
        try:
            _decode(other, ros_type, payload)
        except CdrError:
            raise error from None
        raise DistroMismatchError(ros_type, distro, other) from None
    status = _status_code(ros_type, message.status)
    if not distro.has_error_code:
        return GoalResult(status)
    return GoalResult(status, int(message.result.error_code), str(message.result.error_msg))


def _status_code(ros_type: str, value: int) -> GoalStatusCode:
    try:
        return GoalStatusCode(int(value))
    except ValueError:
        raise CdrError("invalid", ros_type, f"status {value} is not a GoalStatus") from None


def encode_feedback(distro: Distro, feedback: Feedback) -> bytes:
    t = _types(distro)
    body = t.nav2_msgs__action__NavigateToPose_Feedback(
        current_pose=_pose_stamped(distro, feedback.current_pose),
        navigation_time=_duration(distro, feedback.navigation_time_s),
        estimated_time_remaining=_duration(distro, feedback.estimated_time_remaining_s),
        number_of_recoveries=feedback.number_of_recoveries,
        distance_remaining=feedback.distance_remaining_m,
    )
    message = t.nav2_msgs__action__NavigateToPose_FeedbackMessage(
        goal_id=_uuid(distro, feedback.goal_id), feedback=body
    )
    return _encode(distro, defs.FEEDBACK_MESSAGE, message)


def decode_feedback(distro: Distro, payload: bytes) -> Feedback:
    message = _decode(distro, defs.FEEDBACK_MESSAGE, payload)
    body = message.feedback
    distance = float(body.distance_remaining)
    _check_finite(defs.FEEDBACK_MESSAGE, (distance,))
    return Feedback(
        _goal_id(message.goal_id),
        _from_pose_stamped(defs.FEEDBACK_MESSAGE, body.current_pose),
        _stamp(body.navigation_time).to_s(),
        _stamp(body.estimated_time_remaining).to_s(),
        int(body.number_of_recoveries),
        distance,
    )


# --- action_msgs ---------------------------------------------------------------------------
def _goal_info(distro: Distro, info: GoalInfo) -> Any:
    return _types(distro).action_msgs__msg__GoalInfo(
        goal_id=_uuid(distro, info.goal_id), stamp=_time(distro, info.stamp)
    )


def _from_goal_info(value: Any) -> GoalInfo:
    return GoalInfo(_goal_id(value.goal_id), _stamp(value.stamp))


def encode_cancel(distro: Distro, info: GoalInfo) -> bytes:
    """A ``CancelGoal`` request: zero id + zero stamp cancels every goal (ROS semantics)."""
    message = _types(distro).action_msgs__srv__msg__CancelGoal_Request(
        goal_info=_goal_info(distro, info)
    )
    return _encode(distro, f"{defs.CANCEL_GOAL}_Request", message)


def decode_cancel(distro: Distro, payload: bytes) -> GoalInfo:
    return _from_goal_info(_decode(distro, f"{defs.CANCEL_GOAL}_Request", payload).goal_info)


def encode_cancel_reply(distro: Distro, reply: CancelReply) -> bytes:
    message = _types(distro).action_msgs__srv__msg__CancelGoal_Response(
        return_code=int(reply.return_code),
        goals_canceling=[_goal_info(distro, info) for info in reply.goals_canceling],
    )
    return _encode(distro, f"{defs.CANCEL_GOAL}_Response", message)


def decode_cancel_reply(distro: Distro, payload: bytes) -> CancelReply:
    ros_type = f"{defs.CANCEL_GOAL}_Response"
    message = _decode(distro, ros_type, payload)
    try:
        code = CancelCode(int(message.return_code))
    except ValueError:
        raise CdrError("invalid", ros_type, f"return_code {message.return_code}") from None
    return CancelReply(code, tuple(_from_goal_info(info) for info in message.goals_canceling))


def encode_status_array(distro: Distro, entries: Sequence[GoalStatusEntry]) -> bytes:
    t = _types(distro)
    message = t.action_msgs__msg__GoalStatusArray(
        status_list=[
            t.action_msgs__msg__GoalStatus(
                goal_info=_goal_info(distro, GoalInfo(entry.goal_id, entry.stamp)),
                status=int(entry.status),
            )
            for entry in entries
        ]
    )
    return _encode(distro, defs.GOAL_STATUS_ARRAY, message)


def decode_status_array(distro: Distro, payload: bytes) -> tuple[GoalStatusEntry, ...]:
    message = _decode(distro, defs.GOAL_STATUS_ARRAY, payload)
    entries = []
    for item in message.status_list:
        info = _from_goal_info(item.goal_info)
        status = _status_code(defs.GOAL_STATUS_ARRAY, item.status)
        entries.append(GoalStatusEntry(info.goal_id, info.stamp, status))
    return tuple(entries)


# --- topics --------------------------------------------------------------------------------
def encode_pose_with_covariance(distro: Distro, message: PoseWithCovarianceStamped) -> bytes:
    if len(message.covariance) != 36:
        raise ValueError(f"covariance has 36 terms, got {len(message.covariance)}")
    t = _types(distro)
    value = t.geometry_msgs__msg__PoseWithCovarianceStamped(
        header=_header(distro, message.pose.frame_id, message.pose.stamp),
        pose=t.geometry_msgs__msg__PoseWithCovariance(
            pose=_pose(distro, message.pose.pose),
            covariance=np.asarray(message.covariance, dtype=np.float64),
        ),
    )
    return _encode(distro, defs.POSE_WITH_COVARIANCE_STAMPED, value)


def decode_pose_with_covariance(distro: Distro, payload: bytes) -> PoseWithCovarianceStamped:
    ros_type = defs.POSE_WITH_COVARIANCE_STAMPED
    value = _decode(distro, ros_type, payload)
    pose = _checked_pose(ros_type, value.pose.pose.position, value.pose.pose.orientation)
    covariance = tuple(float(term) for term in value.pose.covariance)
    _check_finite(ros_type, covariance)
    stamped = PoseStamped(pose, str(value.header.frame_id), _stamp(value.header.stamp))
    return PoseWithCovarianceStamped(stamped, covariance)


def encode_tf(distro: Distro, transforms: Sequence[TransformStamped]) -> bytes:
    t = _types(distro)
    items = [
        t.geometry_msgs__msg__TransformStamped(
            header=_header(distro, item.parent_frame, item.stamp),
            child_frame_id=item.child_frame,
            transform=t.geometry_msgs__msg__Transform(
                translation=t.geometry_msgs__msg__Vector3(
                    x=item.transform.x_m, y=item.transform.y_m, z=item.transform.z_m
                ),
                rotation=t.geometry_msgs__msg__Quaternion(
                    x=item.transform.qx,
                    y=item.transform.qy,
                    z=item.transform.qz,
                    w=item.transform.qw,
                ),
            ),
        )
        for item in transforms
    ]
    return _encode(distro, defs.TF_MESSAGE, t.tf2_msgs__msg__TFMessage(transforms=items))


def decode_tf(distro: Distro, payload: bytes) -> tuple[TransformStamped, ...]:
    value = _decode(distro, defs.TF_MESSAGE, payload)
    items = []
    for item in value.transforms:
        pose = _checked_pose(defs.TF_MESSAGE, item.transform.translation, item.transform.rotation)
        items.append(
            TransformStamped(
                str(item.header.frame_id),
                str(item.child_frame_id),
                pose,
                _stamp(item.header.stamp),
            )
        )
    return tuple(items)


def encode_grid(distro: Distro, grid: GridMessage) -> bytes:
    t = _types(distro)
    data = np.ascontiguousarray(grid.data, dtype=np.int8)
    if data.ndim != 2:
        raise ValueError(f"grid data must be 2-D (height, width), got shape {data.shape}")
    value = t.nav_msgs__msg__OccupancyGrid(
        header=_header(distro, grid.frame_id, grid.stamp),
        info=t.nav_msgs__msg__MapMetaData(
            map_load_time=_time(distro, grid.map_load_time),
            resolution=grid.resolution_m,
            width=data.shape[1],
            height=data.shape[0],
            origin=_pose(distro, grid.origin),
        ),
        data=data.reshape(-1),
    )
    return _encode(distro, defs.OCCUPANCY_GRID, value)


def decode_grid(distro: Distro, payload: bytes) -> GridMessage:
    """An OccupancyGrid; its data must hold exactly ``width * height`` cells of -1..100."""
    ros_type = defs.OCCUPANCY_GRID
    value = _decode(distro, ros_type, payload)
    info = value.info
    width, height = int(info.width), int(info.height)
    data = np.asarray(value.data, dtype=np.int8)
    if data.size != width * height:
        raise CdrError(
            "invalid", ros_type, f"data has {data.size} cells, width x height = {width * height}"
        )
    resolution = float(info.resolution)
    _check_finite(ros_type, (resolution,))
    if resolution <= 0.0:
        raise CdrError("invalid", ros_type, f"resolution {resolution} must be > 0")
    if data.size and (int(data.min()) < -1 or int(data.max()) > 100):
        raise CdrError("invalid", ros_type, "cell values must be -1 or 0..100")
    origin = _checked_pose(ros_type, info.origin.position, info.origin.orientation)
    return GridMessage(
        data.reshape(height, width),
        resolution,
        origin,
        str(value.header.frame_id),
        _stamp(value.header.stamp),
        _stamp(info.map_load_time),
    )


def encode_clock(distro: Distro, stamp: Stamp) -> bytes:
    message = _types(distro).rosgraph_msgs__msg__Clock(clock=_time(distro, stamp))
    return _encode(distro, defs.CLOCK, message)


def decode_clock(distro: Distro, payload: bytes) -> Stamp:
    return _stamp(_decode(distro, defs.CLOCK, payload).clock)
