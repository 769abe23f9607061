"""Zenoh-level proof of configs/zenoh/secure-router.json5: authentication and access control.

The router is opened from the shipped json5 (through ``daemon.zenoh_config.build_config``, so
the loopback/no-multicast checks run on it too) with only its listen endpoint and credentials
file replaced. Its own session plays the daemon: the cmd queryables, the map subscriber, the
status queryable and publications are local to the router, exactly as when the daemon opens the
file itself. Remote sessions are clients using configs/zenoh/secure-client.json5 with the user
swapped. Each test fails if the ACL or the authentication is switched off (``enabled: false`` /
no ``dictionary_file``): the denied operations would then succeed.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path

import pytest
import zenoh

from fare_patrol.daemon.bus.zenoh import ZenohBus
from fare_patrol.daemon.bus.zenoh_config import ZenohSettings, build_config
from fare_patrol.daemon.protocol import Keys
from tests.helpers.security import CLIENT_JSON5, CREDENTIALS, ROUTER_JSON5
from tests.helpers.zenoh import unix_endpoint, wait_until

KEYS = Keys("r1")
NEGATIVE_WAIT_S = 0.3  # how long a denied message is given to (wrongly) arrive


def _credentials() -> dict[str, str]:
    users: dict[str, str] = {}
    for line in CREDENTIALS.read_text().splitlines():
        if line.strip():
            user, password = line.split(":", 1)
            users[user] = password
    return users


@dataclass
class Router:
    """The router session (standing in for the daemon) and what reached it."""

    endpoint: str
    bus: ZenohBus
    commands: list[str] = field(default_factory=list)
    maps: list[bytes] = field(default_factory=list)
    goals: list[bytes] = field(default_factory=list)
    poses: list[bytes] = field(default_factory=list)


def open_client(endpoint: str, user: str | None, password: str | None) -> ZenohBus:
    options: dict[str, object] = {}
    if user is None:
        options["transport/auth/usrpwd"] = {"user": None, "password": None}
    else:
        options["transport/auth/usrpwd/user"] = user
        options["transport/auth/usrpwd/password"] = password
    settings = ZenohSettings(file=str(CLIENT_JSON5), connect=(endpoint,), options=options)
    return ZenohBus.open(build_config(settings))


def _put(bus: ZenohBus, key: str, payload: bytes) -> bool:
    """Publish and return True, for use inside ``wait_until`` (resend until it arrives)."""
    bus.publish(key, payload)
    return True


@pytest.fixture
def router(tmp_path: Path) -> Iterator[Router]:
    endpoint = unix_endpoint(tmp_path, "acl")
    settings = ZenohSettings(
        file=str(ROUTER_JSON5),
        listen=(endpoint,),
        options={"transport/auth/usrpwd/dictionary_file": str(CREDENTIALS)},
    )
    bus = ZenohBus.open(build_config(settings))
    state = Router(endpoint, bus)

    def on_command(key: str, payload: bytes) -> bytes:
        state.commands.append(key)
        return b'{"ok": true}'

    for key in (KEYS.cmd_pause, KEYS.cmd_resume, KEYS.cmd_replan, KEYS.map_upload):
        bus.declare_queryable(key, on_command)
    bus.declare_queryable(KEYS.patrol_status, lambda key, payload: b'{"state": "patrolling"}')
    bus.subscribe(KEYS.map_upload, lambda key, payload: state.maps.append(payload))
    bus.subscribe(KEYS.goal, lambda key, payload: state.goals.append(payload))
    bus.subscribe(KEYS.pose, lambda key, payload: state.poses.append(payload))
    try:
        yield state
    finally:
        bus.close()


@pytest.fixture
def users() -> dict[str, str]:
    return _credentials()


def test_shipped_files_are_loopback_only_and_enable_acl_and_auth() -> None:
    config = build_config(ZenohSettings(file=str(ROUTER_JSON5)))
    assert config.get_json("access_control/enabled") == "true"
    assert config.get_json("access_control/default_permission") == '"deny"'
    assert config.get_json("scouting/multicast/enabled") == "false"
    assert config.get_json("scouting/gossip/enabled") == "false"
    assert "dictionary_file" in config.get_json("transport/auth/usrpwd")
    client = build_config(ZenohSettings(file=str(CLIENT_JSON5)))
    assert client.get_json("mode") == '"client"'
    assert client.get_json("transport/auth/usrpwd/user") == '"operator"'
    assert "EXAMPLE" in CREDENTIALS.read_text()  # the example file is marked as such


def test_operator_may_command_and_upload_maps(router: Router, users: dict[str, str]) -> None:
    with open_client(router.endpoint, "operator", users["operator"]) as operator:
        assert operator.get(KEYS.cmd_pause, timeout_s=2.0) == [b'{"ok": true}']
        assert operator.get(KEYS.cmd_replan, timeout_s=2.0) == [b'{"ok": true}']
        assert operator.get(KEYS.map_upload, b"map", timeout_s=2.0) == [b'{"ok": true}']
        assert wait_until(lambda: _put(operator, KEYS.map_upload, b"map") and router.maps, 2.0)
        assert set(router.maps) == {b"map"}
    assert router.commands == [KEYS.cmd_pause, KEYS.cmd_replan, KEYS.map_upload]


def test_authenticated_non_operator_can_watch_but_not_command(
    router: Router, users: dict[str, str]
) -> None:
    statuses: list[bytes] = []
    with open_client(router.endpoint, "monitor", users["monitor"]) as monitor:
        # reading stays open: the status queryable answers and publications arrive
        assert monitor.get(KEYS.patrol_status, timeout_s=2.0) == [b'{"state": "patrolling"}']
        monitor.subscribe(KEYS.patrol_status, lambda key, payload: statuses.append(payload))
        assert wait_until(lambda: _put(router.bus, KEYS.patrol_status, b"tick") and statuses, 3.0)
        # commands are denied: the query never reaches the queryable, no reply comes back
        assert monitor.get(KEYS.cmd_pause, timeout_s=1.0) == []
        assert monitor.get(KEYS.cmd_resume, timeout_s=1.0) == []
        assert monitor.get(KEYS.map_upload, b"map", timeout_s=1.0) == []
        # a map upload and a forged goal are dropped by the router
        monitor.publish(KEYS.map_upload, b"map-from-monitor")
        monitor.publish(KEYS.goal, b"forged-goal")
        monitor.get(KEYS.patrol_status, timeout_s=2.0)  # a round trip behind the puts
        assert not wait_until(lambda: router.maps or router.goals, NEGATIVE_WAIT_S)
    assert router.commands == []


def test_bridge_user_may_publish_poses_but_not_command(
    router: Router, users: dict[str, str]
) -> None:
    with open_client(router.endpoint, "bridge-r1", users["bridge-r1"]) as bridge:
        assert wait_until(lambda: _put(bridge, KEYS.pose, b"pose") and router.poses, 2.0)
        assert bridge.get(KEYS.cmd_pause, timeout_s=1.0) == []
    assert router.commands == []


def test_a_bridge_user_may_write_only_its_own_robots_keys(
    router: Router, users: dict[str, str]
) -> None:
    """Before, one ``bridge`` user could write ``fare/*/bridge/**`` for every robot: a
    compromised robot could feed another robot's daemon. Now ``bridge-r1`` writes r1's only."""
    other = Keys("r2").pose
    seen: list[bytes] = []
    router.bus.subscribe(other, lambda _key, payload: seen.append(payload))
    with open_client(router.endpoint, "bridge-r1", users["bridge-r1"]) as bridge:
        assert wait_until(lambda: _put(bridge, KEYS.pose, b"own") and router.poses, 2.0)
        _put(bridge, other, b"forged")
        router.bus.get(KEYS.patrol_status, timeout_s=1.0)  # a round trip behind the put
        assert not wait_until(lambda: seen, NEGATIVE_WAIT_S)


@pytest.mark.parametrize(
    ("user", "password"),
    [
        ("operator", "wrong-password"),
        ("intruder", "whatever"),
        (None, None),  # no credentials at all
    ],
    ids=["wrong-password", "unknown-user", "anonymous"],
)
def test_sessions_without_valid_credentials_are_refused(
    router: Router, user: str | None, password: str | None
) -> None:
    with pytest.raises(zenoh.ZError, match="Unable to connect"):
        open_client(router.endpoint, user, password).close()
    assert router.commands == [] and router.maps == []
