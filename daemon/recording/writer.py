"""A crash-safe, rotating MCAP writer with sticky messages: the machinery under ``Recorder``.

``McapWriter`` owns the files (see ``recorder.py``'s module docstring for the contract it
implements: flush and fsync intervals, rotation by size and age, metadata and sticky
messages at the start of every file, chunk and data CRCs, degraded mode on ``OSError``, the
time line of ``log_time`` that never runs backwards). It knows nothing of what is recorded:
``Recorder`` builds the messages and writes them with ``_write``/``_write_sticky_locked``.
"""

from __future__ import annotations

import json
import os
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path
from typing import IO, Any

from mcap.well_known import MessageEncoding, SchemaEncoding
from mcap.writer import CompressionType, Writer

__all__ = ["MAX_TIME_NS", "McapWriter", "Sticky", "record_fits"]


MAX_TIME_NS = 2**64 - 1
"""An MCAP record's times are uint64 nanoseconds."""


def record_fits(channel_id: int, sequence: int, log_ns: int, publish_ns: int) -> bool:
    """Every field of a Message record is in its range: checked before a byte is written, so
    a record is written whole or not at all (a half-written one would corrupt the chunk)."""
    return (
        0 <= channel_id < 2**16
        and 0 <= sequence < 2**32
        and 0 <= log_ns <= MAX_TIME_NS
        and 0 <= publish_ns <= MAX_TIME_NS
    )


@dataclass(frozen=True, slots=True)
class Sticky:
    """A message repeated at the start of every new file (the map, the plan, ...)."""

    topic: str
    schema_name: str
    data: bytes
    publish_time_ns: int | None


class _File:
    """One open MCAP file: its writer and the schema/channel ids registered in it."""

    def __init__(self, path: Path, stream: IO[bytes], writer: Writer, opened_ns: int) -> None:
        self.path = path
        self.stream = stream
        self.writer = writer
        self.opened_ns = opened_ns
        self.schema_ids: dict[str, int] = {}
        self.channel_ids: dict[str, int] = {}
        self.messages = 0
        self.dirty = False


class McapWriter:
    """Thread-safe, rotating, crash-safe MCAP files ``<directory>/<robot_id>-<UTC>-<n>.mcap``.

    ``compression`` is ``"zstd"`` (default), ``"lz4"`` or ``"none"``; ``chunk_size`` bounds
    the in-memory chunk between flushes. ``autoflush`` starts a daemon thread that flushes
    every ``flush_interval_s`` of real time even when no message arrives, retries a new
    file while degraded, and ``fsync``s the open file every ``fsync_interval_s`` (outside
    the lock) so a power cut loses little more than that; finished files are fsynced.
    ``wall_ns`` times flushing, rotation and file names; ``log_ns`` (default ``wall_ns``)
    gives ``log_time`` and ``time_base`` names it in the metadata. ``metadata`` holds extra
    fields of the metadata record. The constructor never raises for I/O problems: it starts
    degraded instead.
    """

    def __init__(
        self,
        directory: Path,
        robot_id: str,
        *,
        version: str,
        library: str,
        metadata_name: str,
        rotate_bytes: int = 256 * 2**20,
        rotate_s: float = 3600.0,
        flush_interval_s: float = 1.0,
        on_degraded: Callable[[str], None] | None = None,
        on_recovered: Callable[[Path], None] | None = None,
        wall_ns: Callable[[], int] = time.time_ns,
        log_ns: Callable[[], int] | None = None,
        time_base: str = "wall",
        retry_interval_s: float = 30.0,
        compression: str = "zstd",
        chunk_size: int = 256 * 1024,
        autoflush: bool = True,
        opener: Callable[[Path], IO[bytes]] | None = None,
        fsync_interval_s: float = 10.0,
        metadata: dict[str, str] | None = None,
    ) -> None:
        if rotate_bytes <= 0 or rotate_s <= 0 or flush_interval_s <= 0:
            raise ValueError("rotate_bytes, rotate_s and flush_interval_s must be positive")
        self.directory = Path(directory)
        self.robot_id = robot_id
        self.version = version
        self.library = library
        self.metadata_name = metadata_name
        self.rotate_bytes = int(rotate_bytes)
        self.rotate_s = float(rotate_s)
        self.flush_interval_s = float(flush_interval_s)
        self.retry_interval_s = float(retry_interval_s)
        self.fsync_interval_s = float(fsync_interval_s)
        self.time_base = time_base
        self.fsync_errors = 0
        self.on_degraded = on_degraded
        self.on_recovered = on_recovered
        self._wall_ns = wall_ns
        self._log_clock = log_ns or wall_ns
        self._compression = {
            "zstd": CompressionType.ZSTD,
            "lz4": CompressionType.LZ4,
            "none": CompressionType.NONE,
        }[compression]
        self._chunk_size = int(chunk_size)
        self._opener = opener or (lambda path: open(path, "xb"))  # noqa: SIM115 - owned by _File
        self._lock = threading.RLock()
        self._file: _File | None = None
        self._file_index = 0
        self._last_flush_ns = 0
        self._last_log_ns = 0
        self._next_retry_ns = 0
        self._closed = False
        self._sticky: dict[str, Sticky] = {}
        self._schemas: dict[str, tuple[str, bytes]] = {}
        self._meta: dict[str, str] = dict(metadata or {})
        self.degraded = False
        self.last_error = ""
        self.files: list[Path] = []
        self.messages_written = 0
        self.dropped = 0
        self._pending: list[Callable[[], None]] = []
        self._stop = threading.Event()
        self._flusher: threading.Thread | None = None
        with self._lock:
            self._open_new_file()
        self._drain()
        if autoflush:
            self._flusher = threading.Thread(
                target=self._flush_loop, name="mcap-flusher", daemon=True
            )
            self._flusher.start()

    @property
    def current_file(self) -> Path | None:
        with self._lock:
            return self._file.path if self._file else None

    def log_ns(self) -> int:
        """The time line's now [ns] (``log_time`` of a message recorded now)."""
        return max(0, int(self._log_clock()))

    def register_schema(self, name: str, schema: dict[str, Any]) -> None:
        """Make a JSON schema available to ``record_json`` (idempotent)."""
        data = json.dumps(schema, separators=(",", ":"), allow_nan=False).encode()
        with self._lock:
            self._schemas.setdefault(name, (SchemaEncoding.JSONSchema, data))

    def flush(self) -> None:
        """Close the open chunk and push everything to the OS (no fsync)."""
        with self._lock:
            self._flush_locked(self._wall_ns())
        self._drain()

    def close(self) -> None:
        """Finish the open file (summary and index) and stop the flusher; idempotent."""
        self._stop.set()
        if self._flusher is not None and self._flusher is not threading.current_thread():
            self._flusher.join(timeout=5.0)
        with self._lock:
            if self._closed:
                return
            self._closed = True
            self._finish_file()
        self._drain()

    def _schema(self, name: str) -> tuple[str, bytes]:
        """``(schema encoding, schema data)`` of a registered schema, else ``_known_schema``."""
        found = self._schemas.get(name)
        if found is None:
            found = self._schemas[name] = self._known_schema(name)
        return found

    def _known_schema(self, name: str) -> tuple[str, bytes]:
        """A schema the writer knows without registration (none here; subclasses add)."""
        raise KeyError(f"no schema registered under {name!r}")

    def _write_sticky_locked(self, items: list[Sticky], now: int) -> None:
        """Write ``items`` and keep them for the next file (all of them: a file opened while
        writing one repeats every one)."""
        for item in items:
            self._sticky[item.topic] = item
        for item in items:
            self._write_locked(item.topic, item.schema_name, item.data, item.publish_time_ns, now)

    def _write(
        self,
        topic: str,
        schema_name: str,
        data: bytes,
        publish_ns: int | None,
        log_ns: int | None = None,
    ) -> None:
        now = self.log_ns() if log_ns is None else log_ns
        with self._lock:
            self._write_locked(topic, schema_name, data, publish_ns, now)
        self._drain()

    def _write_locked(
        self, topic: str, schema_name: str, data: bytes, publish_ns: int | None, log_ns: int
    ) -> None:
        if self._closed:
            self.dropped += 1
            return
        wall = self._wall_ns()
        if self._file is None and (wall < self._next_retry_ns or not self._open_new_file(wall)):
            self.dropped += 1
            return
        file = self._file
        assert file is not None
        try:
            self._add(file, topic, schema_name, data, publish_ns, log_ns)
        except OSError as error:
            self._degrade(error)
            self.dropped += 1
            return
        self._maintain(wall)

    def _add(
        self,
        file: _File,
        topic: str,
        schema_name: str,
        data: bytes,
        publish_ns: int | None,
        log_ns: int,
    ) -> None:
        channel_id = file.channel_ids.get(topic)
        if channel_id is None:
            encoding, schema_data = self._schema(schema_name)
            schema_id = file.schema_ids.get(schema_name)
            if schema_id is None:
                schema_id = file.writer.register_schema(
                    name=schema_name, encoding=encoding, data=schema_data
                )
                file.schema_ids[schema_name] = schema_id
            channel_id = file.writer.register_channel(
                topic=topic,
                message_encoding=(
                    MessageEncoding.Protobuf
                    if encoding == SchemaEncoding.Protobuf
                    else MessageEncoding.JSON
                ),
                schema_id=schema_id,
                metadata={"robot_id": self.robot_id},
            )
            file.channel_ids[topic] = channel_id
        log_ns = max(log_ns, self._last_log_ns)  # the time line never runs backwards
        publish = log_ns if publish_ns is None else publish_ns
        sequence = file.messages % 2**32
        if not record_fits(channel_id, sequence, log_ns, publish):
            self.dropped += 1
            return
        self._last_log_ns = log_ns
        file.writer.add_message(
            channel_id=channel_id,
            log_time=log_ns,
            publish_time=publish,
            data=data,
            sequence=sequence,
        )
        file.messages += 1
        file.dirty = True
        self.messages_written += 1

    def _maintain(self, wall: int) -> None:
        """Flush when due; rotate when the file is too big or too old (lock held)."""
        file = self._file
        if file is None:
            return
        if wall - self._last_flush_ns >= self.flush_interval_s * 1e9:
            self._flush_locked(wall)
        if self._file is not file:
            return
        try:
            too_big = file.stream.tell() >= self.rotate_bytes
        except OSError as error:
            self._degrade(error)
            return
        if too_big or wall - file.opened_ns >= self.rotate_s * 1e9:
            self._finish_file()
            self._open_new_file(wall)

    def _flush_locked(self, wall: int) -> None:
        file = self._file
        self._last_flush_ns = wall
        if file is None or not file.dirty:
            return
        try:
            file.writer.flush()  # type: ignore[no-untyped-call]
            file.dirty = False
        except OSError as error:
            self._degrade(error)

    def _metadata(self) -> dict[str, str]:
        opened = self._file.opened_ns if self._file is not None else self._wall_ns()
        return {
            "robot_id": self.robot_id,
            "software_version": self.version,
            "file_index": str(self._file_index - 1),
            "opened_wall_ns": str(opened),
            "time_base": self.time_base,
            **self._meta,
        }

    def _open_new_file(self, wall: int | None = None) -> bool:
        """Open the next file; write metadata and the sticky messages (lock held)."""
        wall = self._wall_ns() if wall is None else wall
        stamp = datetime.fromtimestamp(wall / 1e9, tz=UTC).strftime("%Y%m%dT%H%M%S")
        for _ in range(10_000):  # a restarted daemon may reuse the same second: skip taken names
            path = self.directory / f"{self.robot_id}-{stamp}-{self._file_index}.mcap"
            self._file_index += 1
            if not path.exists():
                break
        stream: IO[bytes] | None = None
        try:
            self.directory.mkdir(parents=True, exist_ok=True)
            stream = self._opener(path)
            writer = Writer(
                stream,
                chunk_size=self._chunk_size,
                compression=self._compression,
                enable_crcs=True,
                enable_data_crcs=True,
            )
            file = _File(path, stream, writer, wall)
            self._file = file
            self.files.append(path)
            writer.start(profile="", library=f"{self.library} {self.version}")
            writer.add_metadata(self.metadata_name, self._metadata())
            log_now = max(self.log_ns(), self._last_log_ns)
            for sticky in list(self._sticky.values()):
                self._add(
                    file,
                    sticky.topic,
                    sticky.schema_name,
                    sticky.data,
                    sticky.publish_time_ns,
                    log_now,
                )
            writer.flush()  # type: ignore[no-untyped-call]
            file.dirty = False
            self._last_flush_ns = wall
        except OSError as error:
            self._degrade(error, stream)
            return False
        if self.degraded:
            self.degraded = False
            if self.on_recovered is not None:
                hook = self.on_recovered
                self._pending.append(lambda: hook(path))
        return True

    def _finish_file(self) -> None:
        file = self._file
        if file is None:
            return
        try:
            file.writer.finish()  # type: ignore[no-untyped-call]
            file.stream.flush()
            fd = _fileno(file.stream)
            if fd >= 0:
                os.fsync(fd)  # a finished file survives a power cut
            file.stream.close()
            self._file = None
        except OSError as error:
            self._degrade(error)

    def _degrade(self, error: OSError, stream: IO[bytes] | None = None) -> None:
        """Abandon the current file after a write error; schedule a retry (lock held)."""
        broken = self._file.stream if self._file is not None else stream
        self._file = None
        if broken is not None:
            try:
                broken.close()
            except OSError:
                pass  # the buffered tail cannot be written either; flushed data stays valid
        self.last_error = f"MCAP recording to {self.directory} failed: {error}"
        self._next_retry_ns = self._wall_ns() + int(self.retry_interval_s * 1e9)
        if not self.degraded:
            self.degraded = True
            if self.on_degraded is not None:
                hook, text = self.on_degraded, self.last_error
                self._pending.append(lambda: hook(text))

    def _drain(self) -> None:
        """Run the hooks queued under the lock, after releasing it (never raises)."""
        with self._lock:
            if not self._pending:
                return
            pending, self._pending = self._pending, []
        for callback in pending:
            try:
                callback()
            except Exception:  # noqa: BLE001 - a hook must not break recording
                pass

    def _flush_loop(self) -> None:
        # wake 4x per interval, flush data older than 3/4 interval: nothing waits longer
        # than flush_interval_s unflushed, and chunks stay about one interval long
        period_s = self.flush_interval_s / 4.0
        last_sync = time.monotonic()
        while not self._stop.wait(period_s):
            fd = -1
            with self._lock:
                if self._closed:
                    return
                now = self._wall_ns()
                if self._file is None:
                    if self.degraded and now >= self._next_retry_ns:
                        self._open_new_file(now)
                elif now - self._file.opened_ns >= self.rotate_s * 1e9:
                    self._finish_file()  # a quiet stream still rotates on time
                    self._open_new_file(now)
                elif now - self._last_flush_ns >= 0.75 * self.flush_interval_s * 1e9:
                    self._flush_locked(now)
                sync_due = time.monotonic() - last_sync >= self.fsync_interval_s
                if self._file is not None and sync_due:
                    fd = _fileno(self._file.stream)
            if fd >= 0:
                # outside the lock: a slow disk must not stall the callers
                last_sync = time.monotonic()
                try:
                    os.fsync(fd)
                except OSError:
                    self.fsync_errors += 1  # rotated/closed meanwhile, or an I/O error
            self._drain()


def _fileno(stream: IO[bytes]) -> int:
    try:
        return int(stream.fileno())
    except (AttributeError, OSError, ValueError):
        return -1
