"""Persisted state: what a restarted (or SIGKILLed) daemon resumes from.

Two files in the state directory, both JSON and both written atomically (a temporary file,
fsync, rename):

* ``state.json`` (``PersistedState``): the plan id and map digests, the options key, the loop
  count and waypoint, and the revisit monitor's snapshot. Read back through the model: a
  file that is missing, unreadable, of another version or robot, or wrong in any field is
  not used (``StateStore.problem`` says why, in one line).
* ``plan.json``: the plan as ``planner.plan_io`` JSON (never a pickle) plus a ``daemon``
  section (plan id, map digests, options key, map path). It is used only when the map content
  and the planner options are unchanged since it was written, and the map file is the
  configured one or one in the state directory; anything else means: plan afresh.
"""

from __future__ import annotations

import hashlib
import json
import logging
import os
from dataclasses import replace
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any, Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationError

from fare_patrol.daemon.revisit import RevisitMonitor
from fare_patrol.daemon.service.map_watch import image_sha256, map_digest
from fare_patrol.daemon.service.plan_book import ActivePlan, WarmNearest
from fare_patrol.planner.nearest import GeodesicNearest
from fare_patrol.planner.types import PlanOptions

if TYPE_CHECKING:
    from fare_patrol.planner.plan_io import PlanFile

log = logging.getLogger("fare-patrol")

STATE_FILE = "state.json"
PLAN_CACHE = "plan.json"
LAST_GOOD_MAP = "maps/last-good.yaml"
"""A copy of the patrolled map (unless it lives in the state dir already, an upload or a map
from the robot's navigation): with the plan cache, what a restarted daemon patrols when its
map file became unreadable."""
LEGACY_PLAN_CACHE = "plan.pkl"
"""The pickle cache of earlier versions: never loaded, removed at start."""
STATE_VERSION = 1


class PersistedState(BaseModel):
    """``state.json``: everything is validated on load (a wrong field means: not used)."""

    model_config = ConfigDict(extra="ignore", frozen=True, allow_inf_nan=False, strict=True)
    version: Literal[1] = 1
    robot_id: str
    plan_id: str
    map_sha256: str = ""
    content_digest: str = ""
    map_path: str = ""
    options_key: str = ""
    loop_count: Annotated[int, Field(ge=0)] = 0
    waypoint_index: int = -1
    stamp_s: Annotated[float, Field(ge=0.0)] = 0.0
    revisit: dict[str, Any] = Field(default_factory=dict)


def options_key(options: PlanOptions) -> str:
    """A short digest of the planner options (a cached plan must have been made with them)."""
    return hashlib.sha256(repr(options).encode()).hexdigest()[:16]


def atomic_write(path: Path, data: bytes) -> None:
    """Write ``data`` to ``path`` through ``<path>.tmp``, fsynced, then renamed into place."""
    tmp = path.with_name(path.name + ".tmp")
    try:
        with tmp.open("wb") as handle:
            handle.write(data)
            handle.flush()
            os.fsync(handle.fileno())
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)  # a full or read-only dir leaves no stray temporary file
        raise


def _one_line(text: str, limit: int = 300) -> str:
    return " ".join(text.split())[:limit]


class StateStore:
    """``state.json`` and the plan cache of one robot in ``state_dir`` (see the module)."""

    def __init__(self, state_dir: Path, robot_id: str, options: PlanOptions) -> None:
        self.state_dir = state_dir
        self.robot_id = robot_id
        self.options_key = options_key(options)
        self.problem = ""
        """Why the last ``load`` returned nothing or a save failed (one line; empty when all
        went well)."""
        self.save_errors = 0

    def prepare(self) -> None:
        """Create the state directory (``OSError`` if impossible); drop the legacy pickle."""
        self.state_dir.mkdir(parents=True, exist_ok=True)
        try:
            (self.state_dir / LEGACY_PLAN_CACHE).unlink(missing_ok=True)
        except OSError:
            pass

    # --- state.json ---------------------------------------------------------------------
    def load(self) -> PersistedState | None:
        """The persisted state, or ``None`` (with ``problem`` set unless there is no file)."""
        path = self.state_dir / STATE_FILE
        self.problem = ""
        try:
            text = path.read_text(encoding="utf-8")
        except FileNotFoundError:
            return None
        except (OSError, UnicodeDecodeError) as error:
            self.problem = f"{path}: unreadable: {error}"
            return None
        try:
            state = PersistedState.model_validate_json(text)
        except ValidationError as error:
            first = error.errors()[0]
            where = ".".join(str(part) for part in first["loc"]) or "<file>"
            self.problem = _one_line(f"{path}: {where}: {first['msg']}")
            return None
        except RecursionError:
            self.problem = f"{path}: nested too deeply"
            return None
        if state.robot_id != self.robot_id:
            self.problem = f"{path}: robot_id {state.robot_id!r} is not {self.robot_id!r}"
            return None
        return state

    def save(self, state: PersistedState) -> bool:
        """Write ``state``; ``False`` (counted, logged) when the directory refuses."""
        try:
            atomic_write(self.state_dir / STATE_FILE, state.model_dump_json().encode())
        except (OSError, TypeError, ValueError) as error:
            self.save_errors += 1
            self.problem = f"saving {self.state_dir / STATE_FILE} failed: {error}"
            log.warning("%s", self.problem)
            return False
        return True

    def save_patrol(
        self,
        active: ActivePlan,
        loop_count: int,
        waypoint_index: int,
        stamp_s: float,
        monitor: RevisitMonitor | None,
    ) -> bool:
        """Save the patrol of ``active`` now (with the revisit monitor's snapshot, if any)."""
        snapshot: dict[str, Any] = {}
        if monitor is not None:
            try:
                snapshot = monitor.snapshot()
            except Exception:
                log.exception("revisit snapshot failed")
        state = PersistedState(
            robot_id=self.robot_id,
            plan_id=active.plan_id,
            map_sha256=active.map_sha256,
            content_digest=active.content_digest,
            map_path=active.map_path,
            options_key=self.options_key,
            loop_count=loop_count,
            waypoint_index=waypoint_index,
            stamp_s=max(0.0, stamp_s),
            revisit=snapshot,
        )
        return self.save(state)

    # --- the plan cache -----------------------------------------------------------------
    def in_state_dir(self, path: str | Path) -> bool:
        return Path(path).resolve().is_relative_to(self.state_dir.resolve())

    def save_plan(self, active: ActivePlan) -> bool:
        """Write the plan as ``planner.plan_io`` JSON plus the ``daemon`` section, and keep a
        copy of its map in the state dir (``LAST_GOOD_MAP``) unless the map lives there."""
        from fare_patrol.planner.map_io import save_map
        from fare_patrol.planner.plan_io import plan_to_json

        try:
            copy = Path(active.map_path)
            if not self.in_state_dir(copy):
                copy = save_map(active.grid, self.state_dir / LAST_GOOD_MAP)
            data = plan_to_json(active.plan, active.map_path)
            data["daemon"] = {
                "plan_id": active.plan_id,
                "map_sha256": active.map_sha256,
                "image_sha256": image_sha256(active.map_path),
                "content_digest": active.content_digest,
                "map_path": active.map_path,
                "map_copy": str(copy),
                "map_copy_digest": map_digest(copy),
                "options_key": self.options_key,
            }
            atomic_write(self.state_dir / PLAN_CACHE, json.dumps(data).encode())
        except (OSError, TypeError, ValueError) as error:
            self.save_errors += 1
            self.problem = f"saving the plan cache in {self.state_dir} failed: {error}"
            log.warning("%s", self.problem)
            return False
        return True

    def _cache(self) -> tuple[PlanFile, dict[str, Any]] | None:
        """The cache file and its ``daemon`` section, when it exists and fits the options."""
        from fare_patrol.planner.plan_io import read_plan

        path = self.state_dir / PLAN_CACHE
        if not path.is_file():
            return None
        plan_file = read_plan(path)
        extra = plan_file.data.get("daemon")
        if not isinstance(extra, dict) or not extra.get("plan_id"):
            return None
        if extra.get("options_key") != self.options_key:
            return None
        return plan_file, extra

    def load_plan(self, persisted: PersistedState | None, map_path: Path) -> ActivePlan | None:
        """The cached plan of the last run, if it still fits (see the module docstring).

        The map is loaded again from its file and must have the sha256 recorded with the
        plan, so a cache never stands for another map. Without a usable ``state.json`` the
        cache is still used (the loop count restarts); with one, it must be of its plan.
        """
        try:
            cache = self._cache()
            if cache is None:
                return None
            plan_file, extra = cache
            if persisted is not None and extra["plan_id"] != persisted.plan_id:
                return None
            cached_map = Path(str(extra.get("map_path", "")))
            if cached_map != map_path and not self.in_state_dir(cached_map):
                return None
            digest = map_digest(cached_map)
            if not digest or digest != extra.get("content_digest"):
                return None
            return self._active(plan_file, extra, cached_map, str(extra.get("image_sha256")))
        except Exception as error:  # noqa: BLE001 - a damaged cache is ignored: plan afresh
            log.info("plan cache not used: %s", _one_line(str(error)))
            return None

    def load_last_good(self) -> ActivePlan | None:
        """The cached plan on the copy of its map kept in the state dir: what a daemon whose
        map file became unreadable patrols instead of crash-looping (it still watches the
        file and replans once it is fixed)."""
        try:
            cache = self._cache()
            if cache is None:
                return None
            plan_file, extra = cache
            copy = Path(str(extra.get("map_copy", "")))
            digest = map_digest(copy)
            if not digest or digest != extra.get("map_copy_digest"):
                return None
            active = self._active(plan_file, extra, copy, image_sha256(copy))
        except Exception as error:  # noqa: BLE001 - no usable copy: the caller reports the map
            log.info("last good map not used: %s", _one_line(str(error)))
            return None
        if active is None:
            return None
        watched = str(extra.get("map_path", active.map_path))
        return replace(active, map_path=watched, content_digest="")

    def _active(
        self, plan_file: PlanFile, extra: dict[str, Any], map_file: Path, image_digest: str
    ) -> ActivePlan | None:
        """The cached plan on the map loaded from ``map_file`` (whose image must hash to
        ``image_digest`` and whose size must be the plan's), else ``None``."""
        from fare_patrol.planner.map_io import load_map
        from fare_patrol.planner.plan_io import plan_from_file

        grid = load_map(map_file)
        if not grid.sha256 or grid.sha256 != image_digest:
            return None
        map_info = plan_file.data.get("map", {})
        if (map_info.get("rows"), map_info.get("cols")) != grid.shape:
            return None
        plan = plan_from_file(plan_file, grid)
        return ActivePlan(
            str(extra["plan_id"]),
            plan,
            grid,
            str(extra.get("map_sha256", "")),
            map_digest(map_file),
            str(map_file),
            WarmNearest(GeodesicNearest(plan)),
        )
