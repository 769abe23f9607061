"""Full patrols through the fake Nav2 over real Zenoh (unix socket), both deployments.

The daemon speaks NavigateToPose itself (``bridge.kind: nav2``); the fake Nav2 drives the
kinematic simulator at 20x (50x on the bundled map) and follows ROS sim time on ``/clock``.
Each run patrols two loops, checks loop times against the plan, the revisit figures, and
reads the MCAP log back: the Nav2 traffic is recorded decoded on ``/nav2/...``.
"""

from __future__ import annotations

from collections import Counter
from pathlib import Path

import pytest

from fare_patrol.daemon.commands.rig import DemoRig
from fare_patrol.daemon.recording.logread import read_logs
from fare_patrol.daemon.report.extract import read_log
from tests.helpers.maps import write_room
from tests.helpers.rig import make_nav2_rig, make_rig

pytestmark = pytest.mark.integration


def reached_per_loop(rig: DemoRig) -> list[list[int]]:
    loops: list[list[int]] = []
    current: list[int] = []
    with rig.observed.lock:
        events = list(rig.observed.events)
    for event in events:
        if event.kind == "goal_reached":
            current.append(int(event.data["seq"]))
        elif event.kind == "loop_completed":
            loops.append(current)
            current = []
    return loops


def check_patrol(rig: DemoRig, loops: int, timeout_s: float) -> None:
    """``loops`` loops in plan order, each within 10 % of the planned loop time, every
    waypoint seen in time, no alert raised."""
    assert rig.wait(lambda: len(rig.observed.kinds("loop_completed")) >= loops, timeout_s), (
        f"only {len(rig.observed.kinds('loop_completed'))} loops; {rig.service.patrol}"
    )
    active = rig.service.active
    assert active is not None
    count, planned = len(active.plan.waypoints), active.plan.metrics.revisit_time_s
    for seqs in reached_per_loop(rig)[1:]:
        assert seqs == [(seqs[0] + i) % count for i in range(count)]
    for event in rig.observed.kinds("loop_completed"):
        assert abs(event.data["loop_time_s"] - planned) <= 0.10 * planned, (event.data, planned)
    assert rig.wait(lambda: rig.observed.revisit is not None, 10.0)
    report = rig.observed.revisit
    assert report is not None and report.worst_idleness_s <= report.deadline_s
    assert report.cells_seen_fraction > 0.8
    assert not [a for a in rig.observed.alerts if a.active], rig.observed.alerts


def check_log(rig: DemoRig) -> None:
    """The MCAP files hold the Nav2 traffic decoded, and the report reads its goals."""
    files = list(rig.service.recorder.files) if rig.service.recorder else []
    assert files
    topics: Counter[str] = Counter()
    results: Counter[tuple[str, str]] = Counter()
    uuids: set[str] = set()
    events: Counter[str] = Counter()
    for record in read_logs(files).records:
        topics[record.topic] += 1
        if record.topic == "/nav2/result":
            result = record.json()
            results[(result["status_name"], result["reason"].split(" by ")[0])] += 1
        elif record.topic == "/nav2/goal":
            uuids.add(record.json()["uuid"])
        elif record.topic.endswith("/patrol/event"):
            events[record.json()["kind"]] += 1
    sent, reached = events["goal_sent"] + events["goal_resent"], events["goal_reached"]
    assert topics["/nav2/goal"] == topics["/nav2/goal_response"] == len(uuids) == sent
    # Nav2's SUCCEEDED is the arrival (its goal checker answers before the daemon's pose
    # rule); nothing failed; only the daemon's own re-sends (a slow ack) preempt a try; the
    # goal outstanding at the stop is cancelled. At the stop one goal may be between its
    # result (recorded by the bridge) and its goal_reached (the loop's next tick): +-1
    succeeded = results.pop(("succeeded", "nav2: succeeded"), 0)
    preempted = results.pop(("aborted", "nav2: preempted"), 0)
    assert reached - 1 <= succeeded <= reached + 1, results
    assert preempted <= events["goal_resent"], results
    assert set(results) <= {("canceled", "nav2: canceled")} and sum(results.values()) <= 1
    for topic in ("/nav2/status", "/nav2/feedback", "/robot/pose", "/nav2/map"):
        assert topics[topic] > 0, topic
    data = read_log(files)
    assert len(data.goals) == len({e.data["goal_id"] for e in rig.observed.kinds("goal_sent")})


@pytest.mark.parametrize(
    ("bridge", "pose_source"),
    [
        ("nav2-ros2dds", "amcl_pose"),
        ("nav2-rmw-zenoh", "amcl_pose"),
        ("nav2-rmw-zenoh", "tf"),
        ("nav2-ros2dds", "feedback"),
    ],
)
def test_two_loops_of_a_room_through_the_fake_nav2(
    tmp_path: Path, bridge: str, pose_source: str
) -> None:
    rig = make_nav2_rig(tmp_path, bridge, nav2={"pose_source": pose_source})
    with rig:
        check_patrol(rig, loops=2, timeout_s=90.0)
        stats = rig.service.bridge.stats()  # type: ignore[union-attr]
        assert stats["refused"] == 0 and stats["requeries"] == 0
        assert rig.service.status().bridge_alive
        assert "map_received" not in {e.kind for e in rig.observed.events}  # the same map
    check_log(rig)


@pytest.mark.slow
@pytest.mark.parametrize("bridge", ["nav2-ros2dds", "nav2-rmw-zenoh"])
def test_two_loops_of_the_bundled_map_through_the_fake_nav2(
    tmp_path: Path, bundled_map: Path, bridge: str
) -> None:
    overrides = {"sensor": {"range_m": 5.0}}
    with make_nav2_rig(tmp_path, bridge, bundled_map, overrides, time_scale=50.0) as rig:
        check_patrol(rig, loops=2, timeout_s=300.0)
    check_log(rig)


def test_revisit_figures_through_nav2_match_those_through_the_fare_bridge(
    tmp_path: Path,
) -> None:
    """The same room and speeds patrolled through the fare simulator and through the fake
    Nav2: two loops each, then the same revisit figures per planned loop (within the few per
    cent that the two robots' arrivals differ by)."""
    map_path = write_room(tmp_path / "maps")
    reports = {}
    for name, rig in (
        ("fare", make_rig(tmp_path / "fare", map_path)),
        ("nav2", make_nav2_rig(tmp_path / "nav2", "nav2-rmw-zenoh", map_path)),
    ):
        with rig:
            assert rig.wait(lambda r=rig: len(r.observed.kinds("loop_completed")) >= 2, 90.0)  # type: ignore[misc]
            assert rig.wait(lambda r=rig: r.observed.revisit is not None, 10.0)  # type: ignore[misc]
            reports[name] = rig.observed.revisit
    fare, nav2 = reports["fare"], reports["nav2"]
    assert fare is not None and nav2 is not None
    # each run plans afresh (the ordering search has a time budget): compare per planned loop
    assert abs(nav2.planned_revisit_s - fare.planned_revisit_s) <= 0.1 * fare.planned_revisit_s
    assert abs(nav2.cells_seen_fraction - fare.cells_seen_fraction) <= 0.03
    for report in (fare, nav2):
        assert report.worst_idleness_s <= report.deadline_s and not report.overdue_waypoints
    worst = [r.worst_idleness_s / r.planned_revisit_s for r in (fare, nav2)]
    average = [r.average_idleness_s / r.planned_revisit_s for r in (fare, nav2)]
    assert abs(worst[0] - worst[1]) <= 0.1 and abs(average[0] - average[1]) <= 0.1, (worst, average)
