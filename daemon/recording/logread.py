"""Reading fare-patrol MCAP logs back, including files cut short by a crash.

Contract (``docs/report.md``, DAEMON_INTERFACES.md):

* ``read_logs(paths)`` reads one file or a rotated set, ordered by the wall time each file
  was opened (its ``fare-patrol`` metadata record; files without one: the log time of their
  first message; ties and empty files: by name), and returns a ``ReadResult`` whose
  ``records`` iterate every complete message of every file in file order, lazily (a 24 h log
  never sits in memory). Topics can be filtered up front (``topics=``) so the messages the
  caller does not want are skipped without being copied.
* **Salvage.** ``mcap``'s ``SeekingReader`` reads the footer first and so gives nothing on a
  truncated file (PLATFORM.md §2.3). We walk the top-level records from the start instead,
  like ``StreamReader``, and stop at the first record that does not fit in the file or does
  not parse (a chunk that is cut, fails to decompress or fails its CRC). Every record before
  it is kept. ``LogFile.lost_bytes`` is the size of the file after the last complete record;
  ``LogFile.lost_span_s`` estimates how much patrol (sim) time that was, from the salvaged
  part's bytes per second of publish time; when the header of the cut chunk survived, its
  log-time range gives ``lost_wall_span_s`` exactly.
* **Format checks.** A file that is not MCAP, has a foreign profile (ROS bags) or a channel
  whose schema is missing or not one of ours (``fare.*`` as JSON, ``foxglove.*``; the known
  topics must carry their documented schema) raises ``LogFormatError`` with one line naming
  the file and the problem. Such errors found while iterating are raised from the iterator.
* **Encodings.** ``fare.*`` channels are JSON; ``foxglove.*`` channels are protobuf (or JSON
  in older logs). ``LogRecord.json()`` returns both as the same dict: protobuf messages in
  the conventions of Foxglove's JSON schemas (``foxglove.to_json_dict``).

Layout of a record in the file (MCAP spec): ``opcode u8, length u64, body``; messages inside
chunks use the same framing after decompression. We parse message bodies with ``struct``
rather than ``mcap``'s record classes because the report reads millions of them.
"""

from __future__ import annotations

import io
import json
import struct
import zlib
from collections.abc import Callable, Collection, Generator, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any

import lz4.frame  # type: ignore[import-untyped]
import zstandard
from mcap.data_stream import ReadDataStream
from mcap.opcode import Opcode
from mcap.records import Channel, Chunk, Metadata, Schema

from fare_patrol.daemon.recording.foxglove import decode, to_json_dict
from fare_patrol.daemon.recording.topics import FOREIGN_PROFILES, SCHEMA_PREFIXES, expected_schema

__all__ = [
    "LogFile",
    "LogFormatError",
    "LogRecord",
    "ReadResult",
    "read_all",
    "read_logs",
]

MAGIC = b"\x89MCAP0\r\n"
_RECORD_HEAD = struct.Struct("<BQ")
_MESSAGE_HEAD = struct.Struct("<HIQQ")  # channel_id, sequence, log_time, publish_time
_CHUNK_TIMES = struct.Struct("<QQ")
# a record bigger than this is corruption, not data (the recorder's chunks are ~1 MiB)
_MAX_RECORD_BYTES = 1 << 30

_OP_MESSAGE = int(Opcode.MESSAGE)
_OP_SCHEMA = int(Opcode.SCHEMA)
_OP_CHANNEL = int(Opcode.CHANNEL)


class LogFormatError(ValueError):
    """A log file is not a readable fare-patrol MCAP; the message is one line naming it."""

    def __init__(self, path: Path | str, problem: str) -> None:
        self.path = str(path)
        self.problem = " ".join(problem.split())
        super().__init__(f"{self.path}: {self.problem}")


@dataclass(frozen=True, slots=True)
class LogRecord:
    """One recorded message. ``publish_time_ns`` is sim time (``stamp_s * 1e9``) when known;
    ``log_time_ns`` is the recorder's time line (sim time when the daemon followed a
    simulator's clock, else wall time). ``encoding`` is the channel's message encoding."""

    topic: str
    schema_name: str
    log_time_ns: int
    publish_time_ns: int
    data: bytes
    encoding: str = "json"

    def json(self) -> Any:
        """The message as JSON data: ``fare.*`` channels are JSON; a protobuf ``foxglove.*``
        message is decoded into the dict its Foxglove JSON schema describes."""
        if self.encoding == "protobuf":
            return to_json_dict(decode(self.schema_name, self.data))
        return json.loads(self.data)


@dataclass
class LogFile:
    """What reading one file found. Filled in while its records are iterated."""

    path: Path
    size_bytes: int
    profile: str = ""
    library: str = ""
    complete: bool = False
    """The footer and the closing magic were read: the writer finished the file."""
    messages: int = 0
    good_bytes: int = 0
    """Offset just after the last complete record (= ``size_bytes`` for a complete file)."""
    problem: str = ""
    """Why reading stopped early (empty for a complete file)."""
    first_log_ns: int | None = None
    last_log_ns: int | None = None
    first_publish_ns: int | None = None
    last_publish_ns: int | None = None
    lost_wall_span_s: float | None = None
    """Log-time span of a chunk that was cut, when its header survived (wall seconds in
    files whose ``time_base`` is ``wall``, sim seconds in ``bridge`` files; the name is
    kept for the report's JSON)."""
    data_end: bool = False
    """The data section was complete; only (part of) the summary index is missing."""
    done: bool = False

    @property
    def lost_bytes(self) -> int:
        return 0 if self.complete else max(0, self.size_bytes - self.good_bytes)

    @property
    def salvaged(self) -> bool:
        return self.done and not self.complete

    @property
    def lost_span_s(self) -> float:
        """Estimated sim time lost: lost bytes at the salvaged part's bytes per sim second."""
        if self.complete or self.data_end or self.lost_bytes == 0:
            return 0.0
        if self.first_publish_ns is None or self.last_publish_ns is None or self.good_bytes <= 0:
            return 0.0
        span_s = (self.last_publish_ns - self.first_publish_ns) / 1e9
        if span_s <= 0.0:
            return 0.0
        return self.lost_bytes * span_s / self.good_bytes

    def summary(self) -> str:
        """One line: name, messages, and what was lost."""
        name = self.path.name
        if self.complete:
            return f"{name}: complete, {self.messages} messages"
        text = (
            f"{name}: salvaged {self.messages} messages; lost {self.lost_bytes} bytes after "
            f"offset {self.good_bytes} (~{self.lost_span_s:.1f} s of patrol)"
        )
        if self.lost_wall_span_s is not None:
            text += f"; the cut chunk covered {self.lost_wall_span_s:.1f} s of log time"
        return text + (f" [{self.problem}]" if self.problem else "")


@dataclass
class ReadResult:
    """Records of a set of files (lazy iterator) and, once iterated, what each file held."""

    records: Iterator[LogRecord]
    files: list[LogFile]
    metadata: list[tuple[str, dict[str, str]]] = field(default_factory=list)
    errors: list[str] = field(default_factory=list)

    @property
    def salvaged(self) -> bool:
        """True when at least one file was cut short and only its complete records were read."""
        return any(item.salvaged for item in self.files)

    @property
    def lost_bytes(self) -> int:
        return sum(item.lost_bytes for item in self.files)

    @property
    def lost_span_s(self) -> float:
        return sum(item.lost_span_s for item in self.files)


TopicFilter = Callable[[str], bool]


def _topic_filter(topics: Collection[str] | TopicFilter | None) -> TopicFilter:
    if topics is None:
        return lambda _topic: True
    if callable(topics):
        return topics
    wanted = frozenset(topics)
    return lambda topic: topic in wanted


def read_logs(
    paths: Sequence[Path | str], *, topics: Collection[str] | TopicFilter | None = None
) -> ReadResult:
    """Open ``paths`` (checked now: missing, not MCAP, foreign) and iterate them lazily in order.

    ``topics`` is a set of topic names or a predicate; other messages are skipped cheaply.
    Raises ``LogFormatError`` for a file that cannot be ours; the returned iterator raises
    it too when a foreign schema shows up later in a file.
    """
    if not paths:
        raise LogFormatError("<none>", "no log files given")
    files: list[LogFile] = []
    starts: list[tuple[int, str]] = []
    for raw in paths:
        path = Path(raw)
        info, start_ns = _probe(path)
        files.append(info)
        starts.append((start_ns if start_ns is not None else 2**63, path.name))
    order = sorted(range(len(files)), key=lambda index: starts[index])
    ordered = [files[index] for index in order]
    result = ReadResult(records=iter(()), files=ordered)
    result.records = _iterate(result, _topic_filter(topics))
    return result


def read_all(
    paths: Sequence[Path | str], *, topics: Collection[str] | TopicFilter | None = None
) -> tuple[list[LogRecord], ReadResult]:
    """``read_logs`` materialised: every record in a list, and the filled-in result."""
    result = read_logs(paths, topics=topics)
    records = list(result.records)
    return records, result


def _iterate(result: ReadResult, wanted: TopicFilter) -> Iterator[LogRecord]:
    for info in result.files:
        scanner = _Scanner(info, wanted, result)
        yield from scanner.run()


def _probe(path: Path) -> tuple[LogFile, int | None]:
    """Check ``path`` can be ours and find when it starts: the wall time it was opened
    (``opened_wall_ns`` of its first metadata record), else its first message's log time."""
    if not path.exists():
        raise LogFormatError(path, "no such file")
    if not path.is_file():
        raise LogFormatError(path, "not a regular file")
    info = LogFile(path=path, size_bytes=path.stat().st_size)
    probe = ReadResult(records=iter(()), files=[])
    scanner = _Scanner(LogFile(path=path, size_bytes=info.size_bytes), lambda _t: True, probe)
    first_log_ns = scanner.first_message_time()
    info.profile = scanner.info.profile
    info.library = scanner.info.library
    for name, metadata in probe.metadata:
        opened = metadata.get("opened_wall_ns", "")
        if name == "fare-patrol" and opened.isdigit():
            return info, int(opened)
    return info, first_log_ns


class _Scanner:
    """Walks one file's records from the start; stops at the first incomplete one."""

    def __init__(self, info: LogFile, wanted: TopicFilter, result: ReadResult) -> None:
        self.info = info
        self.wanted = wanted
        self.result = result
        self.schemas: dict[int, Schema] = {}
        # channel id -> (topic, schema name, wanted?, message encoding)
        self.channels: dict[int, tuple[str, str, bool, str]] = {}
        self._dctx = zstandard.ZstdDecompressor()

    # --- framing ----------------------------------------------------------------------
    def _records(self, handle: IO[bytes]) -> Iterator[tuple[int, bytes]]:
        """``(opcode, body)`` of every complete top-level record; sets ``good_bytes``."""
        info = self.info
        if info.size_bytes == 0:
            info.problem = "empty file (nothing was written before the crash)"
            return
        magic = handle.read(len(MAGIC))
        if not MAGIC.startswith(magic):
            raise LogFormatError(info.path, "not an MCAP file (bad magic bytes)")
        if len(magic) < len(MAGIC):
            info.problem = "cut inside the magic bytes"
            return
        offset = len(MAGIC)
        info.good_bytes = offset
        while True:
            head = handle.read(_RECORD_HEAD.size)
            if len(head) == 0:
                info.problem = "no footer (the writer never finished the file)"
                return
            if len(head) < _RECORD_HEAD.size:
                info.problem = f"record header cut at offset {offset}"
                return
            opcode, length = _RECORD_HEAD.unpack(head)
            if length > _MAX_RECORD_BYTES or offset + _RECORD_HEAD.size + length > info.size_bytes:
                self._note_cut(opcode, handle, length, offset)
                return
            body = handle.read(length)
            if len(body) < length:
                info.problem = f"record cut at offset {offset}"
                return
            yield opcode, body
            offset += _RECORD_HEAD.size + length
            info.good_bytes = offset
            if opcode == Opcode.FOOTER:
                tail = handle.read(len(MAGIC))
                if tail == MAGIC:
                    info.good_bytes = offset + len(MAGIC)
                    info.complete = info.good_bytes == info.size_bytes
                    if not info.complete:
                        info.problem = "bytes after the closing magic"
                else:
                    info.problem = "closing magic missing after the footer"
                return

    def _note_cut(self, opcode: int, handle: IO[bytes], length: int, offset: int) -> None:
        name = _opcode_name(opcode)
        self.info.problem = f"{name} record at offset {offset} cut by the end of the file"
        if opcode == Opcode.CHUNK:
            times = handle.read(_CHUNK_TIMES.size)
            if len(times) == _CHUNK_TIMES.size:
                start_ns, end_ns = _CHUNK_TIMES.unpack(times)
                last = self.info.last_log_ns
                begin = max(start_ns, last) if last is not None else start_ns
                if end_ns >= begin:
                    self.info.lost_wall_span_s = (end_ns - begin) / 1e9

    # --- records ----------------------------------------------------------------------
    def _schema(self, body: bytes) -> None:
        schema = Schema.read(ReadDataStream(io.BytesIO(body)))
        self.schemas[schema.id] = schema

    def _channel(self, body: bytes) -> None:
        channel = Channel.read(ReadDataStream(io.BytesIO(body)))
        path = self.info.path
        topic = channel.topic
        if channel.schema_id == 0 or channel.schema_id not in self.schemas:
            raise LogFormatError(path, f"channel {topic!r} has no schema (not a fare-patrol log)")
        schema = self.schemas[channel.schema_id]
        name = schema.name
        if not name.startswith(SCHEMA_PREFIXES):
            raise LogFormatError(
                path,
                f"channel {topic!r} has foreign schema {name!r} ({schema.encoding}); "
                "a fare-patrol log has only fare.* and foxglove.* schemas",
            )
        expected = expected_schema(topic)
        if expected is not None and name != expected:
            raise LogFormatError(
                path, f"channel {topic!r} has schema {name!r}, expected {expected!r}"
            )
        if name.startswith("fare.") and channel.message_encoding != "json":
            raise LogFormatError(
                path,
                f"channel {topic!r} ({name}) is encoded as {channel.message_encoding!r}, "
                "expected 'json'",
            )
        if name.startswith("foxglove.") and channel.message_encoding not in ("json", "protobuf"):
            raise LogFormatError(
                path,
                f"channel {topic!r} ({name}) is encoded as {channel.message_encoding!r}, "
                "expected 'protobuf' or 'json'",
            )
        self.channels[channel.id] = (topic, name, self.wanted(topic), channel.message_encoding)

    def _chunk_payload(self, body: bytes) -> bytes | None:
        chunk = Chunk.read(ReadDataStream(io.BytesIO(body)))
        try:
            if chunk.compression == "zstd":
                data = self._dctx.decompress(chunk.data, max_output_size=chunk.uncompressed_size)
            elif chunk.compression == "lz4":
                data = lz4.frame.decompress(chunk.data)
            elif chunk.compression == "":
                data = chunk.data
            else:
                raise LogFormatError(
                    self.info.path, f"chunk compression {chunk.compression!r} is not supported"
                )
        except (zstandard.ZstdError, RuntimeError) as error:
            self.info.problem = f"chunk does not decompress ({error})"
            return None
        if len(data) != chunk.uncompressed_size:
            self.info.problem = "chunk decompressed to the wrong size"
            return None
        if chunk.uncompressed_crc != 0 and zlib.crc32(data) != chunk.uncompressed_crc:
            self.info.problem = "chunk fails its CRC"
            return None
        return data

    def _inner(self, data: bytes) -> Iterator[LogRecord]:
        """Records of one decompressed chunk (or one framed top-level message): the hot loop
        of a long log (kept flat and local)."""
        view = memoryview(data)
        position = 0
        total = len(data)
        unpack_head = _RECORD_HEAD.unpack_from
        unpack_message = _MESSAGE_HEAD.unpack_from
        head_size = _RECORD_HEAD.size
        body_offset = _MESSAGE_HEAD.size
        channels = self.channels
        info = self.info
        while position + head_size <= total:
            opcode, length = unpack_head(view, position)
            start = position + head_size
            end = start + length
            if end > total:
                raise LogFormatError(info.path, "a record inside a chunk overruns the chunk")
            position = end
            if opcode == _OP_MESSAGE:
                channel_id, _sequence, log_ns, publish_ns = unpack_message(view, start)
                info.messages += 1
                if info.first_log_ns is None:
                    info.first_log_ns = log_ns
                info.last_log_ns = log_ns
                if publish_ns > 0:
                    if info.first_publish_ns is None or publish_ns < info.first_publish_ns:
                        info.first_publish_ns = publish_ns
                    if info.last_publish_ns is None or publish_ns > info.last_publish_ns:
                        info.last_publish_ns = publish_ns
                channel = channels.get(channel_id)
                if channel is None:
                    raise LogFormatError(info.path, f"message on unknown channel id {channel_id}")
                if channel[2]:
                    data_bytes = bytes(view[start + body_offset : end])
                    yield LogRecord(
                        channel[0], channel[1], log_ns, publish_ns, data_bytes, channel[3]
                    )
            elif opcode == _OP_SCHEMA:
                self._schema(bytes(view[start:end]))
            elif opcode == _OP_CHANNEL:
                self._channel(bytes(view[start:end]))

    def _top(self, handle: IO[bytes]) -> Iterator[LogRecord]:
        for opcode, body in self._records(handle):
            if opcode == Opcode.HEADER:
                stream = ReadDataStream(io.BytesIO(body))
                self.info.profile = stream.read_prefixed_string()
                self.info.library = stream.read_prefixed_string()
                if self.info.profile in FOREIGN_PROFILES:
                    raise LogFormatError(
                        self.info.path,
                        f"a {self.info.profile} bag, not a fare-patrol log "
                        f"(profile {self.info.profile!r})",
                    )
            elif opcode == Opcode.CHUNK:
                data = self._chunk_payload(body)
                if data is None:
                    # damaged: everything from this chunk on is lost (good_bytes is its start)
                    return
                yield from self._inner(data)
            elif opcode == Opcode.MESSAGE:
                # a message outside any chunk (rare): framed again for the one message loop
                yield from self._inner(_RECORD_HEAD.pack(opcode, len(body)) + body)
            elif opcode == Opcode.SCHEMA:
                self._schema(body)
            elif opcode == Opcode.CHANNEL:
                self._channel(body)
            elif opcode == Opcode.METADATA:
                metadata = Metadata.read(ReadDataStream(io.BytesIO(body)))
                self.result.metadata.append((metadata.name, dict(metadata.metadata)))
            elif opcode == Opcode.DATA_END:
                self.info.data_end = True  # summary records follow; we never need them

    def run(self) -> Generator[LogRecord, None, None]:
        try:
            with self.info.path.open("rb") as handle:
                yield from self._top(handle)
        except LogFormatError:
            raise
        except (struct.error, UnicodeDecodeError, ValueError) as error:
            # a record that framed correctly but does not parse: treat like a cut
            self.info.problem = f"unparsable record ({type(error).__name__}: {error})"
        except OSError as error:
            raise LogFormatError(self.info.path, f"cannot read ({error.strerror})") from None
        finally:
            self.info.done = True
        if self.info.problem and not self.info.complete:
            self.result.errors.append(self.info.summary())

    def first_message_time(self) -> int | None:
        """Scan until the first message; checks magic, profile and early schemas."""
        records = self.run()
        for _ in records:
            break  # ``wanted`` is true for every topic: the first message stops the scan
        records.close()
        return self.info.first_log_ns if self.info.messages else None


def _opcode_name(opcode: int) -> str:
    try:
        return Opcode(opcode).name.lower()
    except ValueError:
        return f"unknown (opcode {opcode:#x})"
