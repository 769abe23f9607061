"""Fixtures of the fault suite: daemon + simulator rigs, raw client sessions, child processes.

* ``rigs``: a factory ``rigs(faults=..., overrides=..., start=True, bridge=True)`` of
  ``daemon.demo.DemoRig`` (the daemon and the simulator over real Zenoh on a unix socket in
  ``tmp_path``, at ``TIME_SCALE`` x real time); every rig is closed at teardown.
* ``client_of(rig)``: a Zenoh peer session connected to the rig's daemon (a monitor or an
  attacker on the same network), closed at teardown.
* ``processes``: starts child processes (``processes.start(args, ...)``) and SIGKILLs whatever
  is left at teardown, so a failed test never leaves a daemon or a router running.
* ``tmpfs``: ``tmpfs(path, size_kib)`` mounts a small tmpfs (we run as root) for disk-full
  tests and unmounts it at teardown; skips the test when mounting is not permitted.
"""

from __future__ import annotations

import subprocess
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import pytest

from fare_patrol.daemon.bus.zenoh import ZenohBus
from fare_patrol.daemon.commands.rig import DemoRig
from fare_patrol.sim.faults import SimFaults
from tests.helpers.processes import Processes
from tests.helpers.rig import make_rig
from tests.helpers.zenoh import connector

TIME_SCALE = 40.0


@pytest.fixture
def rigs(tmp_path: Path) -> Iterator[Callable[..., DemoRig]]:
    made: list[DemoRig] = []

    def factory(
        *,
        faults: SimFaults | None = None,
        overrides: dict[str, Any] | None = None,
        start: bool = True,
        bridge: bool = True,
        directory: Path | None = None,
        time_scale: float = TIME_SCALE,
    ) -> DemoRig:
        where = directory or tmp_path / f"rig{len(made)}"
        where.mkdir(parents=True, exist_ok=True)
        rig = make_rig(where, overrides=overrides, time_scale=time_scale, faults=faults)
        made.append(rig)
        if start:
            rig.start(bridge=bridge)
        return rig

    yield factory
    for rig in made:
        rig.close()


@pytest.fixture
def client_of() -> Iterator[Callable[[DemoRig], ZenohBus]]:
    opened: list[ZenohBus] = []

    def factory(rig: DemoRig) -> ZenohBus:
        bus = ZenohBus.open(connector(rig.endpoint))
        opened.append(bus)
        return bus

    yield factory
    for bus in opened:
        bus.close()


@pytest.fixture
def processes() -> Iterator[Processes]:
    group = Processes()
    yield group
    group.close()


@pytest.fixture
def tmpfs() -> Iterator[Callable[[Path, int], Path]]:
    mounted: list[Path] = []

    def mount(path: Path, size_kib: int) -> Path:
        path.mkdir(parents=True, exist_ok=True)
        done = subprocess.run(
            ["mount", "-t", "tmpfs", "-o", f"size={size_kib}k,mode=0700", "tmpfs", str(path)],
            capture_output=True,
            text=True,
            check=False,
        )
        if done.returncode != 0:
            pytest.skip(f"cannot mount a tmpfs here: {done.stderr.strip()}")
        mounted.append(path)
        return path

    yield mount
    for path in reversed(mounted):
        subprocess.run(["umount", "-l", str(path)], capture_output=True, check=False)
