"""The richer half of the Bus seam (attachments, deferred queries, cached publishers,
liveliness get), the same checks on InMemoryBus and on ZenohBus over real Zenoh."""

from __future__ import annotations

import threading
from collections.abc import Iterator
from pathlib import Path

import pytest

from fare_patrol.daemon.bus.base import Bus, Consolidation, Query, QueryTarget, Sample
from fare_patrol.daemon.bus.memory import InMemoryBus, InMemoryHub
from tests.helpers.zenoh import TIMESTAMPING, open_pair, wait_until


@pytest.fixture(params=["memory", "zenoh"])
def pair(request: pytest.FixtureRequest, tmp_path: Path) -> Iterator[tuple[Bus, Bus]]:
    if request.param == "memory":
        hub = InMemoryHub()
        first: Bus = InMemoryBus(hub)
        second: Bus = InMemoryBus(hub)
    else:
        first, second = open_pair(tmp_path, "rich", options=TIMESTAMPING)
    try:
        yield first, second
    finally:
        second.close()
        first.close()


def settle(first: Bus, second: Bus) -> None:
    """Wait until what ``first`` and ``second`` declared so far is known to the other side:
    declarations travel in order, so a token declared last and seen means the rest is too."""
    for one, other in ((first, second), (second, first)):
        key = f"settle/{one.zid}/{len(one.liveliness_get('settle/**', 1.0))}"
        one.declare_token(key)
        assert wait_until(lambda k=key, o=other: k in o.liveliness_get("settle/**", 1.0), 5.0)


def test_put_with_attachment_reaches_sample_and_plain_subscribers(pair: tuple[Bus, Bus]) -> None:
    server, client = pair
    samples: list[Sample] = []
    plain: list[bytes] = []
    client.subscribe_samples("nav/x", samples.append)
    client.subscribe("nav/x", lambda _k, p: plain.append(p))
    settle(client, server)
    server.put("nav/x", b"\x00\x01", attachment=b"att")
    server.publish("nav/x", b"no-att")
    assert wait_until(lambda: len(samples) == 2 and len(plain) == 2, 5.0)
    assert samples[0] == Sample("nav/x", b"\x00\x01", b"att")
    assert samples[1].attachment is None
    assert plain == [b"\x00\x01", b"no-att"]


def test_deferred_query_is_answered_later_from_another_thread(pair: tuple[Bus, Bus]) -> None:
    server, client = pair
    held: list[Query] = []
    release = threading.Event()

    def later(query: Query) -> None:
        release.wait(5.0)
        query.reply(b"late:" + query.payload, attachment=query.attachment)
        query.finish()
        query.reply(b"after finish is ignored")

    def on_query(query: Query) -> None:
        held.append(query)
        threading.Thread(target=later, args=(query,), daemon=True).start()

    server.declare_deferred_queryable("nav/q", on_query)
    settle(server, client)
    threading.Timer(0.2, release.set).start()
    result = client.query(
        "nav/q",
        b"p",
        attachment=b"seq",
        timeout_s=5.0,
        target=QueryTarget.ALL_COMPLETE,
        consolidation=Consolidation.NONE,
    )
    assert not result.timed_out
    assert [(r.payload, r.attachment, r.ok) for r in result.replies] == [(b"late:p", b"seq", True)]
    assert held[0].finished


def test_query_times_out_and_error_replies_are_kept(pair: tuple[Bus, Bus]) -> None:
    server, client = pair
    server.declare_deferred_queryable("nav/never", lambda q: None)  # never finished

    def refuse(query: Query) -> None:
        query.reply_err(b"refused")
        query.finish()

    server.declare_deferred_queryable("nav/err", refuse)
    settle(server, client)
    silent = client.query("nav/never", b"x", timeout_s=0.3)
    assert silent.timed_out and silent.ok == ()
    refused = client.query("nav/err", b"x", timeout_s=5.0)
    assert not refused.timed_out
    assert [(r.payload, r.ok) for r in refused.replies] == [(b"refused", False)]


def test_cached_publisher_serves_late_subscribers(pair: tuple[Bus, Bus]) -> None:
    server, client = pair
    publisher = server.declare_cached_publisher("nav/status", history=1)
    publisher.put(b"old")
    publisher.put(b"latest", attachment=b"a")
    late: list[Sample] = []
    plain: list[Sample] = []
    client.subscribe_samples("nav/status", late.append, history=1)
    client.subscribe_samples("nav/status", plain.append)
    settle(client, server)
    assert wait_until(lambda: len(late) == 1, 5.0)
    assert (late[0].payload, late[0].attachment) == (b"latest", b"a")
    publisher.put(b"next")
    assert wait_until(lambda: len(late) == 2 and len(plain) == 1, 5.0)
    assert late[1].payload == plain[0].payload == b"next"


def test_liveliness_get_lists_live_tokens(pair: tuple[Bus, Bus]) -> None:
    server, client = pair
    token = server.declare_token("@ros2_lv/0/z1/1/1/NN/%/%/node")
    assert wait_until(lambda: client.liveliness_get("@ros2_lv/0/**", 1.0) != [], 5.0)
    assert client.liveliness_get("@ros2_lv/0/**", 1.0) == ["@ros2_lv/0/z1/1/1/NN/%/%/node"]
    token.undeclare()
    assert wait_until(lambda: client.liveliness_get("@ros2_lv/0/**", 1.0) == [], 5.0)
    assert int(client.zid, 16) > 0  # a zid is hex text
