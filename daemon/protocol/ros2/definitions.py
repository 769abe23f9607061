"""The ROS 2 interface definitions fare-patrol speaks, as ``.msg`` text, and their typestores.

The standard packages (builtin_interfaces, std_msgs, geometry_msgs, nav_msgs, tf2_msgs,
rosgraph_msgs, action_msgs, unique_identifier_msgs, service_msgs) come from rosbags'
typestore of the distro. What rosbags does not ship is written here, in our own words, from
the field lists of the upstream definitions (ros-navigation/navigation2 ``nav2_msgs/action/
NavigateToPose.action`` on the humble, jazzy and kilted branches; rosidl's action and service
wrappers, ``rosidl_parser/definition.py``):

* ``NavigateToPose_Goal / _Result / _Feedback`` — the three parts of the ``.action``. The
  result differs: Humble ``std_msgs/Empty result``; Jazzy and Kilted ``uint16 error_code``,
  ``string error_msg`` (constants do not change the wire or the type hash).
* The action wrappers: ``_SendGoal_Request {UUID goal_id; Goal goal}``, ``_SendGoal_Response
  {bool accepted; Time stamp}``, ``_GetResult_Request {UUID goal_id}``, ``_GetResult_Response
  {int8 status; Result result}``, ``_FeedbackMessage {UUID goal_id; Feedback feedback}``.
* ``action_msgs/srv/CancelGoal_Request {GoalInfo goal_info}`` and ``_Response {int8
  return_code; GoalInfo[] goals_canceling}``.
* For the RIHS01 hashes of services (rmw_zenoh keys, Jazzy and later): the service type
  ``{X_Request request_message; X_Response response_message; X_Event event_message}`` and
  ``X_Event {service_msgs/ServiceEventInfo info; X_Request[<=1] request; X_Response[<=1]
  response}``, as rosidl generates them.

``typestore(distro)`` returns one cached, fully registered ``rosbags`` store per distro.
"""

from __future__ import annotations

import threading
from enum import StrEnum
from typing import Any

from rosbags.interfaces import Nodetype
from rosbags.typesys import Stores, get_types_from_msg, get_typestore
from rosbags.typesys.store import Typestore


class Distro(StrEnum):
    """ROS 2 distributions whose Nav2 wire layout fare-patrol knows."""

    HUMBLE = "humble"
    JAZZY = "jazzy"
    KILTED = "kilted"

    @property
    def has_error_code(self) -> bool:
        """Jazzy and later: NavigateToPose results carry ``error_code`` and ``error_msg``."""
        return self is not Distro.HUMBLE

    @property
    def has_type_hash(self) -> bool:
        """Jazzy and later: rmw_zenoh keys carry a RIHS01 type hash (Humble: a constant)."""
        return self is not Distro.HUMBLE


_STORES = {
    Distro.HUMBLE: Stores.ROS2_HUMBLE,
    Distro.JAZZY: Stores.ROS2_JAZZY,
    Distro.KILTED: Stores.ROS2_KILTED,
}

NAV2_ACTION = "nav2_msgs/action/NavigateToPose"
"""The ROS type of the action (``ros2 action info`` shows it)."""
CANCEL_GOAL = "action_msgs/srv/CancelGoal"
GOAL_STATUS_ARRAY = "action_msgs/msg/GoalStatusArray"
POSE_STAMPED = "geometry_msgs/msg/PoseStamped"
POSE_WITH_COVARIANCE_STAMPED = "geometry_msgs/msg/PoseWithCovarianceStamped"
TF_MESSAGE = "tf2_msgs/msg/TFMessage"
OCCUPANCY_GRID = "nav_msgs/msg/OccupancyGrid"
CLOCK = "rosgraph_msgs/msg/Clock"

SEND_GOAL = f"{NAV2_ACTION}_SendGoal"
GET_RESULT = f"{NAV2_ACTION}_GetResult"
FEEDBACK_MESSAGE = f"{NAV2_ACTION}_FeedbackMessage"

# --- our text of the definitions (field lists are the upstream facts) -----------------------
_GOAL = """\
geometry_msgs/PoseStamped pose
string behavior_tree
"""
_RESULT_HUMBLE = """\
std_msgs/Empty result
"""
_RESULT_JAZZY = """\
uint16 NONE=0
uint16 error_code
string error_msg
"""
_FEEDBACK = """\
geometry_msgs/PoseStamped current_pose
builtin_interfaces/Duration navigation_time
builtin_interfaces/Duration estimated_time_remaining
int16 number_of_recoveries
float32 distance_remaining
"""
_WRAPPERS = {
    "_SendGoal_Request": f"unique_identifier_msgs/UUID goal_id\n{NAV2_ACTION}_Goal goal\n",
    "_SendGoal_Response": "bool accepted\nbuiltin_interfaces/Time stamp\n",
    "_GetResult_Request": "unique_identifier_msgs/UUID goal_id\n",
    "_GetResult_Response": f"int8 status\n{NAV2_ACTION}_Result result\n",
    "_FeedbackMessage": f"unique_identifier_msgs/UUID goal_id\n{NAV2_ACTION}_Feedback feedback\n",
}
_CANCEL = {
    "_Request": "action_msgs/GoalInfo goal_info\n",
    "_Response": (
        "int8 ERROR_NONE=0\nint8 ERROR_REJECTED=1\nint8 ERROR_UNKNOWN_GOAL_ID=2\n"
        "int8 ERROR_GOAL_TERMINATED=3\nint8 return_code\naction_msgs/GoalInfo[] goals_canceling\n"
    ),
}
SERVICES = (SEND_GOAL, GET_RESULT, CANCEL_GOAL)
"""The services of the action (send_goal, get_result, cancel_goal), by ROS type."""


def _service_texts(service: str) -> dict[str, str]:
    """The service type and its event type, for hashing (rosidl's generated structures)."""
    return {
        service: (
            f"{service}_Request request_message\n{service}_Response response_message\n"
            f"{service}_Event event_message\n"
        ),
        f"{service}_Event": (
            f"service_msgs/ServiceEventInfo info\n{service}_Request[<=1] request\n"
            f"{service}_Response[<=1] response\n"
        ),
    }


def definitions(distro: Distro) -> dict[str, str]:
    """Our ``.msg`` text of every non-standard type, by full ROS type name."""
    texts = {
        f"{NAV2_ACTION}_Goal": _GOAL,
        f"{NAV2_ACTION}_Result": _RESULT_JAZZY if distro.has_error_code else _RESULT_HUMBLE,
        f"{NAV2_ACTION}_Feedback": _FEEDBACK,
    }
    texts.update({f"{NAV2_ACTION}{suffix}": text for suffix, text in _WRAPPERS.items()})
    texts.update({f"{CANCEL_GOAL}{suffix}": text for suffix, text in _CANCEL.items()})
    if distro.has_type_hash:  # service_msgs exists from Iron on
        for service in SERVICES:
            texts.update(_service_texts(service))
    return texts


MAX_SEQUENCE_LENGTH = 1 << 26
"""Longest CDR sequence accepted (64 Mi elements: a 8000 x 8000 grid fits)."""

_lock = threading.Lock()
_cache: dict[Distro, Typestore] = {}


def typestore(distro: Distro) -> Typestore:
    """The rosbags typestore of ``distro`` with our definitions registered (cached)."""
    with _lock:
        store = _cache.get(distro)
        if store is None:
            store = get_typestore(_STORES[distro])
            store.max_sequence_length = MAX_SEQUENCE_LENGTH
            types = {}
            for name, text in definitions(distro).items():
                types.update(get_types_from_msg(text, name))
            store.register(types)
            _cache[distro] = store
        return store


def hash_store(distro: Distro) -> Typestore:
    """A copy of ``typestore(distro)``'s definitions for RIHS01 hashing only.

    rosbags keeps ``service_msgs/ServiceEventInfo.client_gid`` as ``char[16]``; rosidl maps a
    ``.msg`` ``char`` to ``uint8``, and the type hash is computed from that, so the copy says
    ``uint8[16]``.
    """
    base = typestore(distro)
    store = Typestore()
    store.fielddefs.update(
        {_ros_name(name): _renamed(defs) for name, defs in base.fielddefs.items()}
    )
    info = "service_msgs/msg/ServiceEventInfo"
    if info in store.fielddefs:
        consts, fields = store.fielddefs[info]
        fixed = [
            (name, (Nodetype.ARRAY, ((Nodetype.BASE, ("uint8", 0)), 16)))
            if name == "client_gid"
            else (name, desc)
            for name, desc in fields
        ]
        store.fielddefs[info] = (consts, fixed)  # type: ignore[assignment]
    return store


def store_name(ros_type: str) -> str:
    """The name rosbags registers ``ros_type`` under (it inserts ``msg/`` after ``srv/``)."""
    package, kind, name = ros_type.split("/", 2)
    return f"{package}/srv/msg/{name}" if kind == "srv" else ros_type


def _ros_name(name: str) -> str:
    return name.replace("/srv/msg/", "/srv/")


def _renamed(defs: Any) -> Any:
    """A fielddef with every nested type name back in ROS form (for the hash's type names)."""
    if isinstance(defs, str):
        return _ros_name(defs)
    if isinstance(defs, tuple | list):
        renamed = [_renamed(item) for item in defs]
        return type(defs)(renamed) if isinstance(defs, list) else tuple(renamed)
    return defs
