"""The NavigateToPose server's presence, from the liveliness tokens of its deployment.

zenoh-bridge-ros2dds announces the action route with one ``AS`` token; rmw_zenoh announces
each service of the action with an ``SS`` token carrying the service's DDS type and type
hash (``Nav2Wire.presence_pattern()`` matches both kinds). The server is present while at
least one matching token of the right type is alive. Each time it appears after being gone
it is a new **run**, named ``<zid>.<n>`` (the zid of the session that declared the token):
the bridge's clock source and goal attempts are bound to a run, so a restarted server is
known by its identity, never guessed from a stamp.

A token for our action name with another type — rmw_zenoh's type hash differs when the
robot runs another distro (Humble's constant vs Jazzy's RIHS01), zenoh-bridge-ros2dds names
the ROS type — is a configuration mismatch: it is reported once per token (one clear line
saying which ``distro`` would match) and does not count as presence.

Thread-safe (liveliness callbacks may come from several bus threads).
"""

from __future__ import annotations

import threading
from dataclasses import dataclass

from fare_patrol.daemon.protocol.ros2 import (
    Distro,
    EntityKind,
    Flavour,
    Nav2Wire,
    SequenceCounter,
    gid_of,
)
from fare_patrol.daemon.protocol.ros2 import definitions as defs
from fare_patrol.daemon.protocol.ros2.keys import (
    ROS2DDS_SLASH,
    Endpoint,
    dds_type,
    parse_rmw_token,
    type_hash,
)


@dataclass(frozen=True, slots=True)
class PresenceChange:
    """The server appeared (``alive``, with its new ``run``) or went away."""

    alive: bool
    run: str


class ServerPresence:
    """Present tokens -> presence, runs and mismatches (see the module docstring)."""

    def __init__(self, wire: Nav2Wire) -> None:
        self.wire = wire
        self._lock = threading.Lock()
        self._tokens: dict[str, str] = {}
        self._reported: set[str] = set()
        self._epoch = 0
        self.run = ""
        self.alive = False

    def update(self, key: str, alive: bool) -> tuple[PresenceChange | None, str | None]:
        """A token appeared or went; the presence change (if any) and a mismatch to report
        (once per token key)."""
        zid, problem = self._identify(key)
        mismatch = None
        with self._lock:
            if problem is not None:
                if alive and key not in self._reported:
                    self._reported.add(key)
                    mismatch = problem
                return None, mismatch
            if alive:
                self._tokens[key] = zid
            else:
                self._tokens.pop(key, None)
            now_alive = bool(self._tokens)
            if now_alive == self.alive:
                return None, None
            self.alive = now_alive
            if now_alive:
                self._epoch += 1
                self.run = f"{zid}.{self._epoch}"
            return PresenceChange(now_alive, self.run), None

    def _identify(self, key: str) -> tuple[str, str | None]:
        """The zid of a token's session, and why it is not our server (``None``: it is)."""
        wire = self.wire
        name = wire.action_name
        if wire.flavour is Flavour.ROS2DDS:
            parts = key.split("/")
            zid = parts[1] if len(parts) > 1 else ""
            ros_type = parts[-1].replace(ROS2DDS_SLASH, "/")
            if ros_type != defs.NAV2_ACTION:
                return (
                    zid,
                    f"the action {name} on the bridge is a {ros_type}, not a {defs.NAV2_ACTION}",
                )
            return zid, None
        entity = parse_rmw_token(key)
        if entity is None:
            return "", f"not an rmw_zenoh token: {key}"
        expected_type = dds_type(defs.SEND_GOAL)
        if entity.dds_type != expected_type:
            return (
                entity.zid,
                f"{name}'s send_goal service is a {entity.dds_type}, not {expected_type}",
            )
        expected_hash = type_hash(wire.distro, defs.SEND_GOAL)
        if entity.type_hash != expected_hash:
            matching = [d.value for d in Distro if type_hash(d, defs.SEND_GOAL) == entity.type_hash]
            hint = (
                f"set bridge.nav2.distro: {matching[0]}" if matching else "no known distro has it"
            )
            return entity.zid, (
                f"{name}'s send_goal has type hash {entity.type_hash[:24]}..., the configured "
                f"distro {wire.distro.value} expects {expected_hash[:24]}...: {hint}"
            )
        return entity.zid, None


def client_tokens(
    wire: Nav2Wire, zid: str, node: str, topics: list[Endpoint]
) -> tuple[list[str], dict[str, SequenceCounter]]:
    """rmw_zenoh tokens of our node (as ``ros2 node list`` would show it): the node, a client
    per action service — its GID (XXH3-128 of the token key) signs our requests, so the
    server's duplicate filter sees one client per service as with rclcpp — and a subscriber
    per topic in ``topics`` plus feedback and status; the senders by service key."""
    tokens = [wire.rmw_node_token(zid, 0, node)]
    senders: dict[str, SequenceCounter] = {}
    entity_id = 0
    for endpoint in (wire.send_goal, wire.cancel_goal, wire.get_result):
        entity_id += 1
        token = wire.rmw_entity_token(zid, 0, entity_id, EntityKind.CLIENT, endpoint, node)
        tokens.append(token)
        senders[endpoint.key] = SequenceCounter(gid_of(token))
    for endpoint in (wire.feedback, wire.status, *topics):
        entity_id += 1
        tokens.append(
            wire.rmw_entity_token(zid, 0, entity_id, EntityKind.SUBSCRIBER, endpoint, node)
        )
    return tokens, senders
