"""daemon.zenoh_config: loopback only, multicast off, timing defaults, one-line errors."""

from __future__ import annotations

from pathlib import Path

import pytest
import zenoh

from fare_patrol.daemon.bus.zenoh_config import (
    DEFAULT_LEASE_MS,
    PEER_CONNECT_DELAY_MS,
    ZenohConfigError,
    ZenohSettings,
    build_config,
    describe,
    is_loopback_endpoint,
    settings_from,
    zenoh_error_text,
)
from tests.helpers.maps import ROOT
from tests.helpers.zenoh import unix_endpoint, wait_until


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


def test_gossip_is_off_unless_configured_and_then_confined(tmp_path: Path) -> None:
    assert describe(build_config(settings_from(None)))["scouting/gossip/enabled"] is False
    gossip = {"scouting/gossip/enabled": True}
    with pytest.raises(ZenohConfigError, match="scouting/gossip/enabled: gossip links to"):
        build_config(settings_from({"listen": ["tcp/127.0.0.1:0"], "options": gossip}))
    confined = {**gossip, "transport/link/protocols": ["unixsock-stream"]}
    assert describe(build_config(settings_from({"options": confined})))["scouting/gossip/enabled"]
    remote = settings_from({"options": gossip, "allow_remote": True})
    assert describe(build_config(remote))["scouting/gossip/enabled"] is True
    path = _write(
        tmp_path, '{mode: "peer", listen: {endpoints: []}, scouting: {gossip: {enabled: true}}}'
    )
    with pytest.raises(ZenohConfigError, match=f"{path}: scouting/gossip/enabled"):
        build_config(ZenohSettings(file=path))
    off = _write(
        tmp_path, '{mode: "peer", listen: {endpoints: []}, scouting: {gossip: {enabled: false}}}'
    )
    assert describe(build_config(ZenohSettings(file=off)))["scouting/gossip/enabled"] is False


def _peer(listen: tuple[str, ...], connect: tuple[str, ...], **options: object) -> zenoh.Session:
    settings = ZenohSettings(
        mode="peer", listen=listen, connect=connect, lease_ms=1000, options=options
    )
    return zenoh.open(build_config(settings))


def _linked(session: zenoh.Session, other: zenoh.Session) -> bool:
    return str(other.zid()) in {str(zid) for zid in session.info.peers_zid()}


@pytest.mark.parametrize("unlisted", ["unix", "tcp"])
def test_gossip_never_links_a_session_to_a_peer_it_was_not_configured_for(
    tmp_path: Path, unlisted: str
) -> None:
    """Three real sessions on loopback: ``hub`` listens, ``stranger`` listens on an endpoint
    nobody configured and connects to ``hub``, and ``ours`` connects to ``hub`` only. With
    Zenoh's default gossip ``ours`` learns the stranger's locator from the hub and links to
    it (shown by the control session, which turns gossip on explicitly, confined to unix
    sockets); our built config never does. Fails with gossip left at Zenoh's default."""
    hub_endpoint = unix_endpoint(tmp_path, "hub")
    stranger_endpoint = (
        unix_endpoint(tmp_path, "stranger") if unlisted == "unix" else "tcp/127.0.0.1:0"
    )
    confined = {"scouting/gossip/enabled": True, "transport/link/protocols": ["unixsock-stream"]}
    # the hub and the stranger are someone else's sessions, gossiping as Zenoh does by default
    hub = _gossiping((hub_endpoint,), ())
    stranger = _gossiping((stranger_endpoint,), (hub_endpoint,))
    ours = control = None
    try:
        assert wait_until(lambda: _linked(hub, stranger), 5.0)
        ours = _peer((), (hub_endpoint,))
        control = _peer((), (hub_endpoint,), **confined)
        assert wait_until(lambda: _linked(ours, hub) and _linked(control, hub), 5.0)
        if unlisted == "unix":  # gossip at work: the control links to the stranger
            assert wait_until(lambda: _linked(control, stranger), 5.0)
        else:  # confined to unix sockets: the learned tcp locator is never dialled
            assert not wait_until(lambda: _linked(control, stranger), 2.0)
        assert not _linked(ours, stranger)
        assert [str(z) for z in ours.info.peers_zid()] == [str(hub.zid())]
    finally:
        for session in (control, ours, stranger, hub):
            if session is not None:
                session.close()


def _gossiping(listen: tuple[str, ...], connect: tuple[str, ...]) -> zenoh.Session:
    """A session with gossip on, as Zenoh has it by default (its endpoints are loopback)."""
    options = {"scouting/gossip/enabled": True}
    settings = ZenohSettings(
        mode="peer",
        listen=listen,
        connect=connect,
        lease_ms=1000,
        allow_remote=True,
        options=options,
    )
    return zenoh.open(build_config(settings))


def test_zenoh_errors_read_as_one_line_without_rust_source_paths(tmp_path: Path) -> None:
    """Zenoh's own errors (a bad value, an unknown key, a json5 typo, a busy port, nothing to
    connect to) keep their reason and lose the Rust source location and debug wrappers."""
    messages = []
    for options in ({"transport/link/tx/lease": "soon"}, {"no/such/key": 1}):
        with pytest.raises(ZenohConfigError) as caught:
            build_config(settings_from({"options": options}))
        messages.append(str(caught.value))
    with pytest.raises(ZenohConfigError) as caught:
        build_config(ZenohSettings(file=_write(tmp_path, "{mode: peer,")))
    messages.append(str(caught.value))
    endpoint = unix_endpoint(tmp_path, "busy")
    first = zenoh.open(build_config(ZenohSettings(mode="peer", listen=(endpoint,))))
    try:
        for settings in (
            ZenohSettings(mode="peer", listen=(endpoint,)),
            ZenohSettings(mode="client", connect=(unix_endpoint(tmp_path, "nobody"),)),
        ):
            with pytest.raises(zenoh.ZError) as opened:
                zenoh.open(build_config(settings))
            assert ".rs:" in str(opened.value)  # what Zenoh itself says
            messages.append(zenoh_error_text(opened.value))
    finally:
        first.close()
    assert messages[0].endswith("transport/link/tx/lease: error parsing number (line 1, column 1)")
    assert messages[1].endswith("no/such/key: unknown key")
    assert "line 1, column" in messages[2]
    assert "busy.sock" in messages[3]
    assert messages[4].startswith("Unable to connect to any of [unixsock-stream/")
    for message in messages:
        assert "\n" not in message and ".rs:" not in message and ".cargo" not in message
        assert "Json5Err" not in message and 'Str("' not in message and "Single(" not in message
