"""Full patrols: daemon + simulator over real Zenoh (unix socket), sim time at a high scale."""

from __future__ import annotations

from pathlib import Path

import pytest

from fare_patrol.daemon.commands.rig import DemoRig
from tests.helpers.maps import shared_map
from tests.helpers.rig import make_rig

pytestmark = pytest.mark.integration


def reached_per_loop(rig: DemoRig) -> list[tuple[bool, list[int]]]:
    """``(first, waypoint indices reached)`` per loop_completed event, as the daemon counts
    loops: a first loop (after the start, a resume or a plan swap; the goals before a resume
    belong to no loop) begins with its own first waypoint, the next ones after it."""
    loops: list[tuple[bool, list[int]]] = []
    current: list[int] = []
    first = True
    with rig.observed.lock:
        events = list(rig.observed.events)
    for event in events:
        if event.kind == "goal_reached":
            current.append(int(event.data["seq"]))
        elif event.kind == "loop_completed":
            loops.append((first, current))
            current, first = [], False
        elif event.kind in ("resumed", "plan_swapped"):
            current, first = [], True
    return loops


def check_patrol(rig: DemoRig, loops: int, timeout_s: float) -> None:
    assert rig.wait(lambda: len(rig.observed.kinds("loop_completed")) >= loops, timeout_s), (
        f"only {len(rig.observed.kinds('loop_completed'))} loops; state {rig.service.patrol}"
    )
    active = rig.service.active
    assert active is not None
    count = len(active.plan.waypoints)
    planned = active.plan.metrics.revisit_time_s
    # every loop visits every waypoint once, in plan order; a first loop also counts the
    # waypoint it began at, where it ends
    for first, seqs in reached_per_loop(rig):
        if first:
            assert seqs[0] == seqs[-1], seqs
            seqs = seqs[1:]
        assert len(seqs) == count, seqs
        start = seqs[0]
        assert seqs == [(start + i) % count for i in range(count)]
    for event in rig.observed.kinds("loop_completed"):
        measured = event.data["loop_time_s"]
        assert abs(measured - planned) <= 0.15 * planned, (measured, planned)
    overdue = [a for a in rig.observed.alerts if a.kind == "waypoint_overdue" and a.active]
    assert overdue == []
    assert not [a for a in rig.observed.alerts if a.active and a.kind != "waypoint_overdue"]


def test_patrol_of_several_loops_on_a_small_map(tmp_path: Path) -> None:
    with make_rig(tmp_path) as rig:
        check_patrol(rig, loops=3, timeout_s=90.0)
        assert rig.wait(lambda: rig.service.status().state == "patrolling", 10.0)
        assert rig.service.status().loop_count >= 3
        assert rig.service.decoders["pose"].accepted > 100


@pytest.mark.slow
def test_patrol_on_the_bundled_map(tmp_path: Path, bundled_map: Path) -> None:
    with make_rig(tmp_path, bundled_map, {"sensor": {"range_m": 5.0}}, time_scale=50.0) as rig:
        check_patrol(rig, loops=2, timeout_s=240.0)


@pytest.mark.slow
def test_patrol_on_the_house_map(tmp_path: Path) -> None:
    house = shared_map("house")
    overrides = {"sensor": {"range_m": 5.0}, "planner": {"time_budget_s": 2.0}}
    with make_rig(tmp_path, house, overrides, time_scale=50.0) as rig:
        check_patrol(rig, loops=2, timeout_s=300.0)
