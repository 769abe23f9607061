"""Child processes of one test, SIGKILLed at teardown if still running."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
from pathlib import Path
from typing import Any

from tests.helpers.maps import ROOT


class Processes:
    """Child processes of one test; whatever is still running at teardown is SIGKILLed."""

    def __init__(self) -> None:
        self.children: list[subprocess.Popen[bytes]] = []

    def start(self, args: list[str], *, log: Path, env: dict[str, str] | None = None) -> Any:
        handle = log.open("ab")
        child = subprocess.Popen(
            [sys.executable, *args],
            stdout=handle,
            stderr=subprocess.STDOUT,
            env={**os.environ, **(env or {})},
            cwd=str(ROOT),
        )
        handle.close()
        self.children.append(child)
        return child

    def kill(self, child: subprocess.Popen[bytes]) -> None:
        if child.poll() is None:
            child.send_signal(signal.SIGKILL)
            child.wait(timeout=10)

    def close(self) -> None:
        for child in self.children:
            self.kill(child)
