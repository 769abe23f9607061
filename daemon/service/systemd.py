"""sd_notify without dependencies: READY, STATUS, WATCHDOG and STOPPING to systemd.

Protocol (sd_notify(3)): newline-separated ``KEY=VALUE`` lines in one datagram to the
``AF_UNIX``/``SOCK_DGRAM`` socket named by ``$NOTIFY_SOCKET``; a name starting with ``@`` is
in the abstract namespace. Without ``NOTIFY_SOCKET`` (not under systemd) every call is a
no-op returning ``False``. A send uses a timeout, so a receiver that stopped reading
(its queue holds only ``net.unix.max_dgram_qlen`` datagrams) can never hang the daemon;
errors are swallowed and reported by the ``False`` return value.

The watchdog interval is ``$WATCHDOG_USEC / 2`` (systemd's recommendation), and applies
only when ``$WATCHDOG_PID`` is unset or names this process.
"""

from __future__ import annotations

import os
import socket
from collections.abc import Mapping

_SEND_TIMEOUT_S = 1.0


def notify(
    *lines: str, env: Mapping[str, str] | None = None, timeout_s: float = _SEND_TIMEOUT_S
) -> bool:
    """Send ``lines`` as one notification; ``True`` if it was delivered to the socket."""
    address = (os.environ if env is None else env).get("NOTIFY_SOCKET", "")
    if not address or not lines:
        return False
    if address[0] == "@":
        address = "\0" + address[1:]
    elif address[0] != "/":
        return False  # sd_notify accepts only absolute paths and abstract names
    try:
        with socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM | socket.SOCK_CLOEXEC) as sock:
            sock.settimeout(timeout_s)
            sock.connect(address)
            sock.sendall("\n".join(lines).encode())
    except OSError:  # missing socket, refused, full queue (TimeoutError is an OSError)
        return False
    return True


def watchdog_interval_s(
    env: Mapping[str, str] | None = None, pid: int | None = None
) -> float | None:
    """Seconds between ``WATCHDOG=1`` pings (half of ``WATCHDOG_USEC``), or ``None`` if off."""
    env = os.environ if env is None else env
    try:
        usec = int(env.get("WATCHDOG_USEC", ""))
    except ValueError:
        return None
    if usec <= 0:
        return None
    watchdog_pid = env.get("WATCHDOG_PID", "")
    if watchdog_pid:
        try:
            if int(watchdog_pid) != (os.getpid() if pid is None else pid):
                return None
        except ValueError:
            return None
    return usec / 2e6


class Watchdog:
    """The daemon's systemd notifier: ``ready``, ``status``, ``watchdog``, ``stopping``.

    ``enabled`` is whether ``NOTIFY_SOCKET`` is set; ``interval_s`` is the watchdog period
    (``None`` when systemd runs no watchdog for us). Every method returns whether the
    message was delivered and never raises. ``sent`` counts delivered messages.
    """

    def __init__(self, env: Mapping[str, str] | None = None, pid: int | None = None) -> None:
        self._env: Mapping[str, str] = dict(os.environ if env is None else env)
        self.enabled = bool(self._env.get("NOTIFY_SOCKET"))
        self.interval_s = watchdog_interval_s(self._env, pid)
        self.sent = 0
        self.failed = 0

    def _send(self, *lines: str) -> bool:
        if not self.enabled:
            return False
        ok = notify(*lines, env=self._env)
        if ok:
            self.sent += 1
        else:
            self.failed += 1
        return ok

    def ready(self, status: str = "") -> bool:
        lines = ["READY=1", f"MAINPID={os.getpid()}"]
        if status:
            lines.append(f"STATUS={_one_line(status)}")
        return self._send(*lines)

    def status(self, text: str) -> bool:
        return self._send(f"STATUS={_one_line(text)}")

    def watchdog(self) -> bool:
        return self._send("WATCHDOG=1")

    def stopping(self, status: str = "") -> bool:
        lines = ["STOPPING=1"]
        if status:
            lines.append(f"STATUS={_one_line(status)}")
        return self._send(*lines)

    def reloading(self) -> bool:
        return self._send("RELOADING=1")


def _one_line(text: str) -> str:
    # a newline would start a new KEY=VALUE assignment
    return " ".join(text.split())[:1024]
