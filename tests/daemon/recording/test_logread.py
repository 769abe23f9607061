"""daemon.logread: ordered reading of rotated files, salvage of cut files, format errors."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from mcap.writer import CompressionType, Writer

from fare_patrol.daemon.recording.logread import LogFormatError, read_all, read_logs
from fare_patrol.daemon.recording.topics import expected_schema

POSE_SCHEMA = json.dumps({"type": "object"}).encode()


def write_log(
    path: Path,
    *,
    count: int = 200,
    start_s: float = 0.0,
    period_s: float = 0.05,
    chunk_size: int = 4096,
    compression: CompressionType = CompressionType.ZSTD,
    schema_name: str = "fare.RobotPose",
    topic: str = "fare/r1/bridge/pose",
    profile: str = "",
    finish: bool = True,
) -> Path:
    """A small fare-patrol-like MCAP of RobotPose JSON messages at ``period_s`` sim time."""
    with path.open("wb") as handle:
        writer = Writer(handle, chunk_size=chunk_size, compression=compression)
        writer.start(profile=profile, library="test")
        schema_id = writer.register_schema(
            name=schema_name, encoding="jsonschema", data=POSE_SCHEMA
        )
        channel_id = writer.register_channel(
            topic=topic, message_encoding="json", schema_id=schema_id
        )
        for index in range(count):
            stamp_s = start_s + index * period_s
            body = {"version": 1, "stamp_s": stamp_s, "x_m": index * 0.01, "y_m": 0.0, "yaw_rad": 0}
            writer.add_message(
                channel_id=channel_id,
                log_time=1_000_000_000_000 + int(stamp_s * 1e9),
                publish_time=int(stamp_s * 1e9),
                data=json.dumps(body).encode(),
                sequence=index,
            )
        if finish:
            writer.finish()
    return path


def test_complete_file_reads_every_record_in_order(tmp_path: Path) -> None:
    path = write_log(tmp_path / "a.mcap", count=300)
    records, result = read_all([path])
    assert len(records) == 300
    assert [r.json()["stamp_s"] for r in records[:3]] == [0.0, 0.05, 0.1]
    assert records[0].schema_name == "fare.RobotPose"
    assert result.files[0].complete and not result.salvaged
    assert result.lost_bytes == 0 and result.errors == []


@pytest.mark.parametrize("compression", [CompressionType.NONE, CompressionType.LZ4])
def test_other_compressions(tmp_path: Path, compression: CompressionType) -> None:
    path = write_log(tmp_path / "a.mcap", count=120, compression=compression)
    records, _ = read_all([path])
    assert len(records) == 120


def test_rotated_files_are_ordered_by_start_time_not_by_argument(tmp_path: Path) -> None:
    late = write_log(tmp_path / "r1-a.mcap", count=50, start_s=100.0)
    early = write_log(tmp_path / "r1-b.mcap", count=50, start_s=0.0)
    records, result = read_all([late, early])
    stamps = [r.json()["stamp_s"] for r in records]
    assert stamps == sorted(stamps) and len(stamps) == 100
    assert [f.path.name for f in result.files] == ["r1-b.mcap", "r1-a.mcap"]


def test_topic_filter_skips_other_messages(tmp_path: Path) -> None:
    path = write_log(tmp_path / "a.mcap", count=40)
    records, result = read_all([path], topics={"/nothing"})
    assert records == [] and result.files[0].messages == 40


def test_truncated_file_salvages_complete_chunks_and_reports_loss(tmp_path: Path) -> None:
    full = write_log(tmp_path / "full.mcap", count=2000, chunk_size=2048)
    data = full.read_bytes()
    total = len(read_all([full])[0])
    seen = []
    for fraction in (0.2, 0.5, 0.77, 0.9):
        cut = tmp_path / f"cut-{fraction}.mcap"
        cut.write_bytes(data[: int(len(data) * fraction)])
        records, result = read_all([cut])
        info = result.files[0]
        assert result.salvaged and not info.complete
        assert 0 < len(records) < total
        # records are exactly a prefix of the full log
        assert [r.json()["stamp_s"] for r in records] == [i * 0.05 for i in range(len(records))]
        assert info.lost_bytes == cut.stat().st_size - info.good_bytes > 0
        # the lost bytes are the cut chunk: ~40 messages of 0.05 s; log time = sim time + const
        # here, so the estimate from bytes agrees with the span in the cut chunk's header
        assert info.lost_wall_span_s is not None and 0.0 < info.lost_wall_span_s < 3.0
        assert 0.0 < info.lost_span_s < 3.0
        assert abs(info.lost_span_s - info.lost_wall_span_s) < 1.0
        assert "salvaged" in result.errors[0]
        seen.append(len(records))
    assert seen == sorted(seen)
    # a cut inside the summary section (after DataEnd) loses no message at all
    cut = tmp_path / "cut-summary.mcap"
    cut.write_bytes(data[:-40])
    records, result = read_all([cut])
    assert len(records) == total and result.salvaged and result.lost_span_s == 0.0


def test_unfinished_file_without_footer_is_salvaged(tmp_path: Path) -> None:
    path = tmp_path / "open.mcap"
    with path.open("wb") as handle:
        writer = Writer(handle, chunk_size=1024)
        writer.start(profile="", library="test")
        sid = writer.register_schema(name="fare.RobotPose", encoding="jsonschema", data=b"{}")
        cid = writer.register_channel(
            topic="fare/r1/bridge/pose", message_encoding="json", schema_id=sid
        )
        for index in range(100):
            writer.add_message(channel_id=cid, log_time=index, publish_time=index, data=b"{}")
        writer.flush()  # a crash right after a periodic flush
    records, result = read_all([path])
    assert len(records) == 100
    assert result.salvaged and result.lost_bytes == 0
    assert "no footer" in result.files[0].problem


def test_empty_file_reads_as_nothing_lost_unknown(tmp_path: Path) -> None:
    empty = tmp_path / "empty.mcap"
    empty.write_bytes(b"")
    good = write_log(tmp_path / "good.mcap", count=10)
    records, result = read_all([empty, good])
    assert len(records) == 10
    assert any("empty file" in error for error in result.errors)


def test_not_mcap_is_a_one_line_error(tmp_path: Path) -> None:
    path = tmp_path / "notes.mcap"
    path.write_text("hello, this is text\n")
    with pytest.raises(LogFormatError, match=r"notes\.mcap: not an MCAP file") as info:
        read_logs([path])
    assert "\n" not in str(info.value)


def test_missing_file(tmp_path: Path) -> None:
    with pytest.raises(LogFormatError, match="no such file"):
        read_logs([tmp_path / "nope.mcap"])


def test_ros_bag_is_refused(tmp_path: Path) -> None:
    path = write_log(
        tmp_path / "bag.mcap", profile="ros2", schema_name="std_msgs/msg/String", topic="/chatter"
    )
    with pytest.raises(LogFormatError, match=r"bag\.mcap: a ros2 bag"):
        read_logs([path])


def test_foreign_schema_is_refused(tmp_path: Path) -> None:
    path = write_log(tmp_path / "x.mcap", schema_name="geometry_msgs/PoseStamped", topic="/pose")
    with pytest.raises(LogFormatError, match="foreign schema 'geometry_msgs/PoseStamped'"):
        read_logs([path])


def test_our_topic_with_unknown_schema_name_is_refused(tmp_path: Path) -> None:
    path = write_log(tmp_path / "x.mcap", schema_name="fare.Pose2")
    with pytest.raises(LogFormatError, match=r"schema 'fare\.Pose2', expected 'fare\.RobotPose'"):
        read_logs([path])


def test_missing_schema_is_refused(tmp_path: Path) -> None:
    path = tmp_path / "noschema.mcap"
    with path.open("wb") as handle:
        writer = Writer(handle)
        writer.start()
        cid = writer.register_channel(topic="/robot/pose", message_encoding="json", schema_id=0)
        writer.add_message(channel_id=cid, log_time=1, publish_time=1, data=b"{}")
        writer.finish()
    with pytest.raises(LogFormatError, match="channel '/robot/pose' has no schema"):
        read_logs([path])


def test_expected_schema_table() -> None:
    assert expected_schema("fare/r7/bridge/pose") == "fare.RobotPose"
    assert expected_schema("fare/r7/patrol/event") == "fare.PatrolEvent"
    assert expected_schema("/map") == "foxglove.Grid"
    assert expected_schema("/something/else") is None


def _recorder_log(directory: Path, wall_ns: int, sim_start_s: float, count: int) -> Path:
    """A daemon run's file as the recorder writes it: protobuf Foxglove channels, JSON wire
    poses, log time on a sim time line starting at ``sim_start_s``, CRCs on."""
    from fare_patrol.daemon.protocol import Keys, RobotPose
    from fare_patrol.daemon.recording.recorder import Recorder

    sim = [int(sim_start_s * 1e9)]
    recorder = Recorder(
        directory,
        "r1",
        wall_ns=lambda: wall_ns,
        log_ns=lambda: sim[0],
        time_base="bridge",
        autoflush=False,
        version="1",
        chunk_size=2048,
    )
    for index in range(count):
        sim[0] += 50_000_000
        pose = RobotPose(stamp_s=sim[0] / 1e9, x_m=0.01 * index, y_m=1.0, yaw_rad=0.5)
        recorder.record(Keys("r1").pose, pose)
        recorder.record_pose(pose)
    recorder.record_log("warning", "done", stamp_s=sim[0] / 1e9)
    recorder.close()
    (path,) = recorder.files
    return path


def test_recorder_files_decode_protobuf_and_order_by_the_wall_time_they_were_opened(
    tmp_path: Path,
) -> None:
    # the second daemon run's simulator started again at 0: its log times are smaller, but
    # it was opened later (wall time), so it comes second
    first = _recorder_log(tmp_path / "a", 1_700_000_000 * 10**9, 500.0, 40)
    second = _recorder_log(tmp_path / "b", 1_700_000_100 * 10**9, 0.0, 40)
    records, result = read_all([second, first])
    assert [f.path for f in result.files] == [first, second]
    assert all(f.complete for f in result.files)
    poses = [r for r in records if r.topic == "/robot/pose"]
    assert {r.encoding for r in poses} == {"protobuf"}
    assert poses[0].json()["pose"]["position"] == {"x": 0.0, "y": 1.0, "z": 0.0}
    assert poses[0].json()["timestamp"] == {"sec": 500, "nsec": 50_000_000}
    logs = [r.json() for r in records if r.topic == "/log"]
    assert [(entry["level"], entry["message"]) for entry in logs] == [(3, "done")] * 2
    wire = [r.json()["stamp_s"] for r in records if r.topic == "fare/r1/bridge/pose"]
    assert wire[0] == pytest.approx(500.05) and wire[40] == pytest.approx(0.05)


def test_a_cut_recorder_file_is_salvaged_up_to_its_last_complete_chunk(tmp_path: Path) -> None:
    path = _recorder_log(tmp_path, 1_700_000_000 * 10**9, 0.0, 300)
    data = path.read_bytes()
    total = len(read_all([path])[0])
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: len(data) // 2])
    records, result = read_all([cut])
    assert result.salvaged and 0 < len(records) < total
    assert [r.json()["pose"]["position"]["x"] for r in records if r.topic == "/robot/pose"] == [
        pytest.approx(0.01 * i) for i in range(sum(r.topic == "/robot/pose" for r in records))
    ]
