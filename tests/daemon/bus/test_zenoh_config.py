"""daemon.zenoh_config: loopback only, multicast off, timing defaults, one-line errors."""

from __future__ import annotations

from pathlib import Path

import pytest

from fare_patrol.daemon.bus.zenoh_config import (
    DEFAULT_LEASE_MS,
    PEER_CONNECT_DELAY_MS,
    ZenohConfigError,
    ZenohSettings,
    build_config,
    describe,
    is_loopback_endpoint,
    settings_from,
)
from tests.helpers.maps import ROOT


@pytest.mark.parametrize("name", ["peer-loopback", "client", "router"])
def test_bundled_json5_files_are_loopback_without_multicast(name: str) -> None:
    built = describe(build_config(ZenohSettings(file=str(ROOT / f"configs/zenoh/{name}.json5"))))
    assert built["scouting/multicast/enabled"] is False
    assert built["transport/link/tx/lease"] == 2000
    for endpoint in built["listen/endpoints"] + built["connect/endpoints"]:
        assert is_loopback_endpoint(endpoint)
    assert built["mode"] == name.split("-")[0]


@pytest.mark.parametrize(
    ("endpoint", "expected"),
    [
        ("tcp/127.0.0.1:7447", True),
        ("tcp/127.3.4.5:0", True),
        ("tcp/[::1]:7447", True),
        ("tcp/localhost:7447", True),
        ("unixsock-stream//tmp/x.sock", True),
        ("tcp/127.0.0.1:7447#iface=lo", True),
        ("tcp/0.0.0.0:7447", False),
        ("tcp/[::]:0", False),
        ("tcp/192.168.1.2:7447", False),
        ("udp/10.0.0.1:7447", False),
        ("tcp/robot.example:7447", False),
        ("garbage", False),
    ],
)
def test_loopback_endpoint_rule(endpoint: str, expected: bool) -> None:
    assert is_loopback_endpoint(endpoint) is expected


def test_inline_mapping_builds_and_applies_timing_rules() -> None:
    client = describe(
        build_config(settings_from({"mode": "client", "connect": ["tcp/127.0.0.1:7447"]}))
    )
    assert client["scouting/delay"] == 0
    assert client["transport/link/tx/lease"] == DEFAULT_LEASE_MS
    peer = describe(build_config(settings_from({"mode": "peer", "connect": "tcp/127.0.0.1:1"})))
    assert peer["scouting/delay"] == PEER_CONNECT_DELAY_MS
    listening = describe(build_config(settings_from({"listen": ["tcp/127.0.0.1:0"]})))
    assert listening["scouting/delay"] == 0
    assert listening["listen/endpoints"] == ["tcp/127.0.0.1:0"]
    custom = describe(
        build_config(
            settings_from(
                {"connect": ["tcp/127.0.0.1:1"], "scouting_delay_ms": 50, "lease_ms": 1500}
            )
        )
    )
    assert custom["scouting/delay"] == 50
    assert custom["transport/link/tx/lease"] == 1500


def test_default_settings_open_nothing_remote() -> None:
    built = describe(build_config(settings_from(None)))
    assert built["listen/endpoints"] == [] and built["connect/endpoints"] == []
    assert built["scouting/multicast/enabled"] is False


def _write(tmp_path: Path, text: str) -> str:
    path = tmp_path / "z.json5"
    path.write_text(text)
    return str(path)


def test_refuses_enabled_multicast(tmp_path: Path) -> None:
    path = _write(
        tmp_path,
        '{mode: "peer", listen: {endpoints: []}, scouting: {multicast: {enabled: true}}}',
    )
    with pytest.raises(ZenohConfigError, match="scouting/multicast/enabled: must be false"):
        build_config(ZenohSettings(file=path))


def test_refuses_zenoh_default_listen_on_all_interfaces(tmp_path: Path) -> None:
    path = _write(tmp_path, '{mode: "peer"}')  # Zenoh's default peer listens on tcp/[::]:0
    with pytest.raises(ZenohConfigError, match=r"listen/endpoints: 'tcp/\[::\]:0' is not loopback"):
        build_config(ZenohSettings(file=path))


def test_remote_endpoints_need_allow_remote(tmp_path: Path) -> None:
    data = {"mode": "client", "connect": ["tcp/192.168.7.7:7447"]}
    with pytest.raises(ZenohConfigError, match="allow_remote"):
        build_config(settings_from(data))
    built = describe(build_config(settings_from({**data, "allow_remote": True})))
    assert built["connect/endpoints"] == ["tcp/192.168.7.7:7447"]
    assert built["scouting/multicast/enabled"] is False  # even then


@pytest.mark.parametrize(
    ("data", "field"),
    [
        ({"mode": "mesh"}, "mode"),
        ({"conect": []}, "conect"),
        ({"listen": 5}, "listen"),
        ({"lease_ms": "fast"}, "lease_ms"),
        ({"allow_remote": "yes"}, "allow_remote"),
        ({"mode": "client", "connect": []}, "connect/endpoints"),
        ({"options": {"no/such/key": 1}}, "no/such/key"),
    ],
)
def test_bad_inline_settings_give_one_line(data: dict[str, object], field: str) -> None:
    with pytest.raises(ZenohConfigError) as caught:
        build_config(settings_from(data))
    message = str(caught.value)
    assert "\n" not in message
    assert message.startswith("<inline>: ")
    assert field in message


def test_bad_files_give_one_line(tmp_path: Path) -> None:
    for text, expect in [
        ("{mode: peer,", "json5"),
        ('{mode: "mesh"}', "json5"),
        ("{x: 1}", "json5"),
    ]:
        path = _write(tmp_path, text)
        with pytest.raises(ZenohConfigError) as caught:
            build_config(ZenohSettings(file=path))
        assert "\n" not in str(caught.value)
        assert str(caught.value).startswith(f"{path}: {expect}: ")
    with pytest.raises(ZenohConfigError, match="file: not found"):
        build_config(ZenohSettings(file=str(tmp_path / "missing.json5")))


def test_overrides_replace_file_endpoints() -> None:
    settings = ZenohSettings(file=str(ROOT / "configs/zenoh/router.json5")).with_overrides(
        listen=("unixsock-stream//tmp/x.sock",)
    )
    built = describe(build_config(settings))
    assert built["listen/endpoints"] == ["unixsock-stream//tmp/x.sock"]
    assert built["mode"] == "router"
