"""daemon.service.effects: publish + record + listeners; alerts by id; the bad_input watch."""

from __future__ import annotations

from typing import Any

from pydantic import BaseModel

from fare_patrol.daemon.bus.memory import InMemoryBus, InMemoryHub
from fare_patrol.daemon.protocol import Alert, Cancel, Decoder, Keys, PatrolEvent, RobotPose
from fare_patrol.daemon.recording.recorder import NullRecorder
from fare_patrol.daemon.service.effects import Alerts, BadInputWatch, Events, Outbox

KEYS = Keys("e1")


class Recorded(NullRecorder):
    def __init__(self) -> None:
        super().__init__()
        self.records: list[tuple[str, BaseModel, float | None]] = []
        self.lines: list[tuple[str, str]] = []

    def record(
        self, topic: str, message: BaseModel, *, stamp_s: float | None = None, **_: Any
    ) -> None:
        self.records.append((topic, message, stamp_s))

    def record_log(self, level: str, message: str, *, stamp_s: float, name: str = "") -> None:
        self.lines.append((level, message))


class DeadBus(InMemoryBus):
    def publish(self, key_expr: str, payload: bytes) -> None:
        raise RuntimeError("session closed")


def test_publish_sends_records_and_tells_listeners_even_when_the_bus_is_dead() -> None:
    hub = InMemoryHub()
    got: list[bytes] = []
    InMemoryBus(hub).subscribe(KEYS.cancel, lambda _k, p: got.append(p))
    recorder = Recorded()
    outbox = Outbox(InMemoryBus(hub), recorder)
    heard: list[str] = []
    outbox.listeners.append(lambda key, _m: heard.append(key))
    outbox.listeners.append(lambda _k, _m: 1 / 0)  # a broken listener is skipped
    outbox.publish(KEYS.cancel, Cancel(goal_id="g1"), 2.0)
    assert got == [Cancel(goal_id="g1").to_bytes()] and heard == [KEYS.cancel]
    assert recorder.records == [(KEYS.cancel, Cancel(goal_id="g1"), 2.0)]
    dead = Outbox(DeadBus(hub), recorder)
    dead.publish(KEYS.cancel, Cancel(), None)
    assert dead.publish_errors == 1 and len(recorder.records) == 2  # still recorded


def test_alerts_are_raised_once_per_id_and_cleared_only_when_active() -> None:
    hub = InMemoryHub()
    seen: list[Alert] = []
    InMemoryBus(hub).subscribe(
        KEYS.patrol_alert, lambda _k, p: seen.append(Alert.model_validate_json(p))
    )
    recorder = Recorded()
    alerts = Alerts(Outbox(InMemoryBus(hub), recorder), KEYS, lambda: 12.5)
    alerts.clear("bridge_lost", "bridge_lost", "not raised: nothing to clear")
    alerts.raise_alert("bridge_lost", "bridge_lost", "no pose for 5 s")
    assert set(alerts.active) == {"bridge_lost"} and seen[-1].active and seen[-1].stamp_s == 12.5
    alerts.clear("bridge_lost", "bridge_lost", "back")
    assert alerts.active == {} and len(seen) == 2 and not seen[-1].active
    assert [level for level, _ in recorder.lines] == ["WARNING", "INFO"]


def test_events_are_published_and_logged() -> None:
    hub = InMemoryHub()
    seen: list[PatrolEvent] = []
    InMemoryBus(hub).subscribe(
        KEYS.patrol_event, lambda _k, p: seen.append(PatrolEvent.model_validate_json(p))
    )
    events = Events(Outbox(InMemoryBus(hub), Recorded()), KEYS, lambda: 3.0)
    events.emit("loop_completed", "loop 1 in 60.0 s", {"loop": 1})
    assert seen == [events.history[-1]] and seen[0].data == {"loop": 1} and seen[0].stamp_s == 3.0


def test_bad_input_is_raised_while_rejections_grow_and_cleared_after() -> None:
    alerts = Alerts(Outbox(None, Recorded()), KEYS, lambda: 0.0)
    watch = BadInputWatch(alerts)
    poses = Decoder(RobotPose)
    watch.check({"pose": poses})
    assert alerts.active == {}
    poses.decode(b"not json")
    watch.check({"pose": poses})
    assert "pose: 1 (RobotPose: not_json" in alerts.active["bad_input"].message
    watch.check({"pose": poses})
    assert alerts.active == {}
