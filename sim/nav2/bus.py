"""The part of ``daemon.bus.base.Bus`` the fake Nav2 uses (sim must not import daemon.bus).

``daemon.bus.zenoh.ZenohBus`` and ``daemon.bus.memory.InMemoryBus`` both satisfy
``Nav2Bus``; the fake is handed one, like ``sim.bridge.SimBridge``.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Protocol


class HandleLike(Protocol):
    def undeclare(self) -> None: ...


class QueryLike(Protocol):
    """A deferred query: reply now or later, then ``finish()``."""

    @property
    def payload(self) -> bytes: ...

    @property
    def attachment(self) -> bytes | None: ...

    def reply(self, payload: bytes, *, attachment: bytes | None = None) -> None: ...

    def reply_err(self, payload: bytes) -> None: ...

    def finish(self) -> None: ...


class CachedPublisherLike(Protocol):
    def put(self, payload: bytes, *, attachment: bytes | None = None) -> None: ...

    def undeclare(self) -> None: ...


class Nav2Bus(Protocol):
    @property
    def zid(self) -> str: ...

    def put(self, key_expr: str, payload: bytes, *, attachment: bytes | None = None) -> None: ...

    def declare_deferred_queryable(
        self, key_expr: str, handler: Callable[[QueryLike], None], *, complete: bool = True
    ) -> HandleLike: ...

    def declare_cached_publisher(
        self, key_expr: str, *, history: int = 1
    ) -> CachedPublisherLike: ...

    def declare_token(self, key_expr: str) -> HandleLike: ...

    def close(self) -> None: ...
