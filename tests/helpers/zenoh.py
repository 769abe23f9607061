"""Shared helpers for tests over real Zenoh on this machine (import from any test module).

* ``unix_endpoint(tmp_path, name)``: a ``unixsock-stream/...`` endpoint unique to the test, so
  parallel test runs never collide (no TCP ports at all).
* ``listener(endpoint)`` / ``connector(endpoint)``: ``ZenohSettings`` of a peer that listens on
  / connects to ``endpoint`` (multicast scouting off, loopback only, 1 s lease).
* ``TIMESTAMPING``: the option cached publishers need (``open_pair(..., options=TIMESTAMPING)``).
* ``open_pair(tmp_path)``: two linked ``ZenohBus`` sessions ``(listening, connecting)``; the
  caller closes them (or uses the ``bus_pair`` fixture pattern shown in tests/daemon/test_bus.py).
* ``wait_until(cond, timeout_s)``: bounded polling; returns ``True`` as soon as ``cond()`` is
  true, ``False`` at the deadline. Use it for every wait on a real event: ``assert
  wait_until(lambda: len(got) == 3, 2.0)``.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from pathlib import Path

from fare_patrol.daemon.bus.zenoh import ZenohBus
from fare_patrol.daemon.bus.zenoh_config import ZenohSettings, socket_endpoint

TEST_LEASE_MS = 1000


def unix_endpoint(tmp_path: Path, name: str = "zenoh") -> str:
    """``unixsock-stream/<tmp_path>/<name>.sock`` (a short temp dir when that path is too long)."""
    return socket_endpoint(tmp_path, name)


TIMESTAMPING = {"timestamping/enabled": True}
"""Session option that cached (transient-local) publishers need (PLATFORM.md §1.8)."""


def listener(endpoint: str, mode: str = "peer", options: dict | None = None) -> ZenohSettings:  # type: ignore[type-arg]
    return ZenohSettings(
        mode=mode,  # type: ignore[arg-type]
        listen=(endpoint,),
        connect=(),
        lease_ms=TEST_LEASE_MS,
        options=dict(options or {}),
    )


def connector(endpoint: str, mode: str = "peer", options: dict | None = None) -> ZenohSettings:  # type: ignore[type-arg]
    return ZenohSettings(
        mode=mode,  # type: ignore[arg-type]
        listen=(),
        connect=(endpoint,),
        lease_ms=TEST_LEASE_MS,
        options=dict(options or {}),
    )


def wait_until(cond: Callable[[], object], timeout_s: float, interval_s: float = 0.005) -> bool:
    """Poll ``cond`` until it is truthy or ``timeout_s`` passed; bounded, never raises."""
    deadline = time.monotonic() + timeout_s
    while True:
        if cond():
            return True
        if time.monotonic() >= deadline:
            return False
        time.sleep(interval_s)


def open_pair(
    tmp_path: Path,
    name: str = "pair",
    options: dict | None = None,  # type: ignore[type-arg]
) -> tuple[ZenohBus, ZenohBus]:
    """A listening and a connecting peer, linked (waits up to 5 s for the link); ``options``
    are extra Zenoh keys for both (e.g. ``TIMESTAMPING``)."""
    endpoint = unix_endpoint(tmp_path, name)
    first = ZenohBus.open(listener(endpoint, options=options))
    try:
        second = ZenohBus.open(connector(endpoint, options=options))
    except Exception:
        first.close()
        raise
    if not wait_until(lambda: first.peers() and second.peers(), 5.0):
        first.close()
        second.close()
        raise TimeoutError(f"zenoh peers on {endpoint} did not link within 5 s")
    return first, second
