"""The messaging seam: a small ``Bus`` protocol over key expressions (Zenoh semantics).

A bus carries raw bytes; encoding/decoding is ``daemon.protocol``'s job. Callbacks receive
``(key_expr, payload)`` and run on a bus thread: they must not block. An exception raised by a
callback is caught, counted in ``callback_errors`` and never propagates into the transport.

The richer half of the seam serves wire contracts that are not ours (ROS 2 over Zenoh, see
``daemon.protocol.ros2``): ``put`` with an attachment, ``subscribe_samples`` receiving
``Sample`` (payload + attachment, optionally with late-joiner history from cached
publishers), ``query`` with payload, attachment, target, consolidation and an explicit
timeout returning ``Reply`` values (ok or error, with attachments), deferred queryables whose
``Query`` is answered later from any thread and then ``finish()``-ed, cached publishers
(transient-local topics), and ``liveliness_get``.

Implementations: ``daemon.bus.zenoh.ZenohBus`` (real Zenoh) and the fake beside it,
``daemon.bus.memory.InMemoryBus`` (unit tests only; integration tests use real Zenoh on
loopback). This module imports no Zenoh.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from enum import StrEnum
from typing import Protocol

SampleHandler = Callable[[str, bytes], None]
"""``handler(key_expr, payload)``."""
QueryHandler = Callable[[str, bytes], bytes | None]
"""``handler(key_expr, payload) -> reply payload`` (``None``: no reply)."""
LivelinessHandler = Callable[[str, bool], None]
"""``handler(token_key, alive)``."""


class Subscription(Protocol):
    def undeclare(self) -> None: ...


def undeclare_all(handles: list[Subscription]) -> None:
    """Undeclare every handle and empty the list; a handle whose session is already closed
    is skipped (closing goes on)."""
    for handle in handles:
        try:
            handle.undeclare()
        except Exception:  # noqa: BLE001 - the session may already be closed
            pass
    handles.clear()


@dataclass(frozen=True, slots=True)
class Sample:
    """A received publication: key, payload and the sender's attachment (``None``: none)."""

    key_expr: str
    payload: bytes
    attachment: bytes | None = None


SampleCallback = Callable[[Sample], None]


@dataclass(frozen=True, slots=True)
class Reply:
    """One reply to a ``query``: ``ok`` with a payload, or an error (``ok=False``)."""

    key_expr: str
    payload: bytes
    attachment: bytes | None = None
    ok: bool = True


@dataclass(frozen=True, slots=True)
class QueryResult:
    """What a ``query`` got: the replies, and whether it ended by its timeout."""

    replies: tuple[Reply, ...]
    timed_out: bool = False

    @property
    def ok(self) -> tuple[Reply, ...]:
        return tuple(reply for reply in self.replies if reply.ok)


class QueryTarget(StrEnum):
    """Which queryables a query reaches (Zenoh ``QueryTarget``)."""

    BEST_MATCHING = "best_matching"
    ALL = "all"
    ALL_COMPLETE = "all_complete"


class Consolidation(StrEnum):
    """How replies are consolidated (Zenoh ``ConsolidationMode``)."""

    AUTO = "auto"
    NONE = "none"
    MONOTONIC = "monotonic"
    LATEST = "latest"


class Query(Protocol):
    """A query received by a deferred queryable.

    Answer with ``reply`` / ``reply_err`` (any number, from any thread, now or later), then
    ``finish()`` it: the querier's ``query`` returns once every queryable reached has
    finished (or at its timeout). ``finish`` is idempotent; replying after it is ignored.
    """

    @property
    def key_expr(self) -> str: ...

    @property
    def payload(self) -> bytes: ...

    @property
    def attachment(self) -> bytes | None: ...

    @property
    def parameters(self) -> str: ...

    @property
    def finished(self) -> bool: ...

    def reply(self, payload: bytes, *, attachment: bytes | None = None) -> None: ...

    def reply_err(self, payload: bytes) -> None: ...

    def finish(self) -> None: ...


DeferredQueryHandler = Callable[[Query], None]
"""``handler(query)``: must not block; keep the query to answer it later."""


class CachedPublisher(Protocol):
    """A publisher that keeps its latest samples for late joiners (transient local)."""

    def put(self, payload: bytes, *, attachment: bytes | None = None) -> None: ...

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

    # --- richer half (ROS 2 over Zenoh) ---------------------------------------------------
    @property
    def zid(self) -> str:
        """This session's Zenoh id (hex text)."""
        ...

    def put(self, key_expr: str, payload: bytes, *, attachment: bytes | None = None) -> None:
        """``publish`` with an optional attachment."""
        ...

    def subscribe_samples(
        self, key_expr: str, handler: SampleCallback, *, queue_size: int = 0, history: int = 0
    ) -> Subscription:
        """``handler(Sample)`` per PUT; ``history > 0``: also up to that many cached samples of
        every cached publisher on ``key_expr``, including publishers that appear later."""
        ...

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
        """Replies of the queryables reached, errors included, within ``timeout_s``."""
        ...

    def declare_deferred_queryable(
        self, key_expr: str, handler: DeferredQueryHandler, *, complete: bool = True
    ) -> Subscription:
        """Queries on ``key_expr`` go to ``handler``, which answers and finishes them later."""
        ...

    def declare_cached_publisher(self, key_expr: str, *, history: int = 1) -> CachedPublisher:
        """A publisher whose latest ``history`` samples late subscribers with history get."""
        ...

    def liveliness_get(self, key_expr: str, timeout_s: float = 2.0) -> list[str]:
        """Keys of the liveliness tokens alive now that match ``key_expr``."""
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
