"""Security at the daemon level, over real Zenoh: commands off by default, the ACL in front of
them when on, and map uploads that are size-limited and stay inside the state directory.
"""

from __future__ import annotations

import base64
import json
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest

from fare_patrol.daemon.bus.zenoh import ZenohBus
from fare_patrol.daemon.bus.zenoh_config import ZenohSettings, build_config
from fare_patrol.daemon.commands.rig import DemoRig
from fare_patrol.daemon.protocol import CommandReply, Keys, MapUpload
from fare_patrol.planner.map_io import encode_pgm, metadata_yaml
from tests.helpers.maps import room_grid
from tests.helpers.security import CLIENT_JSON5, CREDENTIALS, ROUTER_JSON5
from tests.helpers.zenoh import unix_endpoint, wait_until

pytestmark = pytest.mark.integration

Rigs = Callable[..., DemoRig]
REMOTE_ON = {"remote_commands": {"enabled": True, "max_map_bytes": 20_000}}


def _reply(raw: list[bytes]) -> CommandReply:
    assert len(raw) == 1, raw
    return CommandReply.model_validate_json(raw[0])


def _upload(name: str, image: bytes | None = None) -> bytes:
    grid = room_grid(30, 20, pillar=False)
    data = image if image is not None else encode_pgm(grid)
    return MapUpload(
        name=name,
        yaml_text=metadata_yaml(grid, f"{name}.pgm"),
        image_b64=base64.b64encode(data).decode(),
        image_format="pgm",
    ).to_bytes()


def _files_outside(root: Path, inside: Path) -> set[Path]:
    return {p for p in root.rglob("*") if p.is_file() and inside not in p.parents}


def test_remote_commands_are_off_by_default(
    rigs: Rigs, client_of: Callable[[DemoRig], ZenohBus]
) -> None:
    """Default config: no cmd queryables and no map subscriber exist, so nobody on the network
    can pause the patrol or push a map. Fails if the daemon declares them unconditionally."""
    rig = rigs()
    assert rig.service.config.remote_commands.enabled is False
    keys = Keys(rig.service.config.robot_id)
    assert rig.wait(lambda: len(rig.observed.kinds("goal_reached")) >= 1, 60.0)
    stranger = client_of(rig)
    assert stranger.get(keys.patrol_status, timeout_s=2.0)  # reading works (sanity check)
    for key in (keys.cmd_pause, keys.cmd_resume, keys.cmd_replan, keys.map_upload):
        assert stranger.get(key, timeout_s=1.0) == [], key
    stranger.publish(keys.map_upload, _upload("pushed"))
    stranger.get(keys.patrol_status, timeout_s=2.0)  # a round trip behind the put
    assert not wait_until(lambda: rig.observed.kinds("map_uploaded"), 0.5)
    assert rig.service.patrol.state.value == "patrolling"


def test_uploads_are_size_limited_and_never_leave_the_state_directory(
    rigs: Rigs, client_of: Callable[[DemoRig], ZenohBus], tmp_path: Path
) -> None:
    """With remote commands on: an oversized image, a traversal name and a malformed upload
    are refused with a reason, a good upload is accepted and saved under
    ``<state_dir>/maps/``, and no file appears anywhere else. Fails if the size limit or the
    name check is missing."""
    rig = rigs(overrides=REMOTE_ON, bridge=False)
    keys = Keys(rig.service.config.robot_id)
    state_dir = Path(rig.service.config.state_dir)
    operator = client_of(rig)
    before = _files_outside(tmp_path, state_dir)

    oversized = _reply(operator.get(keys.map_upload, _upload("big", b"P5\n" + bytes(30_000))))
    assert not oversized.ok and "bytes >" in oversized.message
    for name in ("..", "."):
        refused = _reply(operator.get(keys.map_upload, _upload(name)))
        assert not refused.ok and "plain file name" in refused.message, refused
    hostile: dict[str, Any] = json.loads(_upload("x"))
    for name in ("../../etc/cron.d/evil", "/abs", "a\\b", "", "x" * 65):
        hostile["name"] = name
        refused = _reply(operator.get(keys.map_upload, json.dumps(hostile).encode()))
        assert not refused.ok and refused.message.startswith("rejected"), (name, refused)
    not_base64 = {**hostile, "name": "fine", "image_b64": "%%%"}
    assert not _reply(operator.get(keys.map_upload, json.dumps(not_base64).encode())).ok

    good = _reply(operator.get(keys.map_upload, _upload("site-2")))
    assert good.ok, good
    saved = state_dir / "maps" / "site-2.yaml"
    assert rig.wait(lambda: saved.is_file(), 30.0)
    assert rig.wait(lambda: bool(rig.observed.kinds("plan_ready")), 30.0)
    assert _files_outside(tmp_path, state_dir) - before <= {
        p for p in _files_outside(tmp_path, state_dir) if p.suffix == ".mcap"
    }


@pytest.fixture
def secure_rig(rigs: Rigs, tmp_path: Path) -> DemoRig:
    """The daemon as the router of configs/zenoh/secure-router.json5, remote commands on."""
    endpoint = unix_endpoint(tmp_path, "secure")
    zenoh_section = {
        "file": str(ROUTER_JSON5),
        "mode": "router",
        "listen": [endpoint],
        "options": {"transport/auth/usrpwd/dictionary_file": str(CREDENTIALS)},
    }
    return rigs(overrides={**REMOTE_ON, "zenoh": zenoh_section}, bridge=False)


def _session(endpoint: str, user: str) -> ZenohBus:
    users = dict(line.split(":", 1) for line in CREDENTIALS.read_text().split())
    options = {"transport/auth/usrpwd/user": user, "transport/auth/usrpwd/password": users[user]}
    return ZenohBus.open(
        build_config(ZenohSettings(file=str(CLIENT_JSON5), connect=(endpoint,), options=options))
    )


def test_with_the_acl_only_the_operator_can_pause_or_upload(secure_rig: DemoRig) -> None:
    """The daemon opens secure-router.json5 itself: a session of user "monitor" can read the
    status but its pause and map upload never reach the daemon; user "operator" can pause and
    resume. Fails without the ACL (the monitor's pause would work)."""
    rig = secure_rig
    service = rig.service
    keys = Keys(service.config.robot_id)
    endpoint = str(service.config.zenoh.listen[0])  # type: ignore[index]
    with _session(endpoint, "monitor") as monitor:
        assert monitor.get(keys.patrol_status, timeout_s=2.0)
        assert monitor.get(keys.cmd_pause, timeout_s=1.0) == []
        assert monitor.get(keys.map_upload, _upload("evil"), timeout_s=1.0) == []
        monitor.publish(keys.map_upload, _upload("evil2"))
        monitor.get(keys.patrol_status, timeout_s=2.0)
        assert not wait_until(lambda: rig.observed.kinds("map_uploaded"), 0.5)
        assert "operator" not in service.patrol.pause_reasons
        assert service.patrol.state.value != "paused"
    with _session(endpoint, "operator") as operator:
        paused = _reply(operator.get(keys.cmd_pause, timeout_s=3.0))
        assert paused.ok and paused.state == "paused"
        assert _reply(operator.get(keys.map_upload, _upload("site-3"), timeout_s=3.0)).ok
        resumed = _reply(operator.get(keys.cmd_resume, timeout_s=3.0))
        assert resumed.ok
