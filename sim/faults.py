"""Fault injection for the simulated motion bridge, loaded from YAML (``SimFaults``).

All times are **sim time** [s] (so a fault plays out the same at 1x and at 50x) and all
randomness comes from one ``random.Random(seed)``, so a run is reproducible given the same
message order. See ``configs/sim_faults.example.yaml`` and docs/simulator.md.

* ``drop_outgoing`` / ``drop_incoming``: fraction of messages dropped (pose, clock and status
  going out; goal and cancel coming in).
* ``delay_ms`` with ``delay_fraction``: that fraction of messages (both directions) is held
  back ``delay_ms`` of sim time before it is sent / handled.
* ``blocked``: goals within ``radius_m`` of a point fail with ``blocked: <name>``.
* ``stalls``: the robot stands still for ``duration_s``, starting at ``at_s`` or when the
  ``on_goal``-th goal (1-based, counting every goal received) arrives.
* ``deaths``: at ``at_s`` the bridge dies (liveliness token gone, nothing published or
  handled, the current goal forgotten without a status, the robot stops) and comes back
  ``down_s`` later.
* ``silences``: from ``at_s`` for ``duration_s`` the bridge publishes no pose and no clock,
  while its token stays alive and goals are still handled (a hung sensor pipeline).
"""

from __future__ import annotations

import math
import random
from pathlib import Path
from typing import Annotated, Any

import yaml
from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

Fraction = Annotated[float, Field(ge=0.0, le=1.0)]
Seconds = Annotated[float, Field(ge=0.0, allow_inf_nan=False)]


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)


class BlockedRegion(_Strict):
    x_m: float
    y_m: float
    radius_m: Annotated[float, Field(gt=0.0)] = 0.5
    name: str = ""


class Stall(_Strict):
    duration_s: Annotated[float, Field(gt=0.0, allow_inf_nan=False)]
    at_s: Seconds | None = None
    on_goal: Annotated[int, Field(ge=1)] | None = None

    @model_validator(mode="after")
    def _one_trigger(self) -> Stall:
        if (self.at_s is None) == (self.on_goal is None):
            raise ValueError("give exactly one of at_s or on_goal")
        return self


class Death(_Strict):
    at_s: Seconds
    down_s: Annotated[float, Field(gt=0.0, allow_inf_nan=False)]


class Silence(_Strict):
    at_s: Seconds
    duration_s: Annotated[float, Field(gt=0.0, allow_inf_nan=False)]


class SimFaults(_Strict):
    """Every fault the simulator can inject; the default injects none."""

    seed: int = 0
    drop_outgoing: Fraction = 0.0
    drop_incoming: Fraction = 0.0
    delay_ms: Seconds = 0.0
    delay_fraction: Fraction = 1.0
    blocked: list[BlockedRegion] = Field(default_factory=list)
    stalls: list[Stall] = Field(default_factory=list)
    deaths: list[Death] = Field(default_factory=list)
    silences: list[Silence] = Field(default_factory=list)

    @property
    def any(self) -> bool:
        return self != SimFaults()

    def blocked_reason(self, x_m: float, y_m: float) -> str | None:
        """The name (or position) of a blocked region containing the point, else ``None``."""
        for region in self.blocked:
            if math.hypot(x_m - region.x_m, y_m - region.y_m) <= region.radius_m:
                return region.name or f"region at ({region.x_m:.2f}, {region.y_m:.2f})"
        return None

    def dead_at(self, time_s: float) -> Death | None:
        for death in self.deaths:
            if death.at_s <= time_s < death.at_s + death.down_s:
                return death
        return None

    def silent_at(self, time_s: float) -> bool:
        return any(s.at_s <= time_s < s.at_s + s.duration_s for s in self.silences)


class FaultConfigError(ValueError):
    """A faults file is unreadable or invalid (one-line message naming the file and field)."""


def load_faults(path: str | Path) -> SimFaults:
    """``SimFaults`` from a YAML file; ``FaultConfigError`` with one line on any problem."""
    path = Path(path)
    try:
        data: Any = yaml.safe_load(path.read_text(encoding="utf-8"))
    except OSError as error:
        raise FaultConfigError(f"{path}: cannot read: {error.strerror or error}") from None
    except yaml.YAMLError as error:
        raise FaultConfigError(f"{path}: not valid YAML: {' '.join(str(error).split())}") from None
    return faults_from(data if data is not None else {}, str(path))


def faults_from(data: object, source: str = "<inline>") -> SimFaults:
    try:
        return SimFaults.model_validate(data)
    except ValidationError as error:
        first = error.errors()[0]
        where = ".".join(str(part) for part in first["loc"]) or "faults"
        extra = f" (+{error.error_count() - 1} more)" if error.error_count() > 1 else ""
        raise FaultConfigError(f"{source}: {where}: {first['msg']}{extra}") from None


class FaultDice:
    """The seeded random decisions of one run (drop? delay?), in call order."""

    def __init__(self, faults: SimFaults) -> None:
        self.faults = faults
        # one stream per decision kind: how many poses went out never changes which goals
        # are dropped, so a seeded run drops the same goals however fast the machine is
        self._rng_out = random.Random(f"{faults.seed}/out")
        self._rng_in = random.Random(f"{faults.seed}/in")
        self._rng_delay = random.Random(f"{faults.seed}/delay")
        self.dropped_outgoing = 0
        self.dropped_incoming = 0
        self.delayed = 0

    def drop_out(self) -> bool:
        if self.faults.drop_outgoing > 0.0 and self._rng_out.random() < self.faults.drop_outgoing:
            self.dropped_outgoing += 1
            return True
        return False

    def drop_in(self) -> bool:
        if self.faults.drop_incoming > 0.0 and self._rng_in.random() < self.faults.drop_incoming:
            self.dropped_incoming += 1
            return True
        return False

    def delay_s(self) -> float:
        """Sim-time delay for the next message (0 for most)."""
        if self.faults.delay_ms <= 0.0:
            return 0.0
        if (
            self.faults.delay_fraction >= 1.0
            or self._rng_delay.random() < self.faults.delay_fraction
        ):
            self.delayed += 1
            return self.faults.delay_ms / 1000.0
        return 0.0
