"""``InMemoryBus``: the ``Bus`` fake, synchronous and in-process, with Zenoh matching semantics."""

from __future__ import annotations

import threading
from collections.abc import Callable
from dataclasses import dataclass

from fare_patrol.daemon.bus.base import (
    BusClosedError,
    LivelinessHandler,
    QueryHandler,
    SampleHandler,
    Subscription,
    key_matches,
)


@dataclass
class _Handle:
    bus: InMemoryBus
    table: str
    entry: tuple[str, object]

    def undeclare(self) -> None:
        self.bus._remove(self.table, self.entry)


class InMemoryBus:
    """A synchronous in-process bus with Zenoh matching semantics; a fake for unit tests.

    Several ``InMemoryBus`` objects created with the same ``hub`` see each other, like
    sessions on one network; ``close()`` drops that session's tokens (liveliness DELETE).
    """

    def __init__(self, hub: InMemoryHub | None = None) -> None:
        self.hub = hub or InMemoryHub()
        self.callback_errors = 0
        self.closed = False
        self._mine: list[tuple[str, tuple[str, object]]] = []

    def _add(self, table: str, entry: tuple[str, object]) -> _Handle:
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

    def publish(self, key_expr: str, payload: bytes) -> None:
        if self.closed:
            raise BusClosedError("bus closed")
        for pattern, handler in self.hub.entries("sub"):
            if key_matches(pattern, key_expr) or key_matches(key_expr, pattern):
                self._call(handler, key_expr, bytes(payload))  # type: ignore[arg-type]

    def subscribe(
        self, key_expr: str, handler: SampleHandler, *, queue_size: int = 0
    ) -> Subscription:
        """Delivery is synchronous in the publisher's thread; ``queue_size`` is ignored."""
        return self._add("sub", (key_expr, handler))

    def declare_queryable(self, key_expr: str, handler: QueryHandler) -> Subscription:
        return self._add("queryable", (key_expr, handler))

    def get(self, selector: str, payload: bytes = b"", timeout_s: float = 2.0) -> list[bytes]:
        key = selector.split("?", 1)[0]
        replies: list[bytes] = []
        for pattern, handler in self.hub.entries("queryable"):
            if key_matches(pattern, key) or key_matches(key, pattern):
                reply = self._call(handler, pattern, bytes(payload))  # type: ignore[arg-type]
                if isinstance(reply, bytes):
                    replies.append(reply)
        return replies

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
        self._lock = threading.Lock()
        self._tables: dict[str, list[tuple[str, object]]] = {}

    def add(self, table: str, entry: tuple[str, object]) -> None:
        with self._lock:
            self._tables.setdefault(table, []).append(entry)

    def remove(self, table: str, entry: tuple[str, object]) -> None:
        with self._lock:
            if entry in self._tables.get(table, []):
                self._tables[table].remove(entry)

    def entries(self, table: str) -> list[tuple[str, object]]:
        with self._lock:
            return list(self._tables.get(table, []))
