"""The report on MCAP files written by a real daemon + simulator run over Zenoh.

The run (``DemoRig``, 40x sim speed, a walled room): one waypoint is blocked in the simulator
(a deliberately failing goal: tried, retried, skipped every loop) and the robot stalls for
``STALL_S`` when the third goal arrives. The test knows from the daemon's own events how
many loops ran, how often each waypoint was reached and where the stall was, and checks the
report against that; then it cuts copies of the file at several byte offsets.
"""

from __future__ import annotations

import json
import struct
from collections import Counter
from pathlib import Path

import pytest

from fare_patrol.daemon.cli import main as cli_main
from fare_patrol.daemon.report.analyse import build_report
from fare_patrol.daemon.report.markdown import markdown
from fare_patrol.sim.faults import BlockedRegion, SimFaults, Stall
from tests.helpers.rig import make_rig

pytestmark = pytest.mark.integration

STALL_S = 20.0
STALL_GOAL = 3


@pytest.fixture(scope="module")
def patrol_run(tmp_path_factory: pytest.TempPathFactory) -> dict[str, object]:
    tmp_path = tmp_path_factory.mktemp("run")
    rig = make_rig(tmp_path, overrides={"failure": {"retries": 1}})
    rig.start(bridge=False)
    try:
        active = rig.service.active
        assert active is not None
        count = len(active.plan.waypoints)
        assert count >= 4
        blocked = count - 1  # far from the start, and not one of the first goals
        target = active.plan.waypoints[blocked]
        region = BlockedRegion(x_m=target.x_m, y_m=target.y_m, radius_m=0.12, name="closed door")
        rig.start_bridge(
            SimFaults(blocked=[region], stalls=[Stall(duration_s=STALL_S, on_goal=STALL_GOAL)])
        )
        assert rig.wait(lambda: len(rig.observed.kinds("loop_completed")) >= 2, 120.0)
    finally:
        rig.close()
    files = list(rig.service.recorder.files)
    events = list(rig.observed.events)
    return {
        "files": files,
        "events": events,
        "blocked": blocked,
        "plan_id": active.plan_id,
        "count": count,
    }


def test_report_numbers_match_what_the_run_did(
    patrol_run: dict[str, object], tmp_path: Path
) -> None:
    files = patrol_run["files"]
    events = patrol_run["events"]
    blocked = patrol_run["blocked"]
    assert isinstance(files, list) and isinstance(events, list)
    report, data, _ = build_report(files)
    assert not report.salvaged and report.robot_ids == ["demo"]
    # loops: the same number, with the daemon's own measured times
    loops = [e for e in events if e.kind == "loop_completed"]
    assert len(report.loops) == len(loops) >= 2
    assert [loop.measured_s for loop in report.loops] == pytest.approx(
        [float(e.data["loop_time_s"]) for e in loops]
    )
    assert all(loop.coverage is not None and loop.coverage > 0.3 for loop in report.loops)
    # visits per waypoint = goal_reached events per waypoint
    reached = Counter(int(e.data["seq"]) for e in events if e.kind == "goal_reached")
    by_index = {w.index: w for w in report.waypoints if w.plan_id == patrol_run["plan_id"]}
    assert len(by_index) == patrol_run["count"]
    assert {i: w.visits for i, w in by_index.items()} == {i: reached.get(i, 0) for i in by_index}
    # the blocked waypoint: failed with the simulator's reason, skipped, never visited, so it
    # is unseen for the whole run
    failed = [p for p in report.problems if p.kind == "goal_failed"]
    assert failed and all(p.waypoint == blocked for p in failed)
    assert all("closed door" in p.reason for p in failed)
    assert any(p.kind == "goal_skipped" and p.waypoint == blocked for p in report.problems)
    assert by_index[blocked].visits == 0
    assert any(a.kind == "goal_skipped" and a.waypoint == blocked for a in report.alerts)
    # the stall: the simulator freezes the robot for STALL_S when the third goal arrives; the
    # daemon may time that goal out (or pause on a slow machine), so the stall seen with a goal
    # outstanding is at most STALL_S, and it is reported at the waypoint of the goal that was
    # outstanding then (from the daemon's own events)
    sent = [e for e in events if e.kind == "goal_sent"]
    third_sent_s = sent[STALL_GOAL - 1].stamp_s
    assert report.stalls, "the injected stall was not found"
    stall = max(report.stalls, key=lambda s: s.duration_s)
    assert 3.0 <= stall.duration_s <= STALL_S + 1.0
    assert third_sent_s - 1.0 <= stall.start_s <= third_sent_s + STALL_S
    outstanding = [e for e in sent if e.stamp_s <= stall.start_s + 1e-6][-1]
    stalled = int(outstanding.data["seq"])
    assert stall.waypoint == stalled
    # ... and the stall shows as the longest arrival, and in that waypoint's idleness
    arrivals = {i: w.worst_arrival_s for i, w in by_index.items() if w.worst_arrival_s is not None}
    assert max(arrivals, key=lambda i: arrivals[i]) == stalled
    assert arrivals[stalled] >= stall.duration_s
    visited = {i: w for i, w in by_index.items() if w.visits}
    planned = report.plans[0]["revisit_time_s"]
    assert visited[stalled].worst_idleness_s >= stall.duration_s
    assert data.pose_topic == "bridge/pose" and planned > 0
    # the command writes everything
    out = tmp_path / "out"
    assert cli_main(["report", *map(str, files), "--out", str(out), "--json"]) == 0
    body = json.loads((out / "report.json").read_text())
    assert len(body["loops"]) == len(loops)
    assert (out / "timeline.png").stat().st_size > 10_000


def test_truncated_copies_still_report_and_say_how_much_was_lost(
    patrol_run: dict[str, object], tmp_path: Path
) -> None:
    files = patrol_run["files"]
    assert isinstance(files, list)
    whole = Path(files[-1]).read_bytes()
    full, _, _ = build_report(files)
    # cut inside the data section: a cut in the summary (index) section keeps every message
    data_end = _summary_start(whole) or len(whole)
    previous = -1
    for fraction in (0.3, 0.6, 0.9):
        cut = tmp_path / f"cut-{fraction}.mcap"
        size = int(data_end * fraction)
        cut.write_bytes(whole[:size])
        report, _, _ = build_report([*files[:-1], cut])
        assert report.salvaged and 0 < report.lost_bytes < size
        assert report.messages < full.messages and report.messages > previous
        assert len(report.loops) <= len(full.loops)
        assert report.lost_span_s >= 0.0
        text = markdown(report)
        assert "Salvaged log" in text and "lost" in text
        previous = report.messages


def _summary_start(mcap: bytes) -> int:
    """The footer's ``summary_start`` offset (0: no summary section); MCAP spec: a file ends
    with the footer record (opcode 0x02, u64 length, u64 summary_start, u64
    summary_offset_start, u32 crc) and the 8-byte magic."""
    footer = mcap[-8 - 29 :]
    assert footer[0] == 0x02, "not an MCAP footer"
    return int(struct.unpack_from("<Q", footer, 9)[0])
