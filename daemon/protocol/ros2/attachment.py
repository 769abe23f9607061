"""rmw_zenoh attachments: sequence number, source timestamp and GID of the sender.

Every rmw_zenoh publication, request and reply carries an attachment written with the
zenoh-ext serializer (ros2/rmw_zenoh ``attachment_helpers.cpp``): ``int64 sequence_number``,
``int64 source_timestamp`` [ns], then the 16-byte GID as a sequence — a LEB128 length (one
byte, 16) and the bytes: ``struct.pack('<qqB16s', seq, ts_ns, 16, gid)``, 33 bytes.

An entity's GID is the XXH3-128 hash of its liveliness token key (``liveliness_utils.cpp``:
``low64`` then ``high64``, each little endian). A service server rejects a request without
a valid attachment and a duplicate ``(gid, sequence_number)``; its reply echoes the request's
sequence number and GID (with its own timestamp).
"""

from __future__ import annotations

import struct
import threading
from collections import OrderedDict
from dataclasses import dataclass

import xxhash

GID_BYTES = 16
_LAYOUT = struct.Struct("<qqB16s")
ATTACHMENT_BYTES = _LAYOUT.size


class AttachmentError(ValueError):
    """An attachment that is missing or not the rmw_zenoh layout (one-line message)."""


@dataclass(frozen=True, slots=True)
class Attachment:
    """The rmw_zenoh attachment of one message."""

    sequence_number: int
    source_timestamp_ns: int
    gid: bytes

    def to_bytes(self) -> bytes:
        if len(self.gid) != GID_BYTES:
            raise AttachmentError(f"a GID is {GID_BYTES} bytes, got {len(self.gid)}")
        return _LAYOUT.pack(self.sequence_number, self.source_timestamp_ns, GID_BYTES, self.gid)


def parse_attachment(raw: bytes | None) -> Attachment:
    """The attachment in ``raw``; ``AttachmentError`` when absent or malformed."""
    if raw is None:
        raise AttachmentError("no attachment (rmw_zenoh requires sequence number, time, GID)")
    if len(raw) != ATTACHMENT_BYTES:
        raise AttachmentError(f"attachment is {len(raw)} bytes, expected {ATTACHMENT_BYTES}")
    sequence, stamp_ns, length, gid = _LAYOUT.unpack(raw)
    if length != GID_BYTES:
        raise AttachmentError(f"GID length prefix is {length}, expected {GID_BYTES}")
    if sequence < 0:
        raise AttachmentError(f"negative sequence number {sequence}")
    return Attachment(sequence, stamp_ns, gid)


def gid_of(token_key: str) -> bytes:
    """The GID rmw_zenoh derives from an entity's liveliness token key (XXH3-128)."""
    digest = xxhash.xxh3_128_intdigest(token_key.encode())
    return digest.to_bytes(GID_BYTES, "little")  # low64 LE, then high64 LE


class SequenceCounter:
    """The sender side: a GID and strictly increasing sequence numbers (from 1). Thread-safe."""

    def __init__(self, gid: bytes) -> None:
        self.gid = gid
        self._next = 1
        self._lock = threading.Lock()

    def next(self, source_timestamp_ns: int) -> Attachment:
        with self._lock:
            sequence = self._next
            self._next += 1
        return Attachment(sequence, source_timestamp_ns, self.gid)


class DuplicateFilter:
    """The server side: remembers the latest ``(gid, sequence)`` pairs, refuses repeats.

    ``seen(attachment)`` is ``True`` for a pair already taken (the request must be refused);
    at most ``capacity`` pairs are kept (the oldest forgotten first). Thread-safe.
    """

    def __init__(self, capacity: int = 4096) -> None:
        self.capacity = capacity
        self._pairs: OrderedDict[tuple[bytes, int], None] = OrderedDict()
        self._lock = threading.Lock()

    def seen(self, attachment: Attachment) -> bool:
        key = (attachment.gid, attachment.sequence_number)
        with self._lock:
            if key in self._pairs:
                return True
            self._pairs[key] = None
            while len(self._pairs) > self.capacity:
                self._pairs.popitem(last=False)
            return False
