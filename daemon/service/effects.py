"""What the service sends: messages on the bus, records, alerts and events.

* ``Outbox``: ``publish`` puts a message on the bus (a dead session is counted, never raised),
  records it and tells the listeners; ``record`` does the last two for traffic that did not
  go through the bus here (received messages, a bridge's own traffic). Listeners are
  ``listener(key, message)`` on the loop thread (on a bridge's own threads for the traffic
  a bridge records itself, e.g. the ``nav2`` bridge's ``/nav2/...``); one that raises is
  logged and skipped.
* ``Alerts``: raises and clears ``Alert``s by id (published, recorded as a log line, kept in
  ``active`` while raised, the last few in ``history``).
* ``Events``: ``PatrolEvent``s (published, recorded as a log line, the last few in
  ``history``).
* ``BadInputWatch``: the ``bad_input`` alert from the inputs' rejection counters.

All three stamp what they send with the service's ``stamp_s`` (bridge time, 0 before it is
known).
"""

from __future__ import annotations

import logging
from collections import deque
from collections.abc import Callable, Mapping
from typing import Any

from pydantic import BaseModel

from fare_patrol.daemon import patrol as pm
from fare_patrol.daemon.bridges.base import RejectionCounter
from fare_patrol.daemon.bus.base import Bus
from fare_patrol.daemon.protocol import Alert, AlertKind, Goal, Keys, Message, PatrolEvent
from fare_patrol.daemon.recording.recorder import NullRecorder, RecordSink

log = logging.getLogger("fare-patrol")

Listener = Callable[[str, BaseModel], None]
HISTORY = 100
"""In-memory history length (the record is the MCAP log): short, so it fills within minutes
and never reads as memory growth."""
MAX_TEXT = 2048


class Outbox:
    """Publish + record + tell the listeners (see the module docstring)."""

    def __init__(self, bus: Bus | None = None, recorder: RecordSink | None = None) -> None:
        self.bus = bus
        """Set once the service has opened it; nothing is published before."""
        self.recorder: RecordSink = recorder if recorder is not None else NullRecorder()
        self.listeners: list[Listener] = []
        self.publish_errors = 0

    def publish(self, key: str, message: Message, stamp_s: float | None) -> None:
        try:
            if self.bus is not None:
                self.bus.publish(key, message.to_bytes())
        except Exception as error:  # noqa: BLE001 - a dead session must not stop the patrol
            self.publish_errors += 1
            log.warning("publish on %s failed: %s", key, error)
        self.record(key, message, stamp_s)

    def record(self, key: str, message: BaseModel, stamp_s: float | None) -> None:
        self.recorder.record(key, message, stamp_s=stamp_s)
        self.notify(key, message)

    def notify(self, key: str, message: BaseModel) -> None:
        for listener in list(self.listeners):
            try:
                listener(key, message)
            except Exception:
                log.exception("listener failed")

    def log_line(self, level: str, text: str, stamp_s: float) -> None:
        """A line of the recorded log (``/log``)."""
        self.recorder.record_log(level, text, stamp_s=stamp_s)


class Alerts:
    """Alerts by id: raised (active) until cleared; see the module docstring."""

    def __init__(self, outbox: Outbox, keys: Keys, stamp_s: Callable[[], float]) -> None:
        self._outbox = outbox
        self._keys = keys
        self._stamp_s = stamp_s
        self.active: dict[str, Alert] = {}
        self.history: deque[Alert] = deque(maxlen=HISTORY)

    def raise_alert(
        self, kind: AlertKind, alert_id: str, message: str, index: int | None = None
    ) -> None:
        self.publish(self._alert(kind, alert_id, message, index, active=True))

    def clear(self, kind: AlertKind, alert_id: str, message: str, index: int | None = None) -> None:
        """Clear ``alert_id`` if it is active (else nothing)."""
        if alert_id in self.active:
            self.publish(self._alert(kind, alert_id, message, index, active=False))

    def _alert(
        self, kind: AlertKind, alert_id: str, message: str, index: int | None, *, active: bool
    ) -> Alert:
        return Alert(
            robot_id=self._keys.robot_id,
            alert_id=alert_id,
            kind=kind,
            active=active,
            stamp_s=self._stamp_s(),
            message=message[:MAX_TEXT],
            waypoint_index=index,
        )

    def publish(self, alert: Alert) -> None:
        """Publish ``alert`` (raised or cleared) and then show it in ``active``: whoever sees it
        there can rely on the alert having been sent and observed."""
        self.history.append(alert)
        self._outbox.publish(self._keys.patrol_alert, alert, alert.stamp_s)
        self._outbox.recorder.record_alert(alert)  # as an annotation, for viewers
        if alert.active:
            self.active[alert.alert_id] = alert
        else:
            self.active.pop(alert.alert_id, None)
        level = "WARNING" if alert.active else "INFO"
        text = f"alert {'raised' if alert.active else 'cleared'}: {alert.kind}: {alert.message}"
        self._outbox.log_line(level, text, alert.stamp_s)
        log.log(logging.WARNING if alert.active else logging.INFO, "%s", text)


class Events:
    """``PatrolEvent``s: published, recorded as log lines, the last few kept."""

    def __init__(self, outbox: Outbox, keys: Keys, stamp_s: Callable[[], float]) -> None:
        self._outbox = outbox
        self._keys = keys
        self._stamp_s = stamp_s
        self.history: deque[PatrolEvent] = deque(maxlen=HISTORY)

    def emit(self, kind: str, message: str, data: dict[str, Any] | None = None) -> None:
        now = self._stamp_s()
        event = PatrolEvent(
            robot_id=self._keys.robot_id,
            stamp_s=now,
            kind=kind,
            message=message[:MAX_TEXT],
            data=data or {},
        )
        self.history.append(event)
        self._outbox.publish(self._keys.patrol_event, event, now)
        self._outbox.log_line("INFO", f"{kind}: {message}", now)
        log.info("%s: %s", kind, message)


class BadInputWatch:
    """The ``bad_input`` alert: raised while new input rejections keep being counted (naming
    each input's count and latest reason), cleared at the first check without new ones."""

    def __init__(self, alerts: Alerts) -> None:
        self._alerts = alerts
        self._seen = 0

    def check(self, counters: Mapping[str, RejectionCounter]) -> None:
        total = sum(counter.rejected_total for counter in counters.values())
        if total > self._seen:
            detail = "; ".join(
                f"{name}: {counter.rejected_total} ({counter.last_error})"
                for name, counter in counters.items()
                if counter.rejected_total
            )
            self._alerts.raise_alert("bad_input", "bad_input", f"rejected messages: {detail}")
        else:
            self._alerts.clear("bad_input", "bad_input", "no new rejected messages")
        self._seen = total


def goal_message(command: pm.SendGoal, stamp_s: float) -> Goal:
    """The wire ``Goal`` of a ``SendGoal`` command."""
    return Goal(
        goal_id=command.goal_id,
        seq=command.seq,
        plan_id=command.plan_id,
        x_m=command.x_m,
        y_m=command.y_m,
        yaw_rad=command.yaw_rad,
        xy_tolerance_m=command.xy_tolerance_m,
        yaw_tolerance_rad=command.yaw_tolerance_rad,
        stamp_s=stamp_s,
    )


class QuietingAlert:
    """An alert raised at each occurrence (the latest detail) and cleared once ``quiet_s`` of
    wall time passed without one (``settle`` is called periodically)."""

    def __init__(self, alerts: Alerts, kind: AlertKind, quiet_s: float = 10.0) -> None:
        self._alerts = alerts
        self.kind: AlertKind = kind
        self.quiet_s = quiet_s
        self._last_wall_s: float | None = None

    def occurred(self, detail: str, wall_s: float) -> None:
        first = self._last_wall_s is None
        self._last_wall_s = wall_s
        if first:
            self._alerts.raise_alert(self.kind, self.kind, detail)

    def settle(self, wall_s: float) -> None:
        last = self._last_wall_s
        if last is not None and wall_s - last >= self.quiet_s:
            self._last_wall_s = None
            self._alerts.clear(self.kind, self.kind, f"none for {self.quiet_s:.0f} s")
