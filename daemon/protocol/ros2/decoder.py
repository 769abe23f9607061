"""``CdrDecoder``: decoding of one CDR payload type that never raises.

The shape of ``daemon.protocol.decoder.Decoder`` for CDR: ``decode(payload)`` returns the
decoded value or ``None``, and counts every rejection by the ``CdrError`` reason
(``too_short``, ``bad_header``, ``oversized``, ``truncated``, ``wrong_layout``,
``distro_mismatch``, ``not_finite``, ``invalid``), so a bad message on the wire is counted
and dropped and can never crash a bus callback. Thread-safe.
"""

from __future__ import annotations

import threading
from collections import Counter
from collections.abc import Callable
from typing import Any, Generic, TypeVar

from fare_patrol.daemon.protocol.ros2.codec import CdrError

T = TypeVar("T")

DEFAULT_MAX_BYTES = 1 << 20
"""1 MiB: far above any action payload; grids get their own limit."""


class CdrDecoder(Generic[T]):
    """Decodes payloads with ``parse`` (a ``codec.decode_*`` bound to a distro); never raises.

    ``last_error`` holds the latest rejection as one line; ``mismatch`` the latest
    ``distro_mismatch`` message (a configuration error the bridge reports once, loudly).
    """

    def __init__(
        self, name: str, parse: Callable[[bytes], T], max_bytes: int = DEFAULT_MAX_BYTES
    ) -> None:
        self.name = name
        self.parse = parse
        self.max_bytes = max_bytes
        self.accepted = 0
        self.rejected: Counter[str] = Counter()
        self.last_error = ""
        self.mismatch = ""
        self._lock = threading.Lock()

    @property
    def rejected_total(self) -> int:
        with self._lock:
            return sum(self.rejected.values())

    def decode(self, payload: object) -> T | None:
        try:
            if not isinstance(payload, bytes | bytearray | memoryview):
                self._reject("invalid", f"payload of type {type(payload).__name__}")
                return None
            if len(payload) > self.max_bytes:
                self._reject("oversized", f"{len(payload)} bytes > {self.max_bytes}")
                return None
            value = self.parse(bytes(payload))
        except CdrError as error:
            if error.reason == "distro_mismatch":
                with self._lock:
                    self.mismatch = str(error)
            self._reject(error.reason, error.detail)
            return None
        except Exception as error:  # noqa: BLE001 - a decoder must never raise into a callback
            self._reject("invalid", f"{type(error).__name__}: {error}")
            return None
        with self._lock:
            self.accepted += 1
        return value

    def _reject(self, reason: str, detail: str) -> None:
        with self._lock:
            self.rejected[reason] += 1
            self.last_error = f"{self.name}: {reason}: {detail}"[:300]

    def stats(self) -> dict[str, Any]:
        with self._lock:
            return {
                "accepted": self.accepted,
                "rejected": dict(self.rejected),
                "last_error": self.last_error,
            }
