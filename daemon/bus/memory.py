"""``InMemoryBus``: the ``Bus`` fake, synchronous and in-process, with Zenoh matching semantics."""

from __future__ import annotations

import secrets
import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field

from fare_patrol.daemon.bus.base import (
    BusClosedError,
    CachedPublisher,
    Consolidation,
    DeferredQueryHandler,
    LivelinessHandler,
    QueryHandler,
    QueryResult,
    QueryTarget,
    Reply,
    Sample,
    SampleCallback,
    SampleHandler,
    Subscription,
    key_matches,
)


def _intersects(first: str, second: str) -> bool:
    return key_matches(first, second) or key_matches(second, first)


@dataclass
class _Handle:
    bus: InMemoryBus
    table: str
    entry: tuple[str, object]

    def undeclare(self) -> None:
        self.bus._remove(self.table, self.entry)


@dataclass(eq=False)
class _SampleSub:
    """A subscriber: its handler, and whether it wants history from cached publishers."""

    handler: SampleCallback
    history: int


@dataclass(eq=False)
class _Cache:
    """A cached publisher's latest samples (shared through the hub)."""

    key_expr: str
    history: int
    samples: deque[Sample] = field(default_factory=deque)


class _MemoryQuery:
    """A ``Query`` whose replies are collected until ``finish()`` (or the querier's timeout)."""

    def __init__(
        self, key_expr: str, payload: bytes, attachment: bytes | None, parameters: str
    ) -> None:
        self.key_expr = key_expr
        self.payload = payload
        self.attachment = attachment
        self.parameters = parameters
        self.replies: list[Reply] = []
        self.done = threading.Event()
        self._lock = threading.Lock()

    @property
    def finished(self) -> bool:
        return self.done.is_set()

    def reply(self, payload: bytes, *, attachment: bytes | None = None) -> None:
        with self._lock:
            if not self.done.is_set():
                self.replies.append(Reply(self.key_expr, bytes(payload), attachment))

    def reply_err(self, payload: bytes) -> None:
        with self._lock:
            if not self.done.is_set():
                self.replies.append(Reply(self.key_expr, bytes(payload), None, ok=False))

    def finish(self) -> None:
        self.done.set()


class _MemoryCachedPublisher:
    def __init__(self, bus: InMemoryBus, cache: _Cache, handle: _Handle) -> None:
        self._bus = bus
        self._cache = cache
        self._handle = handle

    def put(self, payload: bytes, *, attachment: bytes | None = None) -> None:
        sample = Sample(self._cache.key_expr, bytes(payload), attachment)
        with self._bus.hub.lock:
            self._cache.samples.append(sample)
            while len(self._cache.samples) > self._cache.history:
                self._cache.samples.popleft()
        self._bus.put(self._cache.key_expr, payload, attachment=attachment)

    def undeclare(self) -> None:
        self._handle.undeclare()


class InMemoryBus:
    """A synchronous in-process bus with Zenoh matching semantics; a fake for unit tests.

    Several ``InMemoryBus`` objects created with the same ``hub`` see each other, like
    sessions on one network; ``close()`` drops that session's tokens (liveliness DELETE).
    Delivery is synchronous in the caller's thread. A deferred query blocks the querier until
    every queryable reached has finished it, or ``timeout_s`` passed (wall time).
    """

    def __init__(self, hub: InMemoryHub | None = None) -> None:
        self.hub = hub or InMemoryHub()
        self.callback_errors = 0
        self.closed = False
        self._zid = secrets.token_hex(16)
        self._mine: list[tuple[str, tuple[str, object]]] = []

    @property
    def zid(self) -> str:
        return self._zid

    def _add(self, table: str, entry: tuple[str, object]) -> _Handle:
        if self.closed:
            raise BusClosedError("bus closed")
        self.hub.add(table, entry)
        self._mine.append((table, entry))
        return _Handle(self, table, entry)

    def _remove(self, table: str, entry: tuple[str, object]) -> None:
        if (table, entry) in self._mine:
            self._mine.remove((table, entry))
            self.hub.remove(table, entry)

    def _call(self, handler: Callable[..., object], *args: object) -> object:
        try:
            return handler(*args)
        except Exception:  # noqa: BLE001 - a callback must never break the transport
            self.callback_errors += 1
            return None

    # --- publish / subscribe ------------------------------------------------------------
    def publish(self, key_expr: str, payload: bytes) -> None:
        self.put(key_expr, payload)

    def put(self, key_expr: str, payload: bytes, *, attachment: bytes | None = None) -> None:
        if self.closed:
            raise BusClosedError("bus closed")
        sample = Sample(key_expr, bytes(payload), attachment)
        for pattern, subscriber in self.hub.entries("sub"):
            if _intersects(pattern, key_expr):
                assert isinstance(subscriber, _SampleSub)
                self._call(subscriber.handler, sample)

    def subscribe(
        self, key_expr: str, handler: SampleHandler, *, queue_size: int = 0
    ) -> Subscription:
        """Delivery is synchronous in the publisher's thread; ``queue_size`` is ignored."""
        return self.subscribe_samples(key_expr, lambda s: handler(s.key_expr, s.payload))

    def subscribe_samples(
        self, key_expr: str, handler: SampleCallback, *, queue_size: int = 0, history: int = 0
    ) -> Subscription:
        subscriber = _SampleSub(handler, history)
        handle = self._add("sub", (key_expr, subscriber))
        if history > 0:
            for pattern, cache in self.hub.entries("cache"):
                assert isinstance(cache, _Cache)
                if _intersects(pattern, key_expr):
                    with self.hub.lock:
                        samples = list(cache.samples)[-history:]
                    for sample in samples:
                        self._call(handler, sample)
        return handle

    def declare_cached_publisher(self, key_expr: str, *, history: int = 1) -> CachedPublisher:
        cache = _Cache(key_expr, max(1, history))
        handle = self._add("cache", (key_expr, cache))
        return _MemoryCachedPublisher(self, cache, handle)

    # --- queries ------------------------------------------------------------------------
    def declare_queryable(self, key_expr: str, handler: QueryHandler) -> Subscription:
        def deferred(query: _MemoryQuery) -> None:
            reply = handler(key_expr, query.payload)
            if isinstance(reply, bytes):
                query.reply(reply)
            query.finish()

        return self._add("queryable", (key_expr, deferred))

    def declare_deferred_queryable(
        self, key_expr: str, handler: DeferredQueryHandler, *, complete: bool = True
    ) -> Subscription:
        return self._add("queryable", (key_expr, handler))

    def get(self, selector: str, payload: bytes = b"", timeout_s: float = 2.0) -> list[bytes]:
        result = self.query(selector, payload, timeout_s=timeout_s)
        return [reply.payload for reply in result.ok]

    def query(
        self,
        selector: str,
        payload: bytes = b"",
        *,
        attachment: bytes | None = None,
        timeout_s: float,
        target: QueryTarget = QueryTarget.BEST_MATCHING,
        consolidation: Consolidation = Consolidation.AUTO,
    ) -> QueryResult:
        """Every matching queryable is asked (``target`` and ``consolidation`` are ignored)."""
        if self.closed:
            raise BusClosedError("bus closed")
        key, _, parameters = selector.partition("?")
        queries: list[_MemoryQuery] = []
        for pattern, handler in self.hub.entries("queryable"):
            if _intersects(pattern, key):
                query = _MemoryQuery(key, bytes(payload), attachment, parameters)
                queries.append(query)
                try:
                    handler(query)  # type: ignore[operator]
                except Exception:  # noqa: BLE001 - a callback must never break the transport
                    self.callback_errors += 1
                    query.finish()
        deadline = time.monotonic() + timeout_s
        timed_out = False
        for query in queries:
            if not query.done.wait(max(0.0, deadline - time.monotonic())):
                timed_out = True
        replies: list[Reply] = []
        for query in queries:
            query.finish()  # late replies are ignored, as after a Zenoh timeout
            replies.extend(query.replies)
        return QueryResult(tuple(replies), timed_out)

    # --- liveliness ---------------------------------------------------------------------
    def declare_token(self, key_expr: str) -> Subscription:
        handle = self._add("token", (key_expr, None))
        self._notify_liveliness(key_expr, True)
        return _TokenHandle(handle, self, key_expr)

    def watch_liveliness(self, key_expr: str, handler: LivelinessHandler) -> Subscription:
        handle = self._add("liveliness", (key_expr, handler))
        for token_key, _ in self.hub.entries("token"):
            if key_matches(key_expr, token_key):
                self._call(handler, token_key, True)
        return handle

    def liveliness_get(self, key_expr: str, timeout_s: float = 2.0) -> list[str]:
        return [key for key, _ in self.hub.entries("token") if key_matches(key_expr, key)]

    def _notify_liveliness(self, token_key: str, alive: bool) -> None:
        for pattern, handler in self.hub.entries("liveliness"):
            if key_matches(pattern, token_key):
                self._call(handler, token_key, alive)  # type: ignore[arg-type]

    def close(self) -> None:
        if self.closed:
            return
        for table, entry in list(self._mine):
            self._remove(table, entry)
            if table == "token":
                self._notify_liveliness(entry[0], False)
        self.closed = True


@dataclass
class _TokenHandle:
    handle: _Handle
    bus: InMemoryBus
    key_expr: str

    def undeclare(self) -> None:
        self.handle.undeclare()
        self.bus._notify_liveliness(self.key_expr, False)


class InMemoryHub:
    """The shared "network" of ``InMemoryBus`` sessions."""

    def __init__(self) -> None:
        self.lock = threading.RLock()
        self._tables: dict[str, list[tuple[str, object]]] = {}

    def add(self, table: str, entry: tuple[str, object]) -> None:
        with self.lock:
            self._tables.setdefault(table, []).append(entry)

    def remove(self, table: str, entry: tuple[str, object]) -> None:
        with self.lock:
            if entry in self._tables.get(table, []):
                self._tables[table].remove(entry)

    def entries(self, table: str) -> list[tuple[str, object]]:
        with self.lock:
            return list(self._tables.get(table, []))
