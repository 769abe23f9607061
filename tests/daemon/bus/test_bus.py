"""daemon.bus: InMemoryBus semantics, and ZenohBus over real Zenoh on a unix socket."""

from __future__ import annotations

import threading
import time
from collections.abc import Iterator
from pathlib import Path

import pytest

from fare_patrol.daemon.bus.base import BusClosedError, key_matches
from fare_patrol.daemon.bus.memory import InMemoryBus, InMemoryHub
from fare_patrol.daemon.bus.zenoh import ZenohBus
from tests.helpers.zenoh import open_pair, wait_until


@pytest.mark.parametrize(
    ("pattern", "key", "expected"),
    [
        ("fare/r1/bridge/pose", "fare/r1/bridge/pose", True),
        ("fare/*/bridge/pose", "fare/r1/bridge/pose", True),
        ("fare/**", "fare/r1/bridge/pose", True),
        ("fare/*/alive/**", "fare/r1/alive/bridge", True),
        ("fare/*/bridge", "fare/r1/bridge/pose", False),
        ("fare/r2/**", "fare/r1/bridge/pose", False),
    ],
)
def test_key_matching(pattern: str, key: str, expected: bool) -> None:
    assert key_matches(pattern, key) is expected


def test_in_memory_bus_pubsub_query_liveliness_and_errors() -> None:
    hub = InMemoryHub()
    a, b = InMemoryBus(hub), InMemoryBus(hub)
    got: list[tuple[str, bytes]] = []
    a.subscribe("fare/*/x", lambda k, p: got.append((k, p)))
    a.subscribe("fare/*/x", lambda k, p: 1 / 0)
    b.publish("fare/r1/x", b"1")
    assert got == [("fare/r1/x", b"1")]
    assert b.callback_errors == 1
    a.declare_queryable("fare/r1/q", lambda k, p: b"re:" + p)
    assert b.get("fare/r1/q", b"z") == [b"re:z"]
    seen: list[tuple[str, bool]] = []
    token = b.declare_token("fare/r1/alive/bridge")
    a.watch_liveliness("fare/*/alive/**", lambda k, alive: seen.append((k, alive)))
    token.undeclare()
    b.declare_token("fare/r1/alive/bridge")
    b.close()
    assert seen == [
        ("fare/r1/alive/bridge", True),
        ("fare/r1/alive/bridge", False),
        ("fare/r1/alive/bridge", True),
        ("fare/r1/alive/bridge", False),
    ]
    with pytest.raises(BusClosedError):
        b.publish("fare/r1/x", b"2")


@pytest.fixture
def zenoh_pair(tmp_path: Path) -> Iterator[tuple[ZenohBus, ZenohBus]]:
    first, second = open_pair(tmp_path)
    yield first, second
    second.close()
    first.close()


def test_zenoh_bus_pubsub_with_failing_callback(zenoh_pair: tuple[ZenohBus, ZenohBus]) -> None:
    a, b = zenoh_pair
    got: list[tuple[str, bytes]] = []
    a.subscribe("fare/*/bridge/pose", lambda k, p: got.append((k, p)))
    a.subscribe("fare/*/bridge/pose", lambda k, p: 1 / 0)
    ring: list[bytes] = []
    a.subscribe("fare/r1/bridge/pose", lambda k, p: ring.append(p), queue_size=8)
    assert wait_until(lambda: b.has_subscribers("fare/r1/bridge/pose"), 2.0)
    for index in range(5):
        b.publish("fare/r1/bridge/pose", str(index).encode())
    assert wait_until(lambda: len(got) == 5 and len(ring) == 5, 3.0)
    assert [p for _, p in got] == [b"0", b"1", b"2", b"3", b"4"]
    assert got[0][0] == "fare/r1/bridge/pose"
    assert wait_until(lambda: a.callback_errors == 5, 2.0)
    assert "ZeroDivisionError" in a.last_callback_error
    assert list(b._publishers) == ["fare/r1/bridge/pose"]  # declared once, cached


def test_zenoh_bus_query_and_liveliness(zenoh_pair: tuple[ZenohBus, ZenohBus]) -> None:
    a, b = zenoh_pair
    a.declare_queryable("fare/r1/patrol/status", lambda k, p: b"status:" + p)
    a.declare_queryable("fare/r1/patrol/plan", lambda k, p: None)  # no reply
    assert wait_until(lambda: b.get("fare/r1/patrol/status", b"q", timeout_s=1.0), 3.0)
    assert b.get("fare/r1/patrol/status", b"q", timeout_s=1.0) == [b"status:q"]
    assert b.get("fare/r1/patrol/plan", timeout_s=0.3) == []
    seen: list[tuple[str, bool]] = []
    token = b.declare_token("fare/r1/alive/bridge")
    del token  # the bus keeps it alive
    a.watch_liveliness("fare/*/alive/**", lambda k, alive: seen.append((k, alive)))
    assert wait_until(lambda: ("fare/r1/alive/bridge", True) in seen, 3.0)  # history
    b.close()
    assert wait_until(lambda: ("fare/r1/alive/bridge", False) in seen, 3.0)
    with pytest.raises(BusClosedError):
        b.publish("fare/r1/x", b"")
    b.close()  # idempotent


def test_slow_ring_consumer_does_not_block_fast_subscriber(
    zenoh_pair: tuple[ZenohBus, ZenohBus],
) -> None:
    a, b = zenoh_pair
    release = threading.Event()
    slow: list[bytes] = []
    fast: list[float] = []

    def slow_handler(_key: str, payload: bytes) -> None:
        release.wait(2.0)
        slow.append(payload)

    a.subscribe("fare/r1/burst", slow_handler, queue_size=4)
    a.subscribe("fare/r1/other", lambda k, p: fast.append(time.monotonic() - float(p)))
    assert wait_until(lambda: b.has_subscribers("fare/r1/other"), 2.0)
    for index in range(400):
        b.publish("fare/r1/burst", str(index).encode())
    b.publish("fare/r1/other", repr(time.monotonic()).encode())
    assert wait_until(lambda: len(fast) == 1, 2.0)
    assert fast[0] < 0.5  # not stuck behind the slow consumer's burst
    release.set()
    assert wait_until(lambda: len(slow) >= 4, 3.0)
    assert len(slow) < 400  # the ring dropped the old ones
    a.close()  # joins the reader thread
    assert not any(t.name.startswith("bus-ring") and t.is_alive() for t in threading.enumerate())


def test_congestion_control_is_drop_unless_the_key_is_a_block_key(tmp_path: Path) -> None:
    import zenoh

    bus = ZenohBus.open(None, block_keys=("fare/*/bridge/goal",))
    try:
        bus.publish("fare/r1/bridge/goal", b"g")
        bus.publish("fare/r1/bridge/pose", b"p")
        assert bus._publishers["fare/r1/bridge/goal"].congestion_control == (
            zenoh.CongestionControl.BLOCK
        )
        assert bus._publishers["fare/r1/bridge/pose"].congestion_control == (
            zenoh.CongestionControl.DROP
        )
    finally:
        bus.close()
