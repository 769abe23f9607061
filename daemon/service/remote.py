"""Remote operator commands over the bus, off unless ``remote_commands.enabled`` (use ACLs).

Queryables ``cmd/pause``, ``cmd/resume``, ``cmd/replan`` and ``map`` (an upload as a query),
and a subscriber on ``map`` (an upload as a put, no reply). Each query is queued for the loop
thread as a ``CommandReceived`` with a ``Reply`` the queryable waits on for at most
``REPLY_TIMEOUT_S``; a loop that does not answer in time gets ``daemon busy``.
"""

from __future__ import annotations

from collections.abc import Callable

from fare_patrol.daemon.bus.base import Bus, Subscription
from fare_patrol.daemon.protocol import CommandReply, Keys
from fare_patrol.daemon.service.inbox import CommandName, CommandReceived, Inbox, Reply

REPLY_TIMEOUT_S = 2.0


def declare_commands(bus: Bus, keys: Keys, inbox: Inbox) -> list[Subscription]:
    """Declare the command queryables and the map-upload subscriber on ``bus``."""
    commands: tuple[tuple[CommandName, str], ...] = (
        ("pause", keys.cmd_pause),
        ("resume", keys.cmd_resume),
        ("replan", keys.cmd_replan),
        ("map", keys.map_upload),
    )
    handles = [bus.declare_queryable(key, _handler(name, inbox)) for name, key in commands]
    handles.append(
        bus.subscribe(
            keys.map_upload, lambda _k, payload: inbox.put(CommandReceived("map", payload))
        )
    )
    return handles


def _handler(name: CommandName, inbox: Inbox) -> Callable[[str, bytes], bytes | None]:
    def handle(_key: str, payload: bytes) -> bytes | None:
        reply = Reply()
        inbox.put(CommandReceived(name, payload, reply))
        if not reply.done.wait(timeout=REPLY_TIMEOUT_S):
            return CommandReply(ok=False, command=name, message="daemon busy").to_bytes()
        return reply.body

    return handle
