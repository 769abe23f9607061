"""The messaging seam: a small ``Bus`` protocol over key expressions (Zenoh semantics).

A bus carries raw bytes; encoding/decoding is ``daemon.protocol``'s job. Callbacks receive
``(key_expr, payload)`` and run on a bus thread: they must not block. An exception raised by a
callback is caught, counted in ``callback_errors`` and never propagates into the transport.

Implementations: ``daemon.bus.zenoh.ZenohBus`` (real Zenoh) and the fake beside it,
``daemon.bus.memory.InMemoryBus`` (unit tests only; integration tests use real Zenoh on
loopback). This module imports no Zenoh.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Protocol

SampleHandler = Callable[[str, bytes], None]
"""``handler(key_expr, payload)``."""
QueryHandler = Callable[[str, bytes], bytes | None]
"""``handler(key_expr, payload) -> reply payload`` (``None``: no reply)."""
LivelinessHandler = Callable[[str, bool], None]
"""``handler(token_key, alive)``."""


class Subscription(Protocol):
    def undeclare(self) -> None: ...


class BusClosedError(RuntimeError):
    """The bus was closed; nothing can be published or declared on it any more."""


class Bus(Protocol):
    """Publish/subscribe, queries and liveliness over key expressions (Zenoh semantics)."""

    def publish(self, key_expr: str, payload: bytes) -> None: ...

    def subscribe(
        self, key_expr: str, handler: SampleHandler, *, queue_size: int = 0
    ) -> Subscription:
        """``handler(key, payload)`` per sample; ``queue_size > 0``: a slow consumer's ring."""
        ...

    def declare_queryable(self, key_expr: str, handler: QueryHandler) -> Subscription: ...

    def get(self, selector: str, payload: bytes = b"", timeout_s: float = 2.0) -> list[bytes]:
        """Replies of every matching queryable (errors and timeouts are left out)."""
        ...

    def declare_token(self, key_expr: str) -> Subscription:
        """A liveliness token, alive until ``undeclare()`` or the bus closes."""
        ...

    def watch_liveliness(self, key_expr: str, handler: LivelinessHandler) -> Subscription:
        """``handler(key, True)`` for tokens present now and appearing later; ``False``: gone."""
        ...

    def close(self) -> None: ...


def key_matches(pattern: str, key: str) -> bool:
    """Zenoh key-expression matching for ``*`` (one chunk) and ``**`` (any chunks)."""
    return _match(pattern.split("/"), key.split("/"))


def _match(pattern: list[str], key: list[str]) -> bool:
    if not pattern:
        return not key
    head = pattern[0]
    if head == "**":
        return any(_match(pattern[1:], key[index:]) for index in range(len(key) + 1))
    if not key:
        return False
    if head == "*" or head == key[0]:
        return _match(pattern[1:], key[1:])
    return False
