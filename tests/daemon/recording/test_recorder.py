"""MCAP recorder: topics and schemas, Foxglove field names, rotation, flush bound, disk full."""

from __future__ import annotations

import base64
import errno
import inspect
import io
import json
import math
import re
import signal
import subprocess
import sys
import textwrap
import threading
import time
import zlib
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from google.protobuf import descriptor_pb2, descriptor_pool, message_factory
from mcap.reader import NonSeekingReader, make_reader
from mcap.records import Chunk, DataEnd
from mcap.stream_reader import StreamReader

from fare_patrol.daemon.plans import plan_message
from fare_patrol.daemon.protocol import (
    Alert,
    Cancel,
    Clock,
    Goal,
    Keys,
    PatrolStatus,
    PlanMessage,
    RevisitReport,
    RobotPose,
)
from fare_patrol.daemon.recording import foxglove
from fare_patrol.daemon.recording.recorder import NullRecorder, Recorder, RecordSink
from fare_patrol.daemon.recording.schemas import model_schema, viewer_rules
from fare_patrol.daemon.recording.topics import expected_schema
from fare_patrol.daemon.recording.writer import MAX_TIME_NS, record_fits
from fare_patrol.planner.grid import OccupancyGrid, Pose
from fare_patrol.planner.types import PatrolPlan, PlanMetrics, PlanOptions, SensorModel, Waypoint
from tests.helpers.maps import ROOT

T0_NS = 1_700_000_000 * 10**9


class FakeWall:
    """An injected wall clock [ns] that only moves when told to."""

    def __init__(self) -> None:
        self.ns = T0_NS

    def __call__(self) -> int:
        return self.ns

    def advance(self, seconds: float) -> None:
        self.ns += int(seconds * 1e9)


def make_grid() -> OccupancyGrid:
    occupancy = np.zeros((12, 16), dtype=np.int8)
    occupancy[0, :] = 100  # top row of the image is a wall
    occupancy[:, 0] = 100
    occupancy[5, 8] = -1
    return OccupancyGrid(occupancy, 0.25, Pose(-1.0, -2.0, 0.0), source="test", sha256="ab" * 32)


def make_plan(grid: OccupancyGrid) -> PatrolPlan:
    waypoints = (Waypoint(1.0, 0.0, 0.0), Waypoint(2.0, -0.5, math.pi / 2))
    path = np.array([[1.0, 0.0], [2.0, -0.5], [1.0, 0.0]])
    metrics = PlanMetrics(
        waypoint_count=2,
        length_m=2.2,
        rotation_rad=3.1,
        revisit_time_s=13.3,
        coverage=0.9,
        seen_cells=100,
        floor_cells=111,
        compute_time_s=0.01,
        leg_lengths_m=(1.1, 1.1),
        leg_times_s=(6.0, 7.3),
    )
    return PatrolPlan(
        grid=grid,
        options=PlanOptions(sensor=SensorModel(math.radians(90.0), 2.0)),
        start=Pose(1.0, 0.0, 0.0),
        waypoints=waypoints,
        path_m=path,
        waypoint_path_index=(0, 1),
        seen=np.zeros(grid.shape, dtype=np.bool_),
        metrics=metrics,
    )


def pose(i: int) -> RobotPose:
    return RobotPose(stamp_s=0.05 * i, x_m=1.0 + 0.01 * i, y_m=0.5, yaw_rad=0.1 * i % 3.0)


def new_recorder(tmp_path: Path, wall: FakeWall, **kwargs: Any) -> Recorder:
    kwargs.setdefault("autoflush", False)
    return Recorder(tmp_path / "mcap", "r1", wall_ns=wall, version="9.9.9", **kwargs)


def decode_with_file_schema(schema: Any, data: bytes) -> dict[str, Any]:
    """A protobuf message decoded with nothing but the schema stored in the file (its
    FileDescriptorSet), as a viewer does; then in Foxglove's JSON conventions."""
    files = descriptor_pb2.FileDescriptorSet.FromString(schema.data)
    pool = descriptor_pool.DescriptorPool()
    for file in files.file:
        pool.Add(file)
    cls = message_factory.GetMessageClass(pool.FindMessageTypeByName(schema.name))
    return foxglove.to_json_dict(cls.FromString(data))


def decoded(schema: Any, channel: Any, data: bytes) -> Any:
    if channel.message_encoding == "protobuf":
        return decode_with_file_schema(schema, data)
    return json.loads(data)


def read_all(path: Path) -> list[tuple[str, str, Any, int, int]]:
    """(topic, schema name, decoded message, log_time, publish_time) of a complete file."""
    with open(path, "rb") as stream:
        reader = make_reader(stream)
        return [
            (
                channel.topic,
                schema.name,
                decoded(schema, channel, message.data),
                message.log_time,
                message.publish_time,
            )
            for schema, channel, message in reader.iter_messages(log_time_order=False)
        ]


def salvage_count(data: bytes) -> int:
    """How many messages mcap's NonSeekingReader yields from (possibly cut) bytes."""
    count = 0
    try:
        for _ in NonSeekingReader(io.BytesIO(data)).iter_messages(log_time_order=False):
            count += 1
    except Exception:
        pass
    return count


def conforms(value: Any, schema: dict[str, Any], where: str = "$") -> list[str]:
    """A small JSON-schema check: object keys must be declared properties (or match a
    ``patternProperties`` pattern), types must match, ``null`` only where not required."""
    problems: list[str] = []
    if value is None:
        return []
    if "oneOf" in schema:
        if value not in [option.get("const") for option in schema["oneOf"]]:
            problems.append(f"{where}: {value!r} not an allowed enum value")
        return problems
    kind = schema.get("type")
    if kind == "object":
        if not isinstance(value, dict):
            return [f"{where}: not an object"]
        properties = schema.get("properties", {})
        patterns = schema.get("patternProperties", {})
        for key in schema.get("required", []):
            if key not in value:
                problems.append(f"{where}: missing {key}")
        for key, item in value.items():
            matching = [p for p in patterns if re.search(p, key)]
            if key in properties:
                problems += conforms(item, properties[key], f"{where}.{key}")
            elif matching:
                problems += conforms(item, patterns[matching[0]], f"{where}.{key}")
            elif isinstance(schema.get("additionalProperties"), dict):
                problems += conforms(item, schema["additionalProperties"], f"{where}.{key}")
            elif schema.get("additionalProperties") is not True:
                problems.append(f"{where}: unknown field {key}")
    elif kind == "array":
        if not isinstance(value, list):
            return [f"{where}: not an array"]
        for index, item in enumerate(value):
            problems += conforms(item, schema.get("items", {}), f"{where}[{index}]")
        if "minItems" in schema and len(value) < schema["minItems"]:
            problems.append(f"{where}: fewer than {schema['minItems']} items")
        if "maxItems" in schema and len(value) > schema["maxItems"]:
            problems.append(f"{where}: more than {schema['maxItems']} items")
    elif kind == "integer" and not (isinstance(value, int) and not isinstance(value, bool)):
        problems.append(f"{where}: not an integer")
    elif kind == "number" and not isinstance(value, int | float):
        problems.append(f"{where}: not a number")
    elif kind == "string" and not isinstance(value, str):
        problems.append(f"{where}: not a string")
    elif kind == "boolean" and not isinstance(value, bool):
        problems.append(f"{where}: not a boolean")
    return problems


def _status(stamp_s: float) -> PatrolStatus:
    return PatrolStatus(robot_id="r1", stamp_s=stamp_s, state="patrolling")


def _revisit(stamp_s: float) -> RevisitReport:
    return RevisitReport(
        robot_id="r1",
        plan_id="plan-1",
        stamp_s=stamp_s,
        planned_revisit_s=13.3,
        deadline_s=20.0,
        waypoint_idleness_s=[1.0, 2.0],
        current_idleness_s=2.0,
        average_idleness_s=1.5,
        worst_idleness_s=2.0,
        cell_worst_idleness_s=3.0,
        cell_mean_idleness_s=1.0,
        cells_seen_fraction=0.5,
        overdue_waypoints=[],
    )


class Cells:
    """A ``foxglove.CellIdleness`` over ``make_grid()``: the left half seen ``age_s`` ago,
    the right half never."""

    def __init__(self, grid: OccupancyGrid, now_s: float, age_s: float) -> None:
        self.grid = grid
        self.now_s = now_s
        self.deadline_s = 20.0
        size = grid.rows * grid.cols
        self.last_seen_s = np.full(size, now_s - age_s)
        self.in_plan = grid.free.reshape(-1).copy()
        columns = np.tile(np.arange(grid.cols), grid.rows)
        self.ever_seen = columns < grid.cols // 2


def test_every_topic_has_its_schema_and_the_json_matches_it(tmp_path: Path) -> None:
    wall = FakeWall()
    grid = make_grid()
    keys = Keys("r1")
    recorder = new_recorder(tmp_path, wall)
    recorder.record_map(grid, stamp_s=1.0)
    recorder.record_plan(plan_message(make_plan(grid), "plan-1", "r1", grid.sha256, 1.5))
    for i in range(5):
        recorder.record_pose(pose(i))
    goal = Goal(goal_id="g1", seq=0, plan_id="plan-1", x_m=1.0, y_m=0.0, yaw_rad=0.0, stamp_s=2.0)
    recorder.record(keys.goal, goal)
    recorder.record_goal(goal)
    alert = Alert(
        robot_id="r1",
        alert_id="a",
        kind="waypoint_overdue",
        active=True,
        stamp_s=3.0,
        message="m",
        waypoint_index=1,
    )
    recorder.record(keys.patrol_alert, alert)
    recorder.record_alert(alert)
    recorder.record(keys.cancel, Cancel(goal_id=None, reason="stop"), stamp_s=3.0)
    recorder.record(keys.patrol_status, _status(3.5))
    recorder.record_status(_status(3.5))
    recorder.record_revisit(_revisit(3.6), lambda: Cells(grid, 3.6, 10.0))
    recorder.record_log("warning", "something", stamp_s=4.0)
    recorder.close()

    (path,) = recorder.files
    assert path.name == "r1-20231114T221320-0.mcap"
    records = read_all(path)
    topics = {topic: schema for topic, schema, *_ in records}
    written = ("/map", "/map/info", "/plan", "/plan/path", "/plan/waypoints", "/robot/fov")
    written += ("/robot/pose", "/tf", keys.goal, "/patrol/goal", keys.patrol_alert)
    written += ("/patrol/alerts", keys.cancel, keys.patrol_status, "/patrol/status")
    written += ("/patrol/revisit", "/revisit/idleness", "/log")
    # each with the schema the reader requires of it (the one table: daemon.logread)
    assert topics == {topic: expected_schema(topic) for topic in written}
    with open(path, "rb") as stream:
        summary = make_reader(stream).get_summary()
    assert summary is not None
    schemas = {schema.name: schema for schema in summary.schemas.values()}
    for schema in schemas.values():
        if schema.name.startswith("foxglove."):
            # the official schema: a FileDescriptorSet defining the type it is named after
            assert schema.encoding == "protobuf"
            files = descriptor_pb2.FileDescriptorSet.FromString(schema.data)
            assert f"{schema.name.replace('.', '/')}.proto" in [f.name for f in files.file]
        else:
            assert schema.encoding == "jsonschema"
            assert b"$ref" not in schema.data and b"$defs" not in schema.data
            body = json.loads(schema.data)
            assert body["title"] == schema.name
            viewer_rules(body, schema.name)  # what a Foxglove-compatible viewer accepts
    for channel in summary.channels.values():
        protobuf = schemas_by_id(summary)[channel.schema_id].startswith("foxglove.")
        assert channel.message_encoding == ("protobuf" if protobuf else "json")
    for topic, schema_name, message, _log, _publish in records:
        if schema_name.startswith("fare."):
            assert conforms(message, json.loads(schemas[schema_name].data)) == [], topic
    by_topic = {topic: (msg, log, pub) for topic, _s, msg, log, pub in records}
    # log time is the recorder's time line (wall time by default), publish time the stamp
    assert by_topic["fare/r1/bridge/goal"][1:] == (T0_NS, 2 * 10**9)
    assert by_topic["/log"][0]["level"] == 3
    assert by_topic["/log"][0]["timestamp"] == {"sec": T0_NS // 10**9, "nsec": 0}
    plan = by_topic["/plan"][0]
    assert plan["plan_id"] == "plan-1" and plan["map_sha256"] == "ab" * 32
    assert plan["leg_times_s"] == [6.0, 7.3] and plan["sensor_range_m"] == 2.0
    assert plan["path_m"] == [[1.0, 0.0], [2.0, -0.5], [1.0, 0.0]]
    scene = by_topic["/plan/waypoints"][0]
    assert [e["id"] for e in scene["entities"]] == ["waypoint/0", "waypoint/1", "path"]
    assert scene["deletions"][0]["type"] == 1
    assert scene["entities"][1]["texts"][0]["text"] == "1"
    assert len(scene["entities"][0]["triangles"][0]["points"]) % 3 == 0
    fov = by_topic["/robot/fov"][0]["entities"][0]
    assert (fov["frame_id"], fov["frame_locked"]) == ("base_link", True)
    goal_scene = by_topic["/patrol/goal"][0]["entities"][0]
    assert goal_scene["texts"][0]["text"] == "goal: waypoint 0"
    assert goal_scene["arrows"][0]["pose"]["position"]["x"] == 1.0
    alert_scene = by_topic["/patrol/alerts"][0]["entities"][0]
    assert alert_scene["texts"][0]["text"] == "waypoint_overdue #1"
    assert alert_scene["texts"][0]["pose"]["position"]["x"] == 2.0  # at waypoint 1
    assert by_topic["/patrol/status"][0]["robot_id"] == "r1"
    assert by_topic["/patrol/revisit"][0]["deadline_s"] == 20.0
    heat = by_topic["/revisit/idleness"][0]
    assert [f["name"] for f in heat["fields"]][-1] == "idleness_pct"
    tf = by_topic["/tf"][0]
    assert (tf["parent_frame_id"], tf["child_frame_id"]) == ("map", "base_link")
    with open(path, "rb") as stream:
        metadata = [m.metadata for m in make_reader(stream).iter_metadata()]
    assert metadata[0]["robot_id"] == "r1" and metadata[0]["software_version"] == "9.9.9"
    assert metadata[0]["opened_wall_ns"] == str(T0_NS) and metadata[0]["time_base"] == "wall"
    assert metadata[-1]["plan_id"] == "plan-1"


def schemas_by_id(summary: Any) -> dict[int, str]:
    return {schema_id: schema.name for schema_id, schema in summary.schemas.items()}


def test_crcs_are_on_and_the_file_is_complete(tmp_path: Path) -> None:
    wall = FakeWall()
    recorder = new_recorder(tmp_path, wall)
    for i in range(200):
        wall.advance(0.05)
        recorder.record_pose(pose(i))
    recorder.close()
    data = recorder.files[0].read_bytes()

    stream = StreamReader(io.BytesIO(data), emit_chunks=True, validate_crcs=True)
    records = list(stream.records)
    chunks = [r for r in records if isinstance(r, Chunk)]
    (data_end,) = [r for r in records if isinstance(r, DataEnd)]
    assert chunks and all(chunk.uncompressed_crc != 0 for chunk in chunks)
    assert data_end.data_section_crc != 0
    # the data-section CRC covers everything from the magic to the DataEnd record
    record = bytes([0x0F]) + (4).to_bytes(8, "little")
    end = data.index(record + data_end.data_section_crc.to_bytes(4, "little"))
    assert zlib.crc32(data[:end]) == data_end.data_section_crc
    assert len(read_all(recorder.files[0])) == 400


def test_the_log_time_line_is_the_injected_clock_and_never_runs_back(tmp_path: Path) -> None:
    wall = FakeWall()
    sim = [5 * 10**9]
    recorder = new_recorder(tmp_path, wall, log_ns=lambda: sim[0], time_base="bridge")
    recorder.record_pose(pose(1))
    sim[0] = 9 * 10**9
    recorder.record_pose(pose(2))
    sim[0] = 2 * 10**9  # a clock that went back (never the daemon's: it is monotonic)
    recorder.record_log("info", "late", stamp_s=0.5)
    recorder.close()
    times = [(topic, log) for topic, _s, _m, log, _p in read_all(recorder.files[0])]
    assert times == [
        ("/robot/pose", 5 * 10**9),
        ("/tf", 5 * 10**9),
        ("/robot/pose", 9 * 10**9),
        ("/tf", 9 * 10**9),
        ("/log", 9 * 10**9),
    ]
    with open(recorder.files[0], "rb") as stream:
        metadata = next(iter(make_reader(stream).iter_metadata())).metadata
    assert metadata["time_base"] == "bridge" and metadata["opened_wall_ns"] == str(T0_NS)


def test_heat_maps_follow_the_log_time_interval(tmp_path: Path) -> None:
    wall = FakeWall()
    sim = [0]
    grid = make_grid()
    recorder = new_recorder(tmp_path, wall, log_ns=lambda: sim[0], heat_interval_s=10.0)
    calls: list[float] = []

    def cells() -> Cells:
        calls.append(sim[0] / 1e9)
        return Cells(grid, sim[0] / 1e9, 15.0)

    for second in range(0, 31, 2):
        sim[0] = second * 10**9
        recorder.record_revisit(_revisit(float(second)), cells)
    recorder.close()
    assert calls == [0.0, 10.0, 20.0, 30.0]  # the cells are only copied when a map is due
    heats = [m for topic, _s, m, *_ in read_all(recorder.files[0]) if topic == "/revisit/idleness"]
    assert len(heats) == 4
    heat = heats[-1]
    cells_out = np.frombuffer(base64.b64decode(heat["data"]), np.uint8).reshape(-1, grid.cols, 5)
    assert cells_out.shape[0] == grid.rows  # a small map: one map cell per heat cell
    free_bottom_up = grid.free[::-1]
    seen_left = free_bottom_up & (np.arange(grid.cols) < grid.cols // 2)[None, :]
    never_right = free_bottom_up & ~seen_left
    # seen 15 s ago of a 20 s deadline: 75 %, coloured, translucent; never seen: blue
    assert (cells_out[seen_left][:, 4] == 75).all() and (cells_out[seen_left][:, 3] > 0).all()
    assert (cells_out[never_right][:, :4] == foxglove.NEVER_SEEN_RGBA).all()
    assert (cells_out[~free_bottom_up] == 0).all()  # not in the plan: transparent


def test_grid_rows_are_flipped_and_round_trip() -> None:
    grid = make_grid()
    message = foxglove.to_json_dict(foxglove.grid_message(grid, T0_NS))
    assert message["column_count"] == grid.cols and message["cell_stride"] == 5
    cells = np.frombuffer(base64.b64decode(message["data"]), np.uint8)
    cells = cells.reshape(grid.rows, grid.cols, 5)
    # Grid row 0 is at the origin (bottom); OccupancyGrid row 0 is the top (the wall here)
    assert (cells[-1, :, 4] == 100).all() and cells[0, 5, 4] == 0
    assert tuple(cells[-1, 3, :4]) == (20, 20, 20, 255)  # occupied: dark and opaque
    back = foxglove.grid_from_message(message)
    assert (back.occupancy == grid.occupancy).all()
    assert back.resolution_m == grid.resolution_m and back.origin == grid.origin


def test_inline_refs_removes_every_ref() -> None:
    schema = model_schema(PlanMessage)
    text = json.dumps(schema)
    assert "$ref" not in text and "$defs" not in text
    assert schema["properties"]["waypoints"]["items"]["properties"]["x_m"]["type"] == "number"


def test_rotation_by_size_repeats_map_and_plan_in_every_file(tmp_path: Path) -> None:
    wall = FakeWall()
    grid = make_grid()
    recorder = new_recorder(tmp_path, wall, rotate_bytes=30_000, chunk_size=4096)
    recorder.record_map(grid, stamp_s=0.0)
    recorder.record_plan(plan_message(make_plan(grid), "plan-1", "r1", grid.sha256, 0.0))
    for i in range(1500):
        wall.advance(0.05)
        recorder.record_pose(pose(i))
    recorder.close()
    assert len(recorder.files) >= 3
    names = [p.name for p in recorder.files]
    assert names == sorted(names, key=lambda n: int(n.rsplit("-", 1)[1].split(".")[0]))
    total_poses = 0
    for path in recorder.files:
        # the data section stops at the limit (plus one chunk); the summary and index follow
        assert path.stat().st_size < 2 * 30_000
        records = read_all(path)  # SeekingReader: every file is complete and indexed
        topics = [topic for topic, *_ in records]
        sticky = ["/map", "/map/info", "/plan", "/plan/path", "/plan/waypoints", "/robot/fov"]
        assert topics[:6] == sticky
        total_poses += topics.count("/robot/pose")
        with open(path, "rb") as stream:
            meta = [m.metadata for m in make_reader(stream).iter_metadata()][-1]
        assert meta["plan_id"] == "plan-1" and meta["map_sha256"] == grid.sha256
    assert total_poses == 1500


def test_rotation_by_time_uses_the_injected_wall_clock(tmp_path: Path) -> None:
    wall = FakeWall()
    recorder = new_recorder(tmp_path, wall, rotate_s=10.0)
    recorder.record_log("info", "first", stamp_s=0.0)
    wall.advance(9.0)
    recorder.record_log("info", "second", stamp_s=9.0)
    assert len(recorder.files) == 1
    wall.advance(1.5)
    recorder.record_log("info", "third", stamp_s=10.5)  # written, then the file rotates
    recorder.record_log("info", "fourth", stamp_s=10.6)
    recorder.close()
    assert len(recorder.files) == 2
    assert recorder.files[1].name == "r1-20231114T221330-1.mcap"
    first = [m["message"] for _t, _s, m, *_ in read_all(recorder.files[0])]
    second = [m["message"] for _t, _s, m, *_ in read_all(recorder.files[1])]
    assert first == ["first", "second", "third"] and second == ["fourth"]


def test_flush_bound_holds_for_truncated_files(tmp_path: Path) -> None:
    """Cut anywhere: every message recorded before the last flush that fits is readable."""
    wall = FakeWall()
    recorder = new_recorder(tmp_path, wall, flush_interval_s=1.0, chunk_size=1 << 20)
    checkpoints: list[tuple[int, int]] = []  # (file size after a flush, messages until then)
    written = 0
    for _second in range(12):
        for i in range(20):
            wall.advance(0.05)
            recorder.record_pose(pose(i))
            written += 2
        recorder.flush()
        checkpoints.append((recorder.files[0].stat().st_size, written))
    data = recorder.files[0].read_bytes()
    for cut in np.linspace(100, len(data), 17).astype(int).tolist():
        flushed = max((count for size, count in checkpoints if size <= cut), default=0)
        assert salvage_count(data[:cut]) >= flushed, cut
    recorder.close()


def test_periodic_flush_without_new_messages(tmp_path: Path) -> None:
    """A record after flush_interval flushes; the flusher thread flushes a silent stream."""
    wall = FakeWall()
    recorder = new_recorder(tmp_path, wall, flush_interval_s=1.0)
    recorder.record_log("info", "a", stamp_s=0.0)
    path = recorder.files[0]
    assert salvage_count(path.read_bytes()) == 0  # still in the open chunk
    wall.advance(1.0)
    recorder.record_log("info", "b", stamp_s=1.0)  # due: closes the chunk
    assert salvage_count(path.read_bytes()) == 2
    recorder.close()


CHILD = textwrap.dedent(
    """
    import sys, time
    from pathlib import Path
    from fare_patrol.daemon.protocol import RobotPose
    from fare_patrol.daemon.recording.recorder import Recorder
    recorder = Recorder(Path(sys.argv[1]), "r1", flush_interval_s=0.2)
    for i in range(int(sys.argv[2])):
        recorder.record_pose(RobotPose(stamp_s=i * 0.05, x_m=1.0, y_m=2.0, yaw_rad=0.0))
    print(recorder.files[0], flush=True)
    sys.stdin.read()  # wait to be killed
    """
)


def test_sigkilled_writer_leaves_every_flushed_record(tmp_path: Path) -> None:
    child = subprocess.Popen(
        [sys.executable, "-c", CHILD, str(tmp_path), "300"],
        stdin=subprocess.PIPE,
        stdout=subprocess.PIPE,
        cwd=ROOT,
        text=True,
    )
    try:
        assert child.stdout is not None
        path = Path(child.stdout.readline().strip())
        # the flusher thread must get all 600 messages to disk within flush_interval
        deadline = time.monotonic() + 10.0
        while salvage_count(path.read_bytes()) < 600:
            assert time.monotonic() < deadline, "flusher did not flush"
            threading.Event().wait(0.05)
    finally:
        child.send_signal(signal.SIGKILL)
        child.wait(timeout=10)
        if child.stdin:
            child.stdin.close()
        if child.stdout:
            child.stdout.close()
    assert salvage_count(path.read_bytes()) == 600


class FullDisk:
    """A file whose writes fail with ENOSPC once ``budget`` bytes are used."""

    def __init__(self, path: Path, budget: list[int]) -> None:
        self._file = open(path, "xb")  # noqa: SIM115
        self._budget = budget

    def write(self, data: bytes) -> int:
        if len(data) > self._budget[0]:
            part = bytes(data[: self._budget[0]])
            self._file.write(part)
            self._budget[0] = 0
            self._file.flush()
            raise OSError(errno.ENOSPC, "No space left on device")
        self._budget[0] -= len(data)
        return self._file.write(data)

    def tell(self) -> int:
        return self._file.tell()

    def flush(self) -> None:
        self._file.flush()

    def close(self) -> None:
        self._file.close()


def test_disk_full_degrades_once_keeps_written_data_and_recovers(tmp_path: Path) -> None:
    wall = FakeWall()
    budget = [40_000]
    degraded: list[str] = []
    recovered: list[Path] = []
    grid = make_grid()
    recorder = new_recorder(
        tmp_path,
        wall,
        chunk_size=2048,
        retry_interval_s=30.0,
        on_degraded=degraded.append,
        on_recovered=recovered.append,
        opener=lambda path: FullDisk(path, budget),
    )
    recorder.record_map(grid, stamp_s=0.0)
    flushed = 0
    for i in range(3000):
        wall.advance(0.01)
        recorder.record_pose(pose(i))  # must never raise
        if recorder.degraded:
            break
        if i % 50 == 0:
            recorder.flush()
            flushed = recorder.messages_written
    assert recorder.degraded and len(degraded) == 1
    assert "No space left on device" in degraded[0]
    for i in range(100):
        recorder.record_pose(pose(i))
    assert len(degraded) == 1 and recorder.dropped >= 100
    first = recorder.files[0]
    assert salvage_count(first.read_bytes()) >= flushed > 0
    # space comes back; nothing happens before the retry interval, then a new file opens
    budget[0] = 10**9
    wall.advance(10.0)
    recorder.record_log("info", "still degraded", stamp_s=0.0)
    assert recorder.degraded and len(recorder.files) == 1
    wall.advance(25.0)
    recorder.record_log("info", "back", stamp_s=0.0)
    assert not recorder.degraded and recovered == [recorder.files[-1]]
    recorder.close()
    topics = [topic for topic, *_ in read_all(recorder.files[-1])]
    assert topics == ["/map", "/map/info", "/log"]


def test_disk_full_on_a_real_tmpfs(tmp_path: Path) -> None:
    mount = tmp_path / "tiny"
    mount.mkdir()
    result = subprocess.run(
        ["mount", "-t", "tmpfs", "-o", "size=64k", "tmpfs", str(mount)],
        capture_output=True,
        check=False,
    )
    if result.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here: {result.stderr.decode().strip()}")
    try:
        degraded: list[str] = []
        wall = FakeWall()
        recorder = Recorder(
            mount, "r1", wall_ns=wall, autoflush=False, chunk_size=1024, on_degraded=degraded.append
        )
        for i in range(20_000):
            wall.advance(0.05)
            recorder.record_pose(pose(i))
            if recorder.degraded:
                break
        assert recorder.degraded and len(degraded) == 1
        recorder.close()
        assert salvage_count(recorder.files[0].read_bytes()) > 100
    finally:
        subprocess.run(["umount", str(mount)], check=False)


def test_threads_record_concurrently(tmp_path: Path) -> None:
    recorder = Recorder(tmp_path, "r1", version="1", flush_interval_s=0.05)

    def work() -> None:
        for i in range(300):
            recorder.record_pose(pose(i))

    threads = [threading.Thread(target=work) for _ in range(4)]
    for thread in threads:
        thread.start()
    for thread in threads:
        thread.join(timeout=30)
    recorder.close()
    assert len(read_all(recorder.files[0])) == 4 * 300 * 2


def test_close_is_idempotent_and_later_records_are_dropped(tmp_path: Path) -> None:
    recorder = new_recorder(tmp_path, FakeWall())
    recorder.close()
    recorder.close()
    recorder.record_log("info", "late", stamp_s=0.0)
    assert recorder.dropped == 1
    assert read_all(recorder.files[0]) == []


def test_recorder_and_null_recorder_are_record_sinks_with_the_same_signatures(
    tmp_path: Path,
) -> None:
    members = [name for name in dir(RecordSink) if not name.startswith("_")]
    members += list(RecordSink.__annotations__)
    recorder = new_recorder(tmp_path, FakeWall())
    for name in members:
        for sink in (recorder, NullRecorder()):
            assert hasattr(sink, name), (sink, name)
        ours = getattr(RecordSink, name, None)
        if callable(ours):
            expected = inspect.signature(ours)
            assert inspect.signature(getattr(Recorder, name)) == expected, name
            assert inspect.signature(getattr(NullRecorder, name)) == expected, name
    recorder.close()
    null = NullRecorder()
    null.record_pose(pose(0))
    null.close()
    assert null.files == [] and not null.degraded


@pytest.mark.parametrize("level, expected", [("debug", 1), ("INFO", 2), ("error", 4), ("x", 0)])
def test_log_levels(level: str, expected: int) -> None:
    assert foxglove.log_message(level, "m", "n", 0).level == expected


def test_an_unusable_directory_starts_degraded_without_raising(tmp_path: Path) -> None:
    blocker = tmp_path / "not-a-dir"
    blocker.write_text("x")
    degraded: list[str] = []
    recorder = Recorder(blocker / "mcap", "r1", autoflush=False, on_degraded=degraded.append)
    recorder.record_log("info", "dropped", stamp_s=0.0)
    recorder.close()
    assert recorder.degraded and len(degraded) == 1 and recorder.files == []
    assert str(blocker / "mcap") in degraded[0]


def test_publish_time_from_the_message_stamp(tmp_path: Path) -> None:
    wall = FakeWall()
    recorder = new_recorder(tmp_path, wall)
    keys = Keys("r1")
    recorder.record(keys.clock, Clock(sim_time_s=5.0, time_scale=20.0))
    recorder.record(keys.cancel, Cancel(goal_id="g"))  # no stamp: publish time = log time
    recorder.close()
    times = [(topic, log, pub) for topic, _s, _m, log, pub in read_all(recorder.files[0])]
    assert times == [(keys.clock, T0_NS, 5 * 10**9), (keys.cancel, T0_NS, T0_NS)]


def test_the_flusher_thread_rotates_a_quiet_file_on_time(tmp_path: Path) -> None:
    wall = FakeWall()
    recorder = Recorder(
        tmp_path, "r1", wall_ns=wall, rotate_s=60.0, flush_interval_s=0.2, version="1"
    )
    try:
        recorder.record_log("info", "only message", stamp_s=0.0)
        wall.advance(61.0)  # no more messages: the background thread must rotate
        deadline = time.monotonic() + 10.0
        while len(recorder.files) < 2:
            assert time.monotonic() < deadline, "no rotation by the flusher thread"
            threading.Event().wait(0.02)
    finally:
        recorder.close()
    assert [m["message"] for _t, _s, m, *_ in read_all(recorder.files[0])] == ["only message"]
    assert read_all(recorder.files[1]) == []


def test_a_restart_in_the_same_second_does_not_clash(tmp_path: Path) -> None:
    wall = FakeWall()
    first = new_recorder(tmp_path, wall)
    first.close()
    second = new_recorder(tmp_path, wall)  # same directory, same second
    second.record_log("info", "after restart", stamp_s=0.0)
    second.close()
    assert not second.degraded
    assert [p.name for p in (*first.files, *second.files)] == [
        "r1-20231114T221320-0.mcap",
        "r1-20231114T221320-1.mcap",
    ]


def test_fov_wedge_spans_the_sensor_sector() -> None:
    arc = foxglove.fov_wedge_points(1.0, 2.0, math.pi / 2, math.radians(90.0), 5.0, 0.1)
    (x0, y0), (x1, y1) = arc[0], arc[-1]
    assert math.hypot(x0 - 1.0, y0 - 2.0) == pytest.approx(5.0)
    assert math.degrees(math.atan2(y0 - 2.0, x0 - 1.0)) == pytest.approx(45.0)
    assert math.degrees(math.atan2(y1 - 2.0, x1 - 1.0)) == pytest.approx(135.0)
    scene = foxglove.plan_scene([(1.0, 2.0, math.pi / 2)], np.zeros((1, 2)), math.pi / 2, 5.0, 0)
    fan = foxglove.to_json_dict(scene)["entities"][0]["triangles"][0]["points"]
    assert len(fan) == 3 * 12 and fan[0] == {"x": 1.0, "y": 2.0, "z": 0.01}  # 7.5 deg steps


def test_a_stamp_beyond_the_mcap_time_range_is_logged_at_its_log_time_and_the_file_stays_whole(
    tmp_path: Path,
) -> None:
    """Issue 12's first probe: a pose stamped 1e11 s overflowed the MCAP record's uint64
    nanoseconds half-way through a write; the half-written record overran its chunk and the
    file was lost from there. The wire refuses such stamps now; behind that, a stamp the
    record cannot hold (a pose built without validation, as a bug elsewhere might) is written
    with the log time as its publish time, and the file reads back whole."""
    wall = FakeWall()
    recorder = new_recorder(tmp_path, wall)
    recorder.record_pose(RobotPose(stamp_s=1.0, x_m=1.0, y_m=1.0, yaw_rad=0.0))
    wild = RobotPose.model_construct(
        version=1, stamp_s=1e11, x_m=1.5, y_m=1.0, yaw_rad=0.0, v_mps=0.0, w_radps=0.0
    )
    recorder.record_pose(wild)
    recorder.record_pose(RobotPose(stamp_s=2.0, x_m=2.0, y_m=1.0, yaw_rad=0.0))
    recorder.close()
    poses = [
        (log, pub)
        for topic, _s, _m, log, pub in read_all(recorder.files[0])
        if topic == "/robot/pose"
    ]
    assert [pub for _log, pub in poses] == [10**9, poses[1][0], 2 * 10**9]
    with open(recorder.files[0], "rb") as stream:  # whole without its summary, too
        assert sum(1 for _ in NonSeekingReader(stream).iter_messages()) >= len(poses)


def test_records_are_checked_whole_before_a_byte_is_written() -> None:
    """``record_fits`` guards every field of a Message record (the writer drops and counts a
    record that fails it instead of writing part of one)."""
    assert record_fits(1, 0, 0, MAX_TIME_NS)
    assert not record_fits(1, 0, 0, MAX_TIME_NS + 1)
    assert not record_fits(1, 0, -1, 0)
    assert not record_fits(2**16, 0, 0, 0)
    assert not record_fits(1, 2**32, 0, 0)
