"""daemon.monitor: the pure MonitorState model over InMemoryBus, and the plain-text view."""

from __future__ import annotations

from fare_patrol.daemon.bus.memory import InMemoryBus, InMemoryHub
from fare_patrol.daemon.monitor import COLUMNS, MonitorState, attach, render_rich, render_text, rows
from fare_patrol.daemon.protocol import Alert, Keys, PatrolStatus, RevisitReport


def status(robot: str, stamp_s: float, **extra: object) -> PatrolStatus:
    fields: dict[str, object] = {
        "robot_id": robot,
        "stamp_s": stamp_s,
        "state": "patrolling",
        "plan_id": "p1",
        "waypoint_index": 2,
        "waypoint_count": 5,
        "loop_count": 3,
        "last_loop_time_s": 41.5,
        "planned_revisit_s": 40.0,
        "worst_idleness_s": 30.0,
        "deadline_s": 80.0,
    }
    fields.update(extra)
    return PatrolStatus(**fields)  # type: ignore[arg-type]


def revisit(robot: str, worst_s: float) -> RevisitReport:
    return RevisitReport(
        robot_id=robot,
        plan_id="p1",
        stamp_s=10.0,
        planned_revisit_s=40.0,
        deadline_s=80.0,
        waypoint_idleness_s=[worst_s],
        current_idleness_s=worst_s,
        average_idleness_s=worst_s / 2,
        worst_idleness_s=worst_s,
    )


def daemon_side(hub: InMemoryHub, robot: str) -> InMemoryBus:
    """A fake daemon: liveliness token and a status queryable."""
    bus = InMemoryBus(hub)
    keys = Keys(robot)
    bus.declare_token(keys.alive_daemon)
    bus.declare_queryable(keys.patrol_status, lambda _k, _p: status(robot, 5.0).to_bytes())
    return bus


def test_late_join_query_live_updates_alerts_and_lost() -> None:
    hub = InMemoryHub()
    daemon = daemon_side(hub, "r1")
    watcher = InMemoryBus(hub)
    state = MonitorState()
    attach(watcher, state, "*")
    assert rows(state) == [
        ("r1", "patrolling", "p1", "2/5", "3", "41.5 / 40.0 s", "30.0 / 80.0 s", "-")
    ]
    keys = Keys("r1")
    daemon.publish(keys.patrol_revisit, revisit("r1", 95.0).to_bytes())
    alert = Alert(
        robot_id="r1",
        alert_id="waypoint_overdue/1",
        kind="waypoint_overdue",
        active=True,
        stamp_s=11.0,
        message="late",
        waypoint_index=1,
    )
    daemon.publish(keys.patrol_alert, alert.to_bytes())
    row = rows(state)[0]
    assert row[6] == "95.0 / 80.0 s OVERDUE" and row[7] == "waypoint_overdue#1"
    cleared = alert.model_copy(update={"active": False})
    daemon.publish(keys.patrol_alert, cleared.to_bytes())
    assert rows(state)[0][7] == "-"
    # an older status never replaces a newer one
    daemon.publish(keys.patrol_status, status("r1", 1.0, state="paused").to_bytes())
    assert rows(state)[0][1] == "patrolling"
    daemon.close()  # the token goes away: the robot is lost, its last figures stay
    assert rows(state)[0][1] == "LOST (was patrolling)"
    assert rows(state)[0][2] == "p1"


def test_several_robots_sorted_and_bad_payloads_ignored() -> None:
    hub = InMemoryHub()
    daemon_side(hub, "r2")
    daemon_side(hub, "r1")
    watcher = InMemoryBus(hub)
    state = MonitorState()
    attach(watcher, state, "*")
    watcher.publish(Keys("r1").patrol_status, b"{not json")
    watcher.publish(Keys("r1").patrol_alert, b'{"version": 9}')
    assert [row[0] for row in rows(state)] == ["r1", "r2"]
    assert state.status_decoder.rejected_total == 1 and state.alert_decoder.rejected_total == 1


def test_named_robot_without_token_is_lost() -> None:
    state = MonitorState()
    attach(InMemoryBus(), state, "r9")
    state.mark_absent("r9")
    assert rows(state) == [("r9", "LOST", "-", "-", "-", "- / - s", "- / - s", "-")]


def test_render_text_is_plain_and_aligned() -> None:
    hub = InMemoryHub()
    daemon_side(hub, "r1")
    state = MonitorState()
    attach(InMemoryBus(hub), state, "r1")
    text = render_text(state)
    lines = text.splitlines()
    assert lines[0].split("  ")[0] == COLUMNS[0]
    assert set(lines[1]) <= {"-", " "}
    assert "\x1b" not in text and lines[2].startswith("r1")
    assert render_text(MonitorState()).endswith("(no robot seen)\n")
    assert render_rich(state).row_count == 1


def test_zones_get_a_table_of_their_own() -> None:
    from fare_patrol.daemon.monitor import ZONE_COLUMNS, zone_rows
    from fare_patrol.daemon.protocol import ZoneRevisit

    state = MonitorState()
    zones = [
        ZoneRevisit(
            name="bays",
            deadline_s=300.0,
            cells=812,
            idleness_s=320.5,
            mean_idleness_s=140.0,
            worst_idleness_s=320.5,
            planned_worst_s=294.0,
            overdue=True,
        ),
        ZoneRevisit(name="office", cells=90, idleness_s=10.0, worst_idleness_s=2700.0),
    ]
    report = revisit("r1", 30.0).model_copy(update={"zones": zones})
    state.feed_revisit(Keys("r1").patrol_revisit, report.to_bytes())
    assert zone_rows(state) == [
        ("r1", "bays", "320.5 / 300.0 s OVERDUE", "320.5 / 294.0 s", "140.0 s", "812"),
        ("r1", "office", "10.0 / - s", "2700.0 / - s", "0.0 s", "90"),
    ]
    text = render_text(state)
    assert "\x1b" not in text
    blocks = text.split("\n\n")
    assert len(blocks) == 2 and blocks[1].startswith(ZONE_COLUMNS[0])
    assert "bays" in blocks[1] and "OVERDUE" in blocks[1]
    assert type(render_rich(state)).__name__ == "Group"  # robots table, then zones table
    plain = MonitorState()
    plain.feed_revisit(Keys("r1").patrol_revisit, revisit("r1", 30.0).to_bytes())
    assert zone_rows(plain) == [] and "\n\n" not in render_text(plain)
