"""A fake systemd notify socket for tests (import from any test module).

``NotifyServer(address)`` binds an ``AF_UNIX`` datagram socket at ``address`` (a path, or
``@name`` for the abstract namespace, as in ``$NOTIFY_SOCKET``) and a thread drains every
datagram into ``messages``. ``wait_for(count, timeout_s)`` polls with a deadline; ``lines()``
splits the messages into their ``KEY=VALUE`` lines; ``close()`` stops the thread and the socket
(also on leaving a ``with`` block).
"""

from __future__ import annotations

import socket
import threading
import time
from pathlib import Path


class NotifyServer:
    """A fake systemd: a datagram socket drained by a thread into ``messages``."""

    def __init__(self, address: str | Path) -> None:
        self.address = str(address)
        bind_to = "\0" + self.address[1:] if self.address.startswith("@") else self.address
        self.sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
        self.sock.bind(bind_to)
        self.sock.settimeout(0.05)
        self.messages: list[str] = []
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._drain, daemon=True)
        self._thread.start()

    def _drain(self) -> None:
        while not self._stop.is_set():
            try:
                self.messages.append(self.sock.recv(4096).decode())
            except TimeoutError:
                continue
            except OSError:
                return

    def wait_for(self, count: int, timeout_s: float = 5.0) -> list[str]:
        """``messages`` once it holds ``count`` datagrams, or as it is at the deadline."""
        deadline = time.monotonic() + timeout_s
        while len(self.messages) < count and time.monotonic() < deadline:
            time.sleep(0.005)  # bounded poll for a real socket event, not a timing sleep
        return self.messages

    def lines(self) -> list[str]:
        """Every ``KEY=VALUE`` line received so far, in order."""
        return [line for message in list(self.messages) for line in message.splitlines()]

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=5)
        self.sock.close()

    def __enter__(self) -> NotifyServer:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
