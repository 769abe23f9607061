"""Zenoh session configuration that stays on this machine unless told otherwise.

A session is configured from a json5 file (``configs/zenoh/*.json5``, the native Zenoh format,
parsed by Zenoh itself) and/or an inline mapping from the YAML config (``ZenohSettings``
fields). ``build_config`` returns a ``zenoh.Config`` after these rules (see PLATFORM.md §1):

* **Multicast scouting is always off.** A file that sets ``scouting/multicast/enabled: true``
  is refused; when the file says nothing it is set to ``false``.
* **Loopback only.** Every listen and connect endpoint must be a unix socket
  (``unixsock-stream/...``), ``127.x.x.x``, ``[::1]`` or ``localhost`` — unless the caller
  passes ``allow_remote: true`` (deployments that talk to a router on another host).
  Zenoh's default listen endpoint (``tcp/[::]:0``, all interfaces) is therefore refused too:
  configs must name their endpoints.
* **Open timing** (§1.3): ``scouting/delay`` left unset becomes 0 for routers, clients and
  peers without connect endpoints (nothing to wait for), and ``PEER_CONNECT_DELAY_MS`` for a
  peer that connects somewhere (with delay 0 a peer returns before its link is up and its first
  puts are lost).
* **Gossip off unless configured.** Zenoh's gossip makes a peer link to endpoints it learned
  from other peers, which the loopback rule above never sees (a peer listening on an address
  nobody configured would be linked to). ``scouting/gossip/enabled`` left unset becomes
  ``false``; ``true`` is accepted only with ``allow_remote: true`` or when
  ``transport/link/protocols`` is restricted to unix sockets (``["unixsock-stream"]``: every
  link a session can open is then local, learned or not).
* **Lease** (§1.7): a hung peer is seen only when its lease expires, so when the lease is Zenoh's
  default 10 s it is lowered to ``lease_ms`` (default 2 s; set it on both sides).

Every failure is a ``ZenohConfigError`` whose message is one line naming the file (or
``<inline>``) and the field. Zenoh's own error text is cleaned by ``zenoh_error_text`` (also
for errors of ``zenoh.open``): Rust source locations and debug wrappers are dropped, the
reason is kept.
"""

from __future__ import annotations

import ipaddress
import json
import re
import tempfile
from collections.abc import Mapping
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, Literal

import zenoh

Mode = Literal["peer", "client", "router"]
MODES: tuple[str, ...] = ("peer", "client", "router")
ZENOH_DEFAULT_LEASE_MS = 10_000
DEFAULT_LEASE_MS = 2_000
PEER_CONNECT_DELAY_MS = 200
_MAX_SOCKET_PATH = 100
_INLINE_KEYS = {
    "file",
    "mode",
    "listen",
    "connect",
    "lease_ms",
    "scouting_delay_ms",
    "allow_remote",
    "options",
}


class ZenohConfigError(ValueError):
    """A Zenoh config file or inline setting is invalid or not allowed (one-line message)."""

    def __init__(self, source: str, field_name: str, problem: str) -> None:
        self.source = source
        self.field_name = field_name
        self.problem = " ".join(problem.split())
        super().__init__(f"{source}: {field_name}: {self.problem}")


@dataclass(frozen=True, slots=True)
class ZenohSettings:
    """What a session needs; ``None`` means "keep the file's value, or the safe default".

    ``options`` are extra raw Zenoh keys (``"transport/shared_memory/enabled": False`` ...),
    inserted last; the safety checks run on the result.
    """

    file: str | None = None
    mode: Mode | None = None
    listen: tuple[str, ...] | None = None
    connect: tuple[str, ...] | None = None
    lease_ms: int = DEFAULT_LEASE_MS
    scouting_delay_ms: int | None = None
    allow_remote: bool = False
    options: Mapping[str, Any] = field(default_factory=dict)

    @classmethod
    def from_mapping(cls, data: Mapping[str, Any], source: str = "<inline>") -> ZenohSettings:
        """Settings from a YAML mapping, e.g. ``{mode: client, connect: [tcp/127.0.0.1:7447]}``."""
        if not isinstance(data, Mapping):
            raise ZenohConfigError(
                source, "zenoh", f"expected a mapping, got {type(data).__name__}"
            )
        unknown = sorted(set(data) - _INLINE_KEYS)
        if unknown:
            raise ZenohConfigError(
                source, unknown[0], f"unknown key (allowed: {', '.join(sorted(_INLINE_KEYS))})"
            )
        mode = data.get("mode")
        if mode is not None and mode not in MODES:
            raise ZenohConfigError(source, "mode", f"{mode!r} is not one of {', '.join(MODES)}")
        listen = _endpoint_list(data.get("listen"), source, "listen")
        connect = _endpoint_list(data.get("connect"), source, "connect")
        lease_ms = _int_field(data, "lease_ms", DEFAULT_LEASE_MS, source, minimum=100)
        delay = data.get("scouting_delay_ms")
        delay_ms = None if delay is None else _int_field(data, "scouting_delay_ms", 0, source, 0)
        allow_remote = data.get("allow_remote", False)
        if not isinstance(allow_remote, bool):
            raise ZenohConfigError(source, "allow_remote", "must be true or false")
        options = data.get("options", {}) or {}
        if not isinstance(options, Mapping):
            raise ZenohConfigError(source, "options", "must be a mapping of zenoh keys to values")
        file_value = data.get("file")
        if file_value is not None and not isinstance(file_value, str):
            raise ZenohConfigError(source, "file", "must be a path string")
        return cls(
            file=file_value,
            mode=mode,
            listen=listen,
            connect=connect,
            lease_ms=lease_ms,
            scouting_delay_ms=delay_ms,
            allow_remote=allow_remote,
            options=dict(options),
        )

    def with_overrides(
        self,
        *,
        mode: Mode | None = None,
        listen: tuple[str, ...] | None = None,
        connect: tuple[str, ...] | None = None,
    ) -> ZenohSettings:
        """A copy with the given fields replaced (``None`` keeps the current value)."""
        return replace(
            self,
            mode=mode if mode is not None else self.mode,
            listen=listen if listen is not None else self.listen,
            connect=connect if connect is not None else self.connect,
        )


def _int_field(data: Mapping[str, Any], key: str, default: int, source: str, minimum: int) -> int:
    value = data.get(key, default)
    if isinstance(value, bool) or not isinstance(value, int) or value < minimum:
        raise ZenohConfigError(source, key, f"must be an integer >= {minimum}, got {value!r}")
    return value


def _endpoint_list(value: object, source: str, name: str) -> tuple[str, ...] | None:
    if value is None:
        return None
    if isinstance(value, str):
        value = [value]
    if not isinstance(value, list | tuple) or not all(isinstance(item, str) for item in value):
        raise ZenohConfigError(source, name, "must be a list of endpoint strings")
    return tuple(value)


def socket_endpoint(directory: str | Path, name: str = "daemon") -> str:
    """``unixsock-stream/<directory>/<name>.sock``, or the same name in a short temp dir when
    that path is too long for a socket address (``sun_path`` holds 108 bytes; a margin is
    kept for Zenoh's own bookkeeping)."""
    path = Path(directory) / f"{name}.sock"
    if len(str(path)) > _MAX_SOCKET_PATH:
        path = Path(tempfile.mkdtemp(prefix="fp-")) / f"{name}.sock"
    return f"unixsock-stream/{path}"


def is_loopback_endpoint(endpoint: str) -> bool:
    """True for unix sockets and tcp/udp/quic/tls/ws endpoints on 127/8, ::1 or localhost."""
    locator = endpoint.split("#", 1)[0].split("?", 1)[0]
    if "/" not in locator:
        return False
    protocol, address = locator.split("/", 1)
    if protocol.startswith("unixsock"):
        return True
    host = address.rsplit(":", 1)[0] if ":" in address else address
    host = host.strip("[]")
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


_RUST_LOCATION = re.compile(r"\s+at\s+\S*?\.rs:\d+(?::\d+)?\.?")
_JSON5_WRAPPER = re.compile(
    r'Json5Err\(Message \{ msg: "(?P<msg>(?:[^"\\]|\\.)*)", location: '
    r"(?:Some\(Location \{ line: (?P<line>\d+), column: (?P<column>\d+) \}\)|None) \}\)"
)
_STR_WRAPPER = re.compile(r'\bStr\("(?P<msg>(?:[^"\\]|\\.)*)"\)')
_SINGLE_WRAPPER = re.compile(r"\bSingle\(([^()]*)\)")
_PEST_POSITION = re.compile(r"-->\s*(?P<line>\d+):(?P<column>\d+).*?\n\s*=\s*(?P<msg>[^\n]+)", re.S)


def _unescape(text: str) -> str:
    return text.replace("\\n", "\n").replace('\\"', '"').replace("\\\\", "\\")


def _parse_position(text: str) -> str:
    """json5 parse errors come as a pest drawing (``--> 1:2``, the line, ``= expected ...``)."""
    match = _PEST_POSITION.search(text)
    if match is None:
        return text
    return f"line {match['line']}, column {match['column']}: {match['msg'].strip()}"


def _json5_reason(match: re.Match[str]) -> str:
    reason = _parse_position(_unescape(match["msg"]))
    if match["line"] is not None and not reason.startswith("line "):
        reason += f" (line {match['line']}, column {match['column']})"
    return reason


def zenoh_error_text(error: BaseException | str, limit: int = 240) -> str:
    """Zenoh's error text as one line of its reason: Rust source locations (``at
    /root/.cargo/.../config.rs:86.``), debug wrappers (``Json5Err(Message {...})``,
    ``Str("...")``, ``Single(...)``) and json5 parser drawings are reduced to what they say."""
    text = str(error)
    text = _RUST_LOCATION.sub("", text)
    text = _JSON5_WRAPPER.sub(_json5_reason, text)
    text = _STR_WRAPPER.sub(lambda match: _unescape(match["msg"]), text)
    text = _SINGLE_WRAPPER.sub(r"\1", text)
    text = _parse_position(text)
    text = " ".join(text.split()).rstrip(".!").strip()
    return (text or type(error).__name__)[:limit]


def _one_line(error: BaseException) -> str:
    return zenoh_error_text(error)


def _load_file(path: str) -> zenoh.Config:
    file_path = Path(path)
    if not file_path.is_file():
        raise ZenohConfigError(path, "file", "not found")
    try:
        text = file_path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as error:
        raise ZenohConfigError(path, "file", f"unreadable: {_one_line(error)}") from None
    try:
        return zenoh.Config.from_json5(text)
    except zenoh.ZError as error:
        raise ZenohConfigError(path, "json5", _one_line(error)) from None


def _get(config: zenoh.Config, key: str) -> Any:
    return json.loads(config.get_json(key))


def _insert(config: zenoh.Config, key: str, value: object, source: str) -> None:
    try:
        config.insert_json5(key, json.dumps(value))
    except zenoh.ZError as error:
        raise ZenohConfigError(source, key, _one_line(error)) from None


def _effective_endpoints(value: object, mode: str) -> list[str]:
    if isinstance(value, dict):  # Zenoh allows per-mode lists: {router: [...], peer: [...]}
        value = value.get(mode, [])
    return [str(item) for item in value] if isinstance(value, list) else []


def build_config(settings: ZenohSettings) -> zenoh.Config:
    """A ``zenoh.Config`` from ``settings`` (and its ``file``), checked against the rules above."""
    source = settings.file or "<inline>"
    config = _load_file(settings.file) if settings.file else zenoh.Config()
    if settings.mode is not None:
        _insert(config, "mode", settings.mode, source)
    # inline settings without a file listen/connect nowhere unless told (never Zenoh's
    # default of all interfaces); with a file, None keeps the file's endpoints
    listen_value = settings.listen if settings.listen is not None or settings.file else ()
    connect_value = settings.connect if settings.connect is not None or settings.file else ()
    if listen_value is not None:
        _insert(config, "listen/endpoints", list(listen_value), source)
    if connect_value is not None:
        _insert(config, "connect/endpoints", list(connect_value), source)
    for key, value in settings.options.items():
        _insert(config, str(key), value, source)

    mode = _get(config, "mode") or "peer"
    multicast = _get(config, "scouting/multicast/enabled")
    if multicast is True:
        raise ZenohConfigError(
            source, "scouting/multicast/enabled", "must be false: multicast scouting is never used"
        )
    _insert(config, "scouting/multicast/enabled", False, source)

    listen = _effective_endpoints(_get(config, "listen/endpoints"), mode)
    connect = _effective_endpoints(_get(config, "connect/endpoints"), mode)
    if not settings.allow_remote:
        for name, endpoints in (("listen/endpoints", listen), ("connect/endpoints", connect)):
            for endpoint in endpoints:
                if not is_loopback_endpoint(endpoint):
                    raise ZenohConfigError(
                        source,
                        name,
                        f"{endpoint!r} is not loopback or a unix socket "
                        "(set allow_remote: true to use other hosts)",
                    )
    # pin the effective lists so Zenoh's per-mode defaults (all interfaces) never apply
    _insert(config, "listen/endpoints", listen, source)
    _insert(config, "connect/endpoints", connect, source)
    if mode == "client" and not connect:
        raise ZenohConfigError(source, "connect/endpoints", "a client needs at least one endpoint")

    if settings.scouting_delay_ms is not None:
        _insert(config, "scouting/delay", settings.scouting_delay_ms, source)
    elif _get(config, "scouting/delay") is None:
        delay_ms = PEER_CONNECT_DELAY_MS if mode == "peer" and connect else 0
        _insert(config, "scouting/delay", delay_ms, source)

    _confine_gossip(config, settings, source)
    if _get(config, "transport/link/tx/lease") == ZENOH_DEFAULT_LEASE_MS:
        _insert(config, "transport/link/tx/lease", settings.lease_ms, source)
    return config


def _unix_links_only(config: zenoh.Config) -> bool:
    protocols = _get(config, "transport/link/protocols")
    return (
        isinstance(protocols, list)
        and bool(protocols)
        and all(str(name).startswith("unixsock") for name in protocols)
    )


def _confine_gossip(config: zenoh.Config, settings: ZenohSettings, source: str) -> None:
    """Gossip off unless configured; configured on only where learned links stay local."""
    gossip = _get(config, "scouting/gossip/enabled")
    if gossip is None:
        _insert(config, "scouting/gossip/enabled", False, source)
    elif gossip is True and not settings.allow_remote and not _unix_links_only(config):
        raise ZenohConfigError(
            source,
            "scouting/gossip/enabled",
            "gossip links to endpoints learned from other peers, which the loopback rule "
            'cannot check: leave it off, set transport/link/protocols: ["unixsock-stream"], '
            "or set allow_remote: true",
        )


def settings_from(
    value: str | Path | Mapping[str, Any] | ZenohSettings | None,
) -> ZenohSettings:
    """``ZenohSettings`` from a json5 path, a YAML mapping, settings or ``None`` (lone peer)."""
    if value is None:
        return ZenohSettings(mode="peer", listen=(), connect=())
    if isinstance(value, ZenohSettings):
        return value
    if isinstance(value, str | Path):
        return ZenohSettings(file=str(value))
    return ZenohSettings.from_mapping(value)


def describe(config: zenoh.Config) -> dict[str, Any]:
    """The safety-relevant keys of a built config (for logs, docs and tests)."""
    keys = (
        "mode",
        "listen/endpoints",
        "connect/endpoints",
        "scouting/multicast/enabled",
        "scouting/gossip/enabled",
        "scouting/delay",
        "transport/link/tx/lease",
    )
    return {key: _get(config, key) for key in keys}
