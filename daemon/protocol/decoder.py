"""Decoding that never raises: ``Decoder`` validates payloads of one message type and counts
every rejection by reason, so a malformed, oversized or wrong-version payload is counted and
dropped and can never crash a bus callback.
"""

from __future__ import annotations

import json
import threading
from collections import Counter
from typing import Any, Generic, TypeVar

from pydantic import BaseModel, ValidationError

from fare_patrol.daemon.protocol.fare import MAX_MESSAGE_BYTES, PROTOCOL_VERSION

M = TypeVar("M", bound=BaseModel)


class Decoder(Generic[M]):
    """Validates payloads of one message type; counts every rejection by reason.

    ``decode`` returns the message or ``None``; it never raises (a non-bytes payload, a
    huge payload, invalid UTF-8/JSON, a wrong version, missing or extra fields, NaN ...).
    Reasons: ``oversized``, ``not_json``, ``wrong_version``, ``invalid``. Thread-safe.
    """

    def __init__(self, model: type[M], max_bytes: int = MAX_MESSAGE_BYTES) -> None:
        self.model = model
        self.max_bytes = max_bytes
        self.accepted = 0
        self.rejected: Counter[str] = Counter()
        self.last_error = ""
        self._lock = threading.Lock()

    @property
    def rejected_total(self) -> int:
        return sum(self.rejected.values())

    def decode(self, payload: bytes | bytearray | memoryview | str) -> M | None:
        try:
            if isinstance(payload, str):
                raw = payload.encode()
            elif isinstance(payload, bytes | bytearray | memoryview):
                raw = bytes(payload)
            else:  # e.g. an int: bytes(10**10) would allocate before any size check
                self.reject("invalid", f"payload of type {type(payload).__name__}")
                return None
            if len(raw) > self.max_bytes:
                self.reject("oversized", f"{len(raw)} bytes > {self.max_bytes}")
                return None
            try:
                message = self.model.model_validate_json(raw)
            except ValidationError as error:
                self._classify(raw, error)
                return None
        except Exception as error:  # noqa: BLE001 - a decoder must never raise into a callback
            self.reject("invalid", f"{type(error).__name__}: {error}")
            return None
        with self._lock:
            self.accepted += 1
        return message

    def _classify(self, raw: bytes, error: ValidationError) -> None:
        errors = error.errors()
        if not errors:
            self.reject("invalid", "validation failed")
            return
        first = errors[0]
        if first["type"] == "json_invalid":
            self.reject("not_json", str(first["msg"]))
            return
        try:
            obj = json.loads(raw)
        except ValueError:
            self.reject("not_json", "invalid JSON")
            return
        if isinstance(obj, dict) and obj.get("version", PROTOCOL_VERSION) != PROTOCOL_VERSION:
            self.reject("wrong_version", f"version {obj.get('version')!r}")
            return
        where = ".".join(str(part) for part in first["loc"]) or "message"
        self.reject("invalid", f"{where}: {first['msg']}")

    def reject(self, reason: str, detail: str) -> None:
        """Count a rejection; returns ``None`` so callers can ``self.reject(...)``."""
        with self._lock:
            self.rejected[reason] += 1
            self.last_error = f"{self.model.__name__}: {reason}: {detail}"[:300]

    def stats(self) -> dict[str, Any]:
        with self._lock:
            return {
                "accepted": self.accepted,
                "rejected": dict(self.rejected),
                "last_error": self.last_error,
            }


class Rejections:
    """Counts inputs refused after decoding (implausible, out of turn, from a stranger) by
    reason, with the latest one in ``last_error`` (the shape of ``Decoder``'s counters, so
    the daemon's ``bad_input`` alert reads both). Thread-safe."""

    def __init__(self, what: str) -> None:
        self.what = what
        self.rejected: Counter[str] = Counter()
        self.last_error = ""
        self._lock = threading.Lock()

    @property
    def rejected_total(self) -> int:
        with self._lock:
            return sum(self.rejected.values())

    def reject(self, reason: str, detail: str) -> None:
        with self._lock:
            self.rejected[reason] += 1
            self.last_error = f"{self.what}: {reason}: {detail}"[:300]
