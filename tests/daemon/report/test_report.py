"""daemon.report on a scripted patrol recorded with the real Recorder (exact, known numbers).

The script: a 10 m x 8 m room, 4 waypoints on a rectangle, the robot drives at 0.5 m/s
(legs 12, 8, 12, 8 s: a 40 s loop), poses at 20 Hz. Loop 1 has a 3 s pose gap; in loop 2 the
goal to waypoint 2 fails once (then is retried and reached); in loop 3 the robot stalls for
30 s on the closing leg to waypoint 0, so waypoint 0 goes unseen 70 s (the worst); the others
were last seen before the stall and wait (open, until the end) 58, 50 and 38 s (40 s closed
for waypoint 3). An overdue alert is raised and cleared during the stall.
"""

from __future__ import annotations

import json
import math
import subprocess
import sys
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pytest

from fare_patrol.daemon.cli import main as cli_main
from fare_patrol.daemon.plans import plan_message
from fare_patrol.daemon.protocol import Alert, Goal, GoalStatus, Keys, PatrolEvent, RobotPose
from fare_patrol.daemon.recording.logread import read_logs
from fare_patrol.daemon.recording.recorder import Recorder
from fare_patrol.daemon.report.analyse import build_report
from fare_patrol.daemon.report.extract import extract
from fare_patrol.daemon.report.markdown import markdown
from fare_patrol.planner.grid import FREE, OCCUPIED, OccupancyGrid, Pose
from fare_patrol.planner.types import PatrolPlan, PlanMetrics, PlanOptions, SensorModel, Waypoint

SPEED_MPS = 0.5
RATE_HZ = 20.0
WAYPOINTS = (
    (2.0, 2.0, 0.0),
    (8.0, 2.0, math.pi / 2),
    (8.0, 6.0, math.pi),
    (2.0, 6.0, -math.pi / 2),
)
LEG_TIMES_S = (12.0, 8.0, 12.0, 8.0)
LOOP_S = 40.0
STALL_S = 30.0
GAP_S = 3.0


def room_grid() -> OccupancyGrid:
    occupancy = np.full((80, 100), FREE, dtype=np.int8)
    occupancy[0, :] = occupancy[-1, :] = OCCUPIED
    occupancy[:, 0] = occupancy[:, -1] = OCCUPIED
    occupancy[35:45, 45:55] = OCCUPIED  # a pillar in the middle
    return OccupancyGrid(occupancy, 0.1, Pose(0.0, 0.0, 0.0), source="room", sha256="abc")


def room_plan(grid: OccupancyGrid) -> PatrolPlan:
    points = [w[:2] for w in WAYPOINTS]
    path = np.array([*points, points[0]], dtype=np.float64)
    metrics = PlanMetrics(
        waypoint_count=4,
        length_m=20.0,
        rotation_rad=2 * math.pi,
        revisit_time_s=LOOP_S,
        coverage=0.9,
        seen_cells=7000,
        floor_cells=7500,
        compute_time_s=0.1,
        leg_lengths_m=(6.0, 4.0, 6.0, 4.0),
        leg_times_s=LEG_TIMES_S,
    )
    options = PlanOptions(sensor=SensorModel.from_degrees(90.0, 4.0))
    return PatrolPlan(
        grid=grid,
        options=options,
        start=Pose(*WAYPOINTS[0]),
        waypoints=tuple(Waypoint(*w) for w in WAYPOINTS),
        path_m=path,
        waypoint_path_index=(0, 1, 2, 3),
        seen=np.zeros(grid.shape, dtype=bool),
        metrics=metrics,
    )


@dataclass
class Script:
    """Drives a recorder like the daemon would: poses, goals, statuses, events, alerts."""

    recorder: Recorder
    keys: Keys
    now_s: float = 0.0
    goal_counter: int = 0
    pose: tuple[float, float, float] = WAYPOINTS[0]
    gap_until_s: float = -1.0
    clock: list[float] = field(default_factory=lambda: [0.0])

    def event(self, kind: str, **data: object) -> None:
        message = PatrolEvent(robot_id="r1", stamp_s=self.now_s, kind=kind, data=data)
        self.recorder.record(self.keys.patrol_event, message)

    def tick(self, duration_s: float, target: tuple[float, float, float] | None) -> None:
        steps = round(duration_s * RATE_HZ)
        start = self.pose
        for step in range(1, steps + 1):
            self.now_s += 1.0 / RATE_HZ
            self.clock[0] = self.now_s
            if target is not None:
                f = step / steps
                self.pose = (
                    start[0] + f * (target[0] - start[0]),
                    start[1] + f * (target[1] - start[1]),
                    math.atan2(target[1] - start[1], target[0] - start[0]),
                )
            if self.now_s < self.gap_until_s:
                continue
            pose = RobotPose(
                stamp_s=self.now_s, x_m=self.pose[0], y_m=self.pose[1], yaw_rad=self.pose[2]
            )
            self.recorder.record(self.keys.pose, pose)
            self.recorder.record_pose(pose)

    def goal(self, seq: int, attempt: int = 0) -> str:
        self.goal_counter += 1
        goal_id = f"s-{self.goal_counter}"
        x_m, y_m, yaw = WAYPOINTS[seq]
        goal = Goal(
            goal_id=goal_id,
            seq=seq,
            plan_id="p1",
            x_m=x_m,
            y_m=y_m,
            yaw_rad=yaw,
            stamp_s=self.now_s,
        )
        self.recorder.record(self.keys.goal, goal)
        self.event("goal_sent", goal_id=goal_id, seq=seq, plan_id="p1", attempt=attempt)
        return goal_id

    def reach(self, goal_id: str, seq: int, attempt: int = 0) -> None:
        self.pose = WAYPOINTS[seq]
        status = GoalStatus(goal_id=goal_id, state="reached", stamp_s=self.now_s)
        self.recorder.record(self.keys.status, status)
        self.event("goal_reached", goal_id=goal_id, seq=seq, attempt=attempt, reason="")

    def alert(self, active: bool) -> None:
        message = Alert(
            robot_id="r1",
            alert_id="waypoint_overdue/0",
            kind="waypoint_overdue",
            active=active,
            stamp_s=self.now_s,
            message="waypoint 0 overdue",
            waypoint_index=0,
        )
        self.recorder.record(self.keys.patrol_alert, message)


def record_scripted_patrol(directory: Path, *, rotate_s: float = 3600.0) -> list[Path]:
    """Record the scripted patrol of the module docstring; returns the files written."""
    clock = [0.0]
    recorder = Recorder(
        directory,
        "r1",
        wall_ns=lambda: int(1.7e18 + clock[0] * 1e9),
        autoflush=False,
        rotate_s=rotate_s,
        chunk_size=16 * 1024,
    )
    script = Script(recorder, Keys("r1"), clock=clock)
    grid = room_grid()
    recorder.record_map(grid, stamp_s=0.0)
    recorder.record_plan(plan_message(room_plan(grid), "p1", "r1", grid.sha256, 0.0))
    script.event("started", plan_id="p1")
    script.tick(0.5, None)
    first = script.goal(0)
    script.tick(0.5, None)
    script.reach(first, 0)
    for loop in (1, 2, 3):
        start_s = script.now_s
        for seq in (1, 2, 3, 0):
            if loop == 2 and seq == 2:
                failed = script.goal(seq)
                script.tick(0.5, None)
                status = GoalStatus(
                    goal_id=failed, state="failed", reason="blocked: test", stamp_s=script.now_s
                )
                recorder.record(script.keys.status, status)
                script.event(
                    "goal_failed", goal_id=failed, seq=seq, attempt=0, reason="blocked: test"
                )
                script.event("goal_retry", seq=seq)
                goal_id = script.goal(seq, attempt=1)
                attempt = 1
                leg_s = LEG_TIMES_S[seq - 1] - 0.5
            else:
                goal_id = script.goal(seq)
                attempt = 0
                leg_s = LEG_TIMES_S[(seq - 1) % 4]
            if loop == 1 and seq == 2:
                script.gap_until_s = script.now_s + GAP_S
            if loop == 3 and seq == 0:
                script.tick(4.0, (*WAYPOINTS[0][:2], 0.0))  # half-way, then stall
                script.pose = (2.0 + 0.0, 4.0, -math.pi / 2)
                script.tick(STALL_S / 2, None)
                script.alert(True)
                script.tick(STALL_S / 2, None)
                script.alert(False)
                script.tick(leg_s - 4.0, WAYPOINTS[0])
            else:
                script.tick(leg_s, WAYPOINTS[seq])
            script.reach(goal_id, seq, attempt)
        loop_time = script.now_s - start_s
        script.event(
            "loop_completed", loop=loop, loop_time_s=loop_time, planned_s=LOOP_S, plan_id="p1"
        )
    recorder.close()
    return list(recorder.files)


@pytest.fixture(scope="module")
def scripted(tmp_path_factory: pytest.TempPathFactory) -> list[Path]:
    return record_scripted_patrol(tmp_path_factory.mktemp("log"))


def test_loops_visits_failures_stall_and_gap(scripted: list[Path]) -> None:
    report, data, arrays = build_report(scripted)
    assert report.robot_ids == ["r1"]
    assert [loop.loop for loop in report.loops] == [1, 2, 3]
    measured = [loop.measured_s for loop in report.loops]
    assert measured == pytest.approx([LOOP_S, LOOP_S, LOOP_S + STALL_S], abs=0.06)
    assert all(loop.planned_s == LOOP_S for loop in report.loops)
    by_index = {w.index: w for w in report.waypoints}
    assert [by_index[i].visits for i in range(4)] == [4, 3, 3, 3]
    # the stall is on the leg to waypoint 0: it alone waits loop + stall
    assert by_index[0].worst_idleness_s == pytest.approx(LOOP_S + STALL_S, abs=0.06)
    assert max(report.waypoints, key=lambda w: w.worst_idleness_s).index == 0
    expected = {1: 58.0, 2: 50.0, 3: LOOP_S}
    for index, worst in expected.items():
        assert by_index[index].worst_idleness_s == pytest.approx(worst, abs=0.06)
    assert by_index[0].worst_arrival_s == pytest.approx(8.0 + STALL_S, abs=0.06)
    assert by_index[1].mean_revisit_s == pytest.approx(LOOP_S, abs=0.06)
    # the failed goal, with its reason
    assert [(p.kind, p.waypoint, p.reason) for p in report.problems] == [
        ("goal_failed", 2, "blocked: test")
    ]
    assert len(report.stalls) == 1
    stall = report.stalls[0]
    assert stall.waypoint == 0 and stall.duration_s == pytest.approx(STALL_S, abs=0.5)
    assert [(a.kind, a.waypoint) for a in report.alerts] == [("waypoint_overdue", 0)]
    assert report.alerts[0].cleared_s is not None
    assert len(report.pose_gaps) == 1
    assert report.pose_gaps[0].duration_s == pytest.approx(GAP_S + 0.05, abs=0.06)
    assert report.pose_period_s == pytest.approx(0.05, abs=1e-6)
    # coverage: every loop sees most of the room; the whole run sees at least as much
    assert report.coverage_total is not None and report.coverage_total > 0.5
    for loop in report.loops:
        assert loop.coverage is not None and 0.5 < loop.coverage <= report.coverage_total + 1e-9
    assert arrays.worst_cell_s is not None and arrays.floor is not None
    assert report.worst_cell_idleness_s >= LOOP_S
    assert not report.salvaged
    assert data.pose_topic == "bridge/pose"


def test_markdown_has_every_section(scripted: list[Path]) -> None:
    report, _, _ = build_report(scripted)
    text = markdown(report)
    for heading in (
        "Loops completed: **3**",
        "## Loops: measured vs planned revisit time",
        "## Waypoint idleness",
        "## Goals failed or skipped",
        "blocked: test",
        "## Alerts",
        "## Replans",
        "## Stalls",
        "## Gaps in the pose stream",
    ):
        assert heading in text


def test_report_command_writes_files_and_json(scripted: list[Path], tmp_path: Path) -> None:
    out = tmp_path / "out"
    code = cli_main(["report", *map(str, scripted), "--out", str(out), "--json"])
    assert code == 0
    for name in ("report.md", "trajectory.png", "idleness.png", "timeline.png", "report.json"):
        assert (out / name).stat().st_size > 0
    body = json.loads((out / "report.json").read_text())
    assert len(body["loops"]) == 3 and body["problems"][0]["waypoint"] == 2


def test_rotated_files_give_the_same_report(tmp_path: Path, scripted: list[Path]) -> None:
    files = record_scripted_patrol(tmp_path, rotate_s=25.0)
    assert len(files) > 3
    single, _, _ = build_report(scripted)
    rotated, _, _ = build_report(list(reversed(files)))
    assert [loop.measured_s for loop in rotated.loops] == [loop.measured_s for loop in single.loops]
    assert [w.worst_idleness_s for w in rotated.waypoints] == [
        w.worst_idleness_s for w in single.waypoints
    ]


def test_truncated_copy_still_reports_and_says_what_was_lost(
    scripted: list[Path], tmp_path: Path
) -> None:
    data = scripted[0].read_bytes()
    for fraction in (0.45, 0.8):
        cut = tmp_path / f"cut-{fraction}.mcap"
        cut.write_bytes(data[: int(len(data) * fraction)])
        report, _, _ = build_report([cut])
        assert report.salvaged and report.lost_bytes > 0
        assert 0 < len(report.loops) < 3
        text = markdown(report)
        assert "**Salvaged log:**" in text and "could not be read" in text


def test_cli_refuses_a_foreign_file_in_one_line(tmp_path: Path) -> None:
    bogus = tmp_path / "bogus.mcap"
    bogus.write_bytes(b"PK\x03\x04 definitely a zip")
    result = subprocess.run(
        [
            sys.executable,
            "-m",
            "fare_patrol.daemon.cli",
            "report",
            str(bogus),
            "--out",
            str(tmp_path / "o"),
        ],
        capture_output=True,
        text=True,
        timeout=60,
        check=False,
    )
    assert result.returncode == 2
    assert result.stderr.strip().count("\n") == 0
    assert "bogus.mcap: not an MCAP file" in result.stderr


def test_extract_without_events_falls_back_to_goal_statuses(tmp_path: Path) -> None:
    recorder = Recorder(tmp_path, "r2", autoflush=False)
    keys = Keys("r2")
    for index, stamp in enumerate((1.0, 2.0, 3.0)):
        recorder.record(
            keys.goal,
            Goal(goal_id=f"g{index}", seq=index % 2, plan_id="p", x_m=0, y_m=0, yaw_rad=0),
        )
        recorder.record(
            keys.status, GoalStatus(goal_id=f"g{index}", state="reached", stamp_s=stamp)
        )
    recorder.close()
    data = extract(read_logs(recorder.files))
    from fare_patrol.daemon.report.analyse import _visits

    assert [(t, seq) for t, seq, _ in _visits(data)] == [(1.0, 0), (2.0, 1), (3.0, 0)]
