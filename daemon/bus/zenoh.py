"""``ZenohBus``: the ``Bus`` over one real Zenoh session.

A bus carries raw bytes; encoding/decoding is ``daemon.protocol``'s job. Callbacks receive
``(key_expr, payload)`` and run on a bus thread: they must not block. An exception raised by a
callback is caught, counted in ``callback_errors`` and never propagates into the transport.

``ZenohBus`` threading (PLATFORM.md §1.5): a subscription with ``queue_size=0`` (the default)
is a Zenoh callback subscriber, served by its own thread; calls are serialised per
subscription. Zenoh's hand-off queue in front of those threads is bounded and shared, so a
callback that is slow under a burst delays *other* subscriptions. A consumer that may be slow
therefore subscribes with ``queue_size=N``: a ``RingChannel(N)`` (keeps the newest N, drops
the oldest) drained by a reader thread of ours, which never blocks Zenoh. Liveliness tokens
and publishers are kept referenced by the bus (a token dies when garbage-collected) until
``undeclare()`` or ``close()``; publishers are declared once per key and cached. Congestion
control is Zenoh's default DROP for every key unless listed in ``block_keys`` (see there).
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import zenoh
from zenoh import ext as zenoh_ext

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
from fare_patrol.daemon.bus.zenoh_config import ZenohSettings, build_config, settings_from


# --- real Zenoh ---------------------------------------------------------------------------
class _ZenohHandle:
    """An idempotent ``undeclare`` over a Zenoh entity, forgotten by the bus when undeclared."""

    def __init__(self, bus: ZenohBus, entity: Any, reader: threading.Thread | None = None) -> None:
        self._bus = bus
        self._entity = entity
        self._reader = reader
        self._done = False

    def undeclare(self) -> None:
        if self._done:
            return
        self._done = True
        try:
            self._entity.undeclare()
        except zenoh.ZError:
            pass  # the session is already closed: the entity is gone with it
        if self._reader is not None and self._reader is not threading.current_thread():
            self._reader.join(timeout=2.0)
        self._bus._forget(self)


class _ZenohCachedPublisher(_ZenohHandle):
    """A ``CachedPublisher`` over a zenoh-ext ``AdvancedPublisher`` (cache + detection)."""

    def __init__(self, bus: ZenohBus, publisher: Any) -> None:
        super().__init__(bus, publisher)
        self._publisher = publisher

    def put(self, payload: bytes, *, attachment: bytes | None = None) -> None:
        try:
            self._publisher.put(bytes(payload), attachment=attachment)
        except zenoh.ZError as error:
            raise RuntimeError(f"zenoh put on {self._publisher.key_expr}: {error}") from None


class _ZenohQuery:
    """A ``Query`` over a zenoh ``Query`` from a channel queryable; ``finish`` drops it."""

    def __init__(self, query: zenoh.Query, reply_key: str) -> None:
        self._query = query
        self._reply_key = reply_key
        self.key_expr = str(query.key_expr)
        self.payload = query.payload.to_bytes() if query.payload is not None else b""
        self.attachment = query.attachment.to_bytes() if query.attachment is not None else None
        self.parameters = str(query.parameters)
        self.finished = False
        self._lock = threading.Lock()

    def reply(self, payload: bytes, *, attachment: bytes | None = None) -> None:
        with self._lock:
            if self.finished:
                return
            try:
                self._query.reply(self._reply_key, bytes(payload), attachment=attachment)
            except zenoh.ZError:
                pass  # the querier timed out or the session closed

    def reply_err(self, payload: bytes) -> None:
        with self._lock:
            if self.finished:
                return
            try:
                self._query.reply_err(bytes(payload))
            except zenoh.ZError:
                pass

    def finish(self) -> None:
        with self._lock:
            if self.finished:
                return
            self.finished = True
            try:
                self._query.drop()  # type: ignore[no-untyped-call]  # finalises the query: the querier's get() may return
            except Exception:  # noqa: BLE001 - already dropped with the session
                pass


_TARGETS = {
    QueryTarget.BEST_MATCHING: zenoh.QueryTarget.BEST_MATCHING,
    QueryTarget.ALL: zenoh.QueryTarget.ALL,
    QueryTarget.ALL_COMPLETE: zenoh.QueryTarget.ALL_COMPLETE,
}
_CONSOLIDATIONS = {
    Consolidation.AUTO: zenoh.ConsolidationMode.AUTO,
    Consolidation.NONE: zenoh.ConsolidationMode.NONE,
    Consolidation.MONOTONIC: zenoh.ConsolidationMode.MONOTONIC,
    Consolidation.LATEST: zenoh.ConsolidationMode.LATEST,
}
_DEFERRED_QUEUE = 256
"""Queries waiting for a deferred queryable's handler (the channel applies backpressure)."""

BLOCK_KEYS: tuple[str, ...] = ()
"""Key patterns published with congestion control BLOCK instead of DROP (default: none).

DROP never stalls the publisher, but when the link's queue is full (e.g. right after a
100 kB payload) Zenoh discards the message: the daemon's goal timeout and retry cover a
lost goal or status. BLOCK makes such a put wait for queue space, which can also stall the
publisher while a dying peer's link is torn down (seen in the daemon's bridge-kill test), so
it is opt-in per key."""

ConfigSource = zenoh.Config | ZenohSettings | str | Path | Mapping[str, Any] | None


class ZenohBus:
    """``Bus`` over one Zenoh session (see the module docstring for threading and lifetimes).

    Open it with ``ZenohBus.open(config)`` where ``config`` is a ``zenoh.Config``, a
    ``ZenohSettings``, a json5 path, an inline mapping or ``None`` (a loopback peer with no
    endpoints); everything but a ready ``zenoh.Config`` goes through
    ``daemon.zenoh_config.build_config`` and its loopback/no-multicast checks.
    ``callback_errors`` counts exceptions raised by handlers (``last_callback_error`` holds
    the latest one, one line); ``ring_dropped`` is not observable in Zenoh and not counted.
    """

    def __init__(self, session: zenoh.Session, block_keys: tuple[str, ...] = BLOCK_KEYS) -> None:
        self.session = session
        self.block_keys = block_keys
        self.callback_errors = 0
        self.last_callback_error = ""
        self.closed = False
        self._lock = threading.RLock()
        self._publishers: dict[str, zenoh.Publisher] = {}
        self._handles: list[_ZenohHandle] = []

    @classmethod
    def open(
        cls, config: ConfigSource = None, block_keys: tuple[str, ...] = BLOCK_KEYS
    ) -> ZenohBus:
        """Open a session; ``ZenohConfigError`` for bad settings, ``zenoh.ZError`` otherwise."""
        zconfig = (
            config if isinstance(config, zenoh.Config) else build_config(settings_from(config))
        )
        return cls(zenoh.open(zconfig), block_keys)

    @property
    def zid(self) -> str:
        return str(self.session.zid())

    def peers(self) -> list[str]:
        """Zenoh ids of the peers and routers this session is linked to now."""
        info = self.session.info
        return [str(z) for z in (*info.peers_zid(), *info.routers_zid())]

    # --- plumbing ---------------------------------------------------------------------
    def _guard(self, handler: Callable[..., Any]) -> Callable[..., Any]:
        def guarded(*args: Any) -> Any:
            try:
                return handler(*args)
            except Exception as error:  # noqa: BLE001 - never propagate into zenoh
                with self._lock:
                    self.callback_errors += 1
                    self.last_callback_error = f"{type(error).__name__}: {error}"[:300]
                return None

        return guarded

    def _remember(self, handle: _ZenohHandle) -> _ZenohHandle:
        with self._lock:
            if self.closed:
                handle.undeclare()
                raise BusClosedError("bus closed")
            self._handles.append(handle)
        return handle

    def _forget(self, handle: _ZenohHandle) -> None:
        with self._lock:
            if handle in self._handles:
                self._handles.remove(handle)

    def _check_open(self) -> None:
        if self.closed:
            raise BusClosedError("bus closed")

    def _publisher(self, key_expr: str) -> zenoh.Publisher:
        with self._lock:
            self._check_open()
            publisher = self._publishers.get(key_expr)
            if publisher is None:
                block = any(key_matches(pattern, key_expr) for pattern in self.block_keys)
                congestion = (
                    zenoh.CongestionControl.BLOCK if block else zenoh.CongestionControl.DROP
                )
                publisher = self.session.declare_publisher(key_expr, congestion_control=congestion)
                self._publishers[key_expr] = publisher
            return publisher

    def has_subscribers(self, key_expr: str) -> bool:
        """True when some subscriber (here or on a linked session) matches ``key_expr``."""
        # the stub says bool; it is a MatchingStatus object (always truthy), see PLATFORM §1.4
        status: Any = self._publisher(key_expr).matching_status
        return bool(status.matching)

    # --- Bus ----------------------------------------------------------------------------
    def publish(self, key_expr: str, payload: bytes) -> None:
        """Put ``payload`` on ``key_expr`` through a publisher declared once per key."""
        self.put(key_expr, payload)

    def put(self, key_expr: str, payload: bytes, *, attachment: bytes | None = None) -> None:
        """``publish`` with an optional attachment (same cached publisher per key)."""
        publisher = self._publisher(key_expr)
        try:
            publisher.put(bytes(payload), attachment=attachment)
        except zenoh.ZError as error:
            if self.closed:
                raise BusClosedError("bus closed") from None
            raise RuntimeError(f"zenoh put on {key_expr}: {error}") from None

    def subscribe(
        self, key_expr: str, handler: SampleHandler, *, queue_size: int = 0
    ) -> Subscription:
        """Call ``handler(key, payload)`` for each PUT on ``key_expr``.

        ``queue_size=0``: a Zenoh callback subscriber (its own thread, lowest latency).
        ``queue_size=N``: a ring of the newest N samples drained by a reader thread, for
        consumers that may be slow (they lose old samples instead of delaying others).
        """
        guarded = self._guard(handler)

        def on_sample(sample: zenoh.Sample) -> None:
            guarded(str(sample.key_expr), sample.payload.to_bytes())

        return self._declare_subscriber(key_expr, on_sample, queue_size, 0)

    def subscribe_samples(
        self, key_expr: str, handler: SampleCallback, *, queue_size: int = 0, history: int = 0
    ) -> Subscription:
        """``handler(Sample)`` per PUT, with the attachment.

        ``history > 0``: a zenoh-ext AdvancedSubscriber that also asks every cached publisher
        on ``key_expr`` (now or appearing later: ``detect_late_publishers``) for its latest
        ``history`` samples — transient-local topics. ``queue_size`` as in ``subscribe``.
        """
        guarded = self._guard(handler)

        def on_sample(sample: zenoh.Sample) -> None:
            attachment = sample.attachment
            guarded(
                Sample(
                    str(sample.key_expr),
                    sample.payload.to_bytes(),
                    attachment.to_bytes() if attachment is not None else None,
                )
            )

        return self._declare_subscriber(key_expr, on_sample, queue_size, history)

    def _declare_subscriber(
        self,
        key_expr: str,
        on_sample: Callable[[zenoh.Sample], None],
        queue_size: int,
        history: int,
    ) -> Subscription:
        self._check_open()

        def on_put(sample: zenoh.Sample) -> None:
            if sample.kind == zenoh.SampleKind.PUT:
                on_sample(sample)

        def declare(handler: Any) -> Any:
            if history <= 0:
                return self.session.declare_subscriber(key_expr, handler)
            config = zenoh_ext.HistoryConfig(detect_late_publishers=True, max_samples=history)
            return zenoh_ext.declare_advanced_subscriber(
                self.session, key_expr, handler, history=config
            )

        if queue_size <= 0:
            return self._remember(_ZenohHandle(self, declare(on_put)))
        channel_sub = declare(zenoh.handlers.RingChannel(queue_size))

        def drain() -> None:
            try:
                for sample in channel_sub:
                    on_put(sample)
            except Exception:  # noqa: BLE001 - the channel ends with the session
                pass

        reader = threading.Thread(target=drain, name=f"bus-ring:{key_expr}", daemon=True)
        handle = self._remember(_ZenohHandle(self, channel_sub, reader))
        reader.start()
        return handle

    def declare_queryable(self, key_expr: str, handler: QueryHandler) -> Subscription:
        """Answer ``get``s on ``key_expr`` with ``handler(key, payload)`` (``None``: no reply)."""
        self._check_open()
        guarded = self._guard(handler)

        def on_query(query: zenoh.Query) -> None:
            payload = query.payload.to_bytes() if query.payload is not None else b""
            reply = guarded(str(query.key_expr), payload)
            if isinstance(reply, bytes | bytearray):
                try:
                    query.reply(query.key_expr, bytes(reply))
                except zenoh.ZError:
                    pass  # the querier timed out or the session closed

        queryable = self.session.declare_queryable(key_expr, on_query)
        return self._remember(_ZenohHandle(self, queryable))

    def get(self, selector: str, payload: bytes = b"", timeout_s: float = 2.0) -> list[bytes]:
        self._check_open()
        replies: list[bytes] = []
        for reply in self.session.get(selector, payload=payload or None, timeout=timeout_s):
            if reply.ok is not None:
                replies.append(reply.ok.payload.to_bytes())
        return replies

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
        """Every reply (errors included) within ``timeout_s``; ``timed_out`` when it ended there.

        A Zenoh timeout ends the reply stream without raising (eclipse-zenoh 1.10.2 gives no
        reply at all, older versions an error reply ``Timeout``); both count as ``timed_out``.
        """
        self._check_open()
        started = time.monotonic()
        replies: list[Reply] = []
        timed_out = False
        stream = self.session.get(
            selector,
            payload=payload or None,
            attachment=attachment,
            timeout=timeout_s,
            target=_TARGETS[target],
            consolidation=_CONSOLIDATIONS[consolidation],
        )
        for reply in stream:
            if reply.ok is not None:
                sample = reply.ok
                extra = sample.attachment
                replies.append(
                    Reply(
                        str(sample.key_expr),
                        sample.payload.to_bytes(),
                        extra.to_bytes() if extra is not None else None,
                    )
                )
            elif reply.err is not None:
                error = reply.err.payload.to_bytes()
                if error == b"Timeout":
                    timed_out = True
                    continue
                replies.append(Reply(selector.split("?", 1)[0], error, None, ok=False))
        if time.monotonic() - started >= 0.98 * timeout_s:
            timed_out = True
        return QueryResult(tuple(replies), timed_out)

    def declare_deferred_queryable(
        self, key_expr: str, handler: DeferredQueryHandler, *, complete: bool = True
    ) -> Subscription:
        """Queries go to ``handler(query)`` on a reader thread of ours; it replies and
        ``finish()``-es each query whenever it likes (a Zenoh callback queryable finalises
        the query when the callback returns, so a channel is used). A handler that raises
        has its query finished at once."""
        self._check_open()
        queryable = self.session.declare_queryable(
            key_expr, zenoh.handlers.FifoChannel(_DEFERRED_QUEUE), complete=complete
        )
        concrete = "*" not in key_expr

        def serve() -> None:
            try:
                for raw in queryable:
                    query = _ZenohQuery(raw, key_expr if concrete else str(raw.key_expr))
                    try:
                        handler(query)
                    except Exception as error:  # noqa: BLE001 - never propagate into zenoh
                        with self._lock:
                            self.callback_errors += 1
                            self.last_callback_error = f"{type(error).__name__}: {error}"[:300]
                        query.finish()
            except Exception:  # noqa: BLE001 - the channel ends with the session
                pass

        reader = threading.Thread(target=serve, name=f"bus-query:{key_expr}", daemon=True)
        handle = self._remember(_ZenohHandle(self, queryable, reader))
        reader.start()
        return handle

    def declare_cached_publisher(self, key_expr: str, *, history: int = 1) -> CachedPublisher:
        """A zenoh-ext AdvancedPublisher keeping ``history`` samples, detectable by late
        subscribers. Needs ``timestamping/enabled: true`` in this session's config."""
        self._check_open()
        try:
            publisher = zenoh_ext.declare_advanced_publisher(
                self.session,
                key_expr,
                cache=zenoh_ext.CacheConfig(max_samples=max(1, history)),
                publisher_detection=True,
            )
        except zenoh.ZError as error:
            raise RuntimeError(
                f"cached publisher on {key_expr}: {' '.join(str(error).split())} "
                "(a cached publisher needs timestamping/enabled: true in the Zenoh config)"
            ) from None
        handle = _ZenohCachedPublisher(self, publisher)
        self._remember(handle)
        return handle

    def liveliness_get(self, key_expr: str, timeout_s: float = 2.0) -> list[str]:
        """Keys of the tokens alive now that match ``key_expr``."""
        self._check_open()
        replies = self.session.liveliness().get(key_expr, timeout=timeout_s)
        return [str(reply.ok.key_expr) for reply in replies if reply.ok is not None]

    def declare_token(self, key_expr: str) -> Subscription:
        """A liveliness token held by the bus (so it is not garbage-collected) until undeclared."""
        self._check_open()
        token = self.session.liveliness().declare_token(key_expr)
        return self._remember(_ZenohHandle(self, token))

    def watch_liveliness(self, key_expr: str, handler: LivelinessHandler) -> Subscription:
        """``handler(key, True)`` for tokens alive now (history) or later, ``False`` when gone."""
        self._check_open()
        guarded = self._guard(handler)

        def on_sample(sample: zenoh.Sample) -> None:
            guarded(str(sample.key_expr), sample.kind == zenoh.SampleKind.PUT)

        subscriber = self.session.liveliness().declare_subscriber(key_expr, on_sample, history=True)
        return self._remember(_ZenohHandle(self, subscriber))

    def close(self) -> None:
        """Undeclare everything, close the session and join the reader threads (idempotent)."""
        with self._lock:
            if self.closed:
                return
            self.closed = True
            handles = list(self._handles)
            publishers = list(self._publishers.values())
            self._publishers.clear()
        for handle in handles:
            handle.undeclare()
        for publisher in publishers:
            try:
                publisher.undeclare()  # type: ignore[no-untyped-call]
            except zenoh.ZError:
                pass
        self.session.close()  # type: ignore[no-untyped-call]

    def __enter__(self) -> ZenohBus:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
