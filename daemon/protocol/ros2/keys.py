"""Zenoh keys and liveliness tokens of a Nav2 action server, in both deployments.

**zenoh-bridge-ros2dds** (eclipse-zenoh/zenoh-plugin-ros2dds, ``ros2_utils.rs``,
``route_action_srv.rs``, ``liveliness_mgt.rs``): a ROS name becomes a key by dropping its
leading ``/`` and prefixing the bridge's ``namespace``; no type, no domain id. An action is
``<p>/_action/send_goal|cancel_goal|get_result`` (queryables) and ``<p>/_action/feedback|
status`` (publications). The bridge announces the route with the liveliness token
``@/<bridge zid>/@ros2_lv/AS/<p with / as §>/<ROS type with / as §>``.

**rmw_zenoh** (ros2/rmw_zenoh, ``liveliness_utils.cpp``): ``<domain>/<ROS name w/o leading
/>/<DDS type>/<type hash>``, the DDS type ``pkg::kind::dds_::Name_``, the hash ``RIHS01_<sha256
hex>`` of the type description (Jazzy and later) or ``TypeHashNotSupported`` (Humble, inferred
from third-party implementations). Entity tokens: ``@ros2_lv/<domain>/<zid>/<nid>/<eid>/
<NN|MP|MS|SS|SC>/<enclave>/<namespace>/<node>[/<name>/<type>/<hash>/<qos>]`` with ``/`` in
names mangled to ``%``. Keys of services are exact: a wildcard selector with target
ALL_COMPLETE reaches no rmw_zenoh queryable, so clients discover keys from the tokens.

Names follow ROS resolution: a relative name (``amcl_pose``) is under ``namespace``, an
absolute one (``/clock``) is used as is.
"""

from __future__ import annotations

import functools
import re
from dataclasses import dataclass, field
from enum import StrEnum

from fare_patrol.daemon.protocol.ros2 import definitions as defs
from fare_patrol.daemon.protocol.ros2.definitions import Distro, hash_store

HUMBLE_TYPE_HASH = "TypeHashNotSupported"
ROS2DDS_SLASH = "§"
RMW_SLASH = "%"
RMW_ADMIN = "@ros2_lv"
QOS_DEFAULT = "::,:,:,:,,"
"""rmw_zenoh's QoS chunk when every policy is the default (reliable, volatile, keep-last 10)."""
QOS_TRANSIENT_LOCAL_1 = ":1:,1:,:,:,,"
"""Transient local, keep-last 1 (action status, /map, /amcl_pose) — inferred from
``qos_to_keyexpr``: only policies that differ from the default are written."""

_NAME_RE = re.compile(r"^/?[A-Za-z_][A-Za-z0-9_]*(/[A-Za-z_][A-Za-z0-9_]*)*$")


class Flavour(StrEnum):
    """How Nav2 is reached over Zenoh."""

    ROS2DDS = "ros2dds"
    RMW_ZENOH = "rmw_zenoh"


class Ros2NameError(ValueError):
    """A ROS namespace or name that is not valid (one-line message naming it)."""


def resolve_name(namespace: str, name: str) -> str:
    """The fully qualified ROS name of ``name`` under ``namespace`` (``/`` or ``/a/b``)."""
    if namespace != "/" and not (namespace.startswith("/") and _NAME_RE.match(namespace)):
        raise Ros2NameError(f"namespace {namespace!r}: must be '/' or like '/bot1'")
    if not _NAME_RE.match(name):
        raise Ros2NameError(f"ROS name {name!r}: letters, digits, '_' and '/' separators only")
    if name.startswith("/"):
        return name
    return f"/{name}" if namespace == "/" else f"{namespace}/{name}"


def dds_type(ros_type: str) -> str:
    """The DDS type name: ``pkg/kind/Name`` -> ``pkg::kind::dds_::Name_``."""
    package, kind, name = ros_type.split("/")
    return f"{package}::{kind}::dds_::{name}_"


@functools.cache
def type_hash(distro: Distro, ros_type: str) -> str:
    """The rmw_zenoh key's type-hash chunk: RIHS01 from our definitions, or Humble's constant."""
    if not distro.has_type_hash:
        return HUMBLE_TYPE_HASH
    return hash_store(distro).hash_rihs01(ros_type)


def mangle(name: str) -> str:
    """rmw_zenoh token form of a name: ``/`` -> ``%`` (an empty name is ``%`` too)."""
    return name.replace("/", RMW_SLASH) if name else RMW_SLASH


def unmangle(chunk: str) -> str:
    return chunk.replace(RMW_SLASH, "/")


class EntityKind(StrEnum):
    """rmw_zenoh entity kinds in liveliness tokens."""

    NODE = "NN"
    PUBLISHER = "MP"
    SUBSCRIBER = "MS"
    SERVICE = "SS"
    CLIENT = "SC"


@dataclass(frozen=True, slots=True)
class Endpoint:
    """One topic or service: its ROS name and type, and its Zenoh key."""

    ros_name: str
    ros_type: str
    key: str
    qos: str = QOS_DEFAULT


@dataclass(frozen=True, slots=True)
class RmwEntity:
    """A parsed rmw_zenoh liveliness token."""

    domain_id: int
    zid: str
    node_id: str
    entity_id: str
    kind: EntityKind
    enclave: str
    namespace: str
    node: str
    name: str = ""
    dds_type: str = ""
    type_hash: str = ""
    qos: str = ""


def parse_rmw_token(key: str) -> RmwEntity | None:
    """The entity of an rmw_zenoh token key, or ``None`` if it is not one."""
    parts = key.split("/")
    if len(parts) not in (9, 13) or parts[0] != RMW_ADMIN or not parts[1].isdigit():
        return None
    try:
        kind = EntityKind(parts[5])
    except ValueError:
        return None
    extra = parts[9:] if len(parts) == 13 else ["", "", "", ""]
    return RmwEntity(
        int(parts[1]), parts[2], parts[3], parts[4], kind, unmangle(parts[6]),
        unmangle(parts[7]), unmangle(parts[8]), unmangle(extra[0]), extra[1], extra[2], extra[3],
    )  # fmt: skip


@dataclass(frozen=True, slots=True)
class Nav2Wire:
    """Every key of one NavigateToPose server and its topics, for one deployment.

    ``namespace`` is the ROS namespace of the Nav2 nodes; ``bridge_namespace`` the
    zenoh-bridge-ros2dds ``namespace`` setting (ros2dds only, default ``/``); ``domain_id``
    the ROS domain (rmw_zenoh only: the bridge never puts it in a key).
    """

    flavour: Flavour
    distro: Distro
    namespace: str = "/"
    action: str = "navigate_to_pose"
    domain_id: int = 0
    bridge_namespace: str = "/"
    action_name: str = field(init=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "action_name", resolve_name(self.namespace, self.action))
        resolve_name(self.bridge_namespace, "x")  # validates the bridge namespace
        if not 0 <= self.domain_id <= 232:
            raise Ros2NameError(f"domain_id {self.domain_id}: must be 0..232")

    # --- keys ----------------------------------------------------------------------------
    def key_of(self, ros_name: str, ros_type: str) -> str:
        """The Zenoh key of a topic or service ``ros_name`` (fully qualified) of ``ros_type``."""
        bare = ros_name.lstrip("/")
        if self.flavour is Flavour.ROS2DDS:
            prefix = self.bridge_namespace.strip("/")
            return f"{prefix}/{bare}" if prefix else bare
        return f"{self.domain_id}/{bare}/{dds_type(ros_type)}/{type_hash(self.distro, ros_type)}"

    def _endpoint(self, suffix: str, ros_type: str, qos: str = QOS_DEFAULT) -> Endpoint:
        name = f"{self.action_name}/_action/{suffix}"
        return Endpoint(name, ros_type, self.key_of(name, ros_type), qos)

    @property
    def send_goal(self) -> Endpoint:
        return self._endpoint("send_goal", defs.SEND_GOAL)

    @property
    def cancel_goal(self) -> Endpoint:
        return self._endpoint("cancel_goal", defs.CANCEL_GOAL)

    @property
    def get_result(self) -> Endpoint:
        return self._endpoint("get_result", defs.GET_RESULT)

    @property
    def feedback(self) -> Endpoint:
        return self._endpoint("feedback", defs.FEEDBACK_MESSAGE)

    @property
    def status(self) -> Endpoint:
        return self._endpoint("status", defs.GOAL_STATUS_ARRAY, QOS_TRANSIENT_LOCAL_1)

    def topic(self, name: str, ros_type: str, *, transient_local: bool = False) -> Endpoint:
        """A plain topic (``amcl_pose``, ``map``, ``tf``, ``/clock``) under the namespace."""
        ros_name = resolve_name(self.namespace, name)
        qos = QOS_TRANSIENT_LOCAL_1 if transient_local else QOS_DEFAULT
        return Endpoint(ros_name, ros_type, self.key_of(ros_name, ros_type), qos)

    # --- liveliness ----------------------------------------------------------------------
    @property
    def action_key_prefix(self) -> str:
        """``<p>``: the key prefix of the action's five routes."""
        return self.send_goal.key.rsplit("/_action/", 1)[0] if self._is_bridge else ""

    @property
    def _is_bridge(self) -> bool:
        return self.flavour is Flavour.ROS2DDS

    def presence_pattern(self) -> str:
        """Liveliness key expression matching the action server's token (its presence)."""
        if self._is_bridge:
            prefix = self.action_key_prefix.replace("/", ROS2DDS_SLASH)
            return f"@/*/@ros2_lv/AS/{prefix}/*"
        send_goal = mangle(self.send_goal.ros_name)
        return f"{RMW_ADMIN}/{self.domain_id}/*/*/*/SS/*/*/*/{send_goal}/**"

    def bridge_action_token(self, zid: str) -> str:
        """The token zenoh-bridge-ros2dds declares for this action server route."""
        prefix = self.action_key_prefix.replace("/", ROS2DDS_SLASH)
        ros_type = defs.NAV2_ACTION.replace("/", ROS2DDS_SLASH)
        return f"@/{zid}/@ros2_lv/AS/{prefix}/{ros_type}"

    def rmw_node_token(self, zid: str, node_id: int, node: str, enclave: str = "/") -> str:
        """rmw_zenoh's ``NN`` token of a node in this namespace."""
        return (
            f"{RMW_ADMIN}/{self.domain_id}/{zid}/{node_id}/{node_id}/NN/{mangle(enclave)}/"
            f"{mangle(self.namespace)}/{node}"
        )

    def rmw_entity_token(
        self,
        zid: str,
        node_id: int,
        entity_id: int,
        kind: EntityKind,
        endpoint: Endpoint,
        node: str,
        enclave: str = "/",
    ) -> str:
        """rmw_zenoh's token of a publisher, subscriber, service or client of ``node``."""
        return (
            f"{RMW_ADMIN}/{self.domain_id}/{zid}/{node_id}/{entity_id}/{kind.value}/"
            f"{mangle(enclave)}/{mangle(self.namespace)}/{node}/{mangle(endpoint.ros_name)}/"
            f"{dds_type(endpoint.ros_type)}/{type_hash(self.distro, endpoint.ros_type)}/"
            f"{endpoint.qos}"
        )
