"""The daemon's configuration: pydantic models loaded from one YAML file.

``load_config(path) -> DaemonConfig`` validates the whole file (unknown keys are errors, so a
typo never silently falls back to a default) and resolves relative paths (``map``,
``zones``, ``state_dir``, ``logging.mcap_dir``, ``zenoh.file``) against the folder of the
config file.
Every problem is a ``ConfigError`` whose message is ONE line naming the file, the dotted field
and what is wrong, e.g. ``configs/robot.yaml: failure.retries: Input should be greater than
or equal to 0``. Every field, its default and unit is documented in ``docs/config.md``.

Time units: fields that pace the patrol (goal timeouts, bridge silence) are seconds of
*bridge* time (sim time when the simulator drives at a time scale); fields named
``*_interval_s`` pace periodic jobs and are wall-clock seconds.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Annotated, Any, Literal

import yaml
from pydantic import (
    BaseModel,
    ConfigDict,
    Field,
    ValidationError,
    field_validator,
    model_validator,
)

from fare_patrol.daemon.protocol import MAX_MAP_UPLOAD_BYTES, ROBOT_ID_PATTERN
from fare_patrol.planner.types import PlanOptions, RobotModel, SensorModel

Positive = Annotated[float, Field(gt=0.0, allow_inf_nan=False)]
NonNegative = Annotated[float, Field(ge=0.0, allow_inf_nan=False)]


class ConfigError(Exception):
    """An invalid config file; ``str(error)`` is one line: ``<file>: <field>: <problem>``."""

    def __init__(self, path: str, field: str, problem: str) -> None:
        self.path = path
        self.field = field
        self.problem = " ".join(problem.split())
        super().__init__(f"{path}: {field}: {self.problem}")


class _Section(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)


class SensorConfig(_Section):
    """The camera footprint: a sector of ``fov_deg`` [deg] and ``range_m`` [m]."""

    fov_deg: Annotated[float, Field(gt=0.0, le=360.0)] = 90.0
    range_m: Positive = 5.0


class RobotConfig(_Section):
    """Footprint radius [m] and the speeds the planned revisit time is computed with."""

    radius_m: Positive = 0.15
    v_lin_mps: Positive = 0.3
    v_ang_radps: Positive = 0.52


class PlannerConfig(_Section):
    """``planner.types.PlanOptions`` fields settable from the config."""

    strategy: Literal["lattice", "frontier"] = "lattice"
    frontier_stop: Literal["coverage", "paper"] = "coverage"
    coverage_target: Annotated[float, Field(gt=0.0, le=1.0)] = 0.95
    seed: Annotated[int, Field(ge=0)] = 0
    heading_step_deg: Annotated[float, Field(gt=0.0, le=180.0)] = 15.0
    time_budget_s: Positive = 1.0
    refine_ruins: Annotated[int, Field(ge=0)] = 20


class ZenohConfig(_Section):
    """The Zenoh session (``daemon.zenoh_config.ZenohSettings``); loopback-only unless allowed.

    ``file`` is a native json5 Zenoh config; the other fields override it.
    """

    file: Path | None = None
    mode: Literal["peer", "client", "router"] | None = None
    listen: list[str] | None = None
    connect: list[str] | None = None
    lease_ms: Annotated[int, Field(ge=100)] = 2000
    scouting_delay_ms: Annotated[int, Field(ge=0)] | None = None
    allow_remote: bool = False
    options: dict[str, Any] = Field(default_factory=dict)


class PatrolConfig(_Section):
    """How goals are sent: the tolerances the bridge must reach. ``arrival_from_pose``: a pose
    within both tolerances of the goal counts as reached before (or without) its status."""

    xy_tolerance_m: Positive = 0.10
    yaw_tolerance_rad: Positive = 0.10
    arrival_from_pose: bool = True


class RevisitConfig(_Section):
    """Overdue rule: a waypoint is overdue when idle longer than ``deadline_factor`` x the
    planned loop (revisit) time; checked every ``check_interval_s`` [wall s]. A zone with a
    deadline is overdue when its ``zone_quantile`` quantile of cell idleness is over the
    zone's deadline (``zone_alerts``: raise ``zone_overdue`` alerts; the figures are reported
    either way)."""

    deadline_factor: Annotated[float, Field(ge=1.0, allow_inf_nan=False)] = 1.5
    check_interval_s: Positive = 1.0
    zone_alerts: bool = True
    zone_quantile: Annotated[float, Field(ge=0.5, le=1.0, allow_inf_nan=False)] = 0.95


class FailureConfig(_Section):
    """Goal failures: timeout = ``goal_timeout_factor`` x planned leg time
    + ``goal_timeout_slack_s`` [bridge s]; a failed or timed-out goal is resent
    ``retries`` times, then skipped (``skip``) or retried forever (``skip: false``).

    Delivery: a goal with no status after ``ack_timeout_s`` [bridge s] and
    ``ack_timeout_wall_s`` [wall s] (or a robot standing at its goal that long without a final
    status) is re-sent with the same goal id, at most ``max_resends`` times per goal."""

    goal_timeout_factor: Annotated[float, Field(ge=1.0, allow_inf_nan=False)] = 3.0
    goal_timeout_slack_s: NonNegative = 10.0
    retries: Annotated[int, Field(ge=0, le=100)] = 2
    skip: bool = True
    ack_timeout_s: Positive = 2.0
    ack_timeout_wall_s: NonNegative = 0.1
    max_resends: Annotated[int, Field(ge=0, le=100)] = 3


def _ros_name(value: str) -> str:
    """A ROS name (relative ``amcl_pose`` or absolute ``/clock``), checked."""
    from fare_patrol.daemon.protocol.ros2.keys import Ros2NameError, resolve_name

    try:
        resolve_name("/", value)
    except Ros2NameError as error:
        raise ValueError(str(error)) from None
    return value


def _ros_namespace(value: str) -> str:
    """A ROS namespace (``/`` or ``/bot1``), checked."""
    from fare_patrol.daemon.protocol.ros2.keys import Ros2NameError, resolve_name

    try:
        resolve_name(value, "x")
    except Ros2NameError as error:
        raise ValueError(str(error)) from None
    return value


FrameId = Annotated[str, Field(min_length=1, max_length=128, pattern=r"^[A-Za-z0-9_/\-.]+$")]


class Nav2BridgeConfig(_Section):
    """The ``nav2`` motion bridge (``daemon.bridges.nav2``): NavigateToPose over Zenoh.

    Topic and action names are ROS names resolved under ``namespace`` (relative) or used as
    they are (absolute, e.g. ``/clock``). Timeouts of requests and backoffs are wall seconds;
    pose rates and skews are bridge seconds (ROS time). See docs/nav2.md and docs/config.md.
    """

    flavour: Literal["ros2dds", "rmw_zenoh"] = "ros2dds"
    namespace: str = "/"
    bridge_namespace: str = "/"
    domain_id: Annotated[int, Field(ge=0, le=232)] = 0
    distro: Literal["humble", "jazzy", "kilted"] = "jazzy"
    action: str = "navigate_to_pose"
    frame_id: FrameId = "map"
    base_frame: FrameId = "base_link"
    odom_frame: FrameId = "odom"
    pose_source: Literal["amcl_pose", "tf", "feedback"] = "amcl_pose"
    amcl_topic: str = "amcl_pose"
    tf_topic: str = "tf"
    map_topic: str | None = None
    clock_topic: str = "/clock"
    behavior_tree: Annotated[str, Field(max_length=4096)] = ""
    use_sim_time: bool = False
    send_timeout_s: Positive = 5.0
    result_wait_s: Positive = 60.0
    cancel_timeout_s: Positive = 5.0
    retry_initial_s: Positive = 0.5
    retry_max_s: Positive = 10.0
    feedback_max_hz: NonNegative = 20.0
    pose_rate_hz: Annotated[float, Field(gt=0.0, le=200.0, allow_inf_nan=False)] = 10.0
    pose_hold_s: Positive = 1.0
    tf_stale_s: Positive = 2.0
    max_clock_skew_s: Positive = 1.0
    max_map_cells: Annotated[int, Field(ge=1, le=100_000_000)] = 25_000_000
    map_wait_s: NonNegative = 30.0

    @field_validator("action", "amcl_topic", "tf_topic", "map_topic", "clock_topic")
    @classmethod
    def _names(cls, value: str | None) -> str | None:
        return None if value is None else _ros_name(value)

    @field_validator("namespace", "bridge_namespace")
    @classmethod
    def _namespaces(cls, value: str) -> str:
        return _ros_namespace(value)

    def wire(self) -> Any:
        """The deployment's keys and tokens (``daemon.protocol.ros2.Nav2Wire``)."""
        from fare_patrol.daemon.protocol.ros2 import Distro, Flavour, Nav2Wire

        return Nav2Wire(
            Flavour(self.flavour),
            Distro(self.distro),
            self.namespace,
            self.action,
            self.domain_id,
            self.bridge_namespace,
        )

    @model_validator(mode="after")
    def _backoff(self) -> Nav2BridgeConfig:
        if self.retry_max_s < self.retry_initial_s:
            raise ValueError("retry_max_s must be >= retry_initial_s")
        return self


_NAV2_FIELDS = frozenset(Nav2BridgeConfig.model_fields)


class BridgeConfig(_Section):
    """Which motion bridge (``kind``: ``fare``, the project's JSON protocol, or ``nav2``, a
    Nav2 robot over Zenoh with its settings in ``nav2``), and bridge loss: no pose for
    ``lost_after_s`` [bridge s] (and at least ``lost_after_wall_s`` [wall s], so a fast sim's
    jitter is no outage), or the liveliness token gone and no pose for
    ``presence_grace_wall_s`` [wall s] (a starved process may miss its lease while its poses
    still flow). ``use_bridge_clock`` (fare) / ``nav2.use_sim_time`` (nav2): follow the
    bridge's clock instead of the wall clock."""

    kind: Literal["fare", "nav2"] = "fare"
    lost_after_s: Positive = 5.0
    lost_after_wall_s: NonNegative = 0.5
    presence_grace_wall_s: NonNegative = 0.25
    use_bridge_clock: bool = True
    nav2: Nav2BridgeConfig = Nav2BridgeConfig()

    @model_validator(mode="before")
    @classmethod
    def _flat_nav2_keys(cls, data: Any) -> Any:
        if isinstance(data, dict):
            for key in data:
                if key in _NAV2_FIELDS and key not in cls.model_fields:
                    raise ValueError(
                        f"{key!r} belongs under bridge.nav2 (bridge: {{kind: nav2, nav2: "
                        f"{{{key}: ...}}}})"
                    )
        return data

    @model_validator(mode="after")
    def _kind_fields(self) -> BridgeConfig:
        if self.kind == "fare" and self.nav2 != Nav2BridgeConfig():
            raise ValueError("nav2 settings are given but kind is 'fare' (set kind: nav2)")
        if self.kind == "nav2" and not self.use_bridge_clock:
            raise ValueError(
                "use_bridge_clock is for kind 'fare'; with kind 'nav2' set nav2.use_sim_time"
            )
        return self

    @property
    def follows_bridge_clock(self) -> bool:
        """Whether the daemon follows the bridge's clock (fare: ``use_bridge_clock``; nav2:
        ROS ``/clock`` when ``nav2.use_sim_time``) rather than the wall clock."""
        return self.nav2.use_sim_time if self.kind == "nav2" else self.use_bridge_clock


class LoggingConfig(_Section):
    """MCAP recording (``daemon.recorder.Recorder``)."""

    enabled: bool = True
    mcap_dir: Path = Path("logs")
    rotate_mb: Positive = 256.0
    rotate_s: Positive = 3600.0
    flush_interval_s: Positive = 1.0


class RemoteCommandsConfig(_Section):
    """Pause/resume/replan queryables and map uploads; off unless enabled (use Zenoh ACLs)."""

    enabled: bool = False
    max_map_bytes: Annotated[int, Field(gt=0, le=MAX_MAP_UPLOAD_BYTES * 4)] = MAX_MAP_UPLOAD_BYTES


class DaemonConfig(_Section):
    """The whole daemon config; ``source`` is the file it came from (set by ``load_config``)."""

    robot_id: Annotated[str, Field(pattern=ROBOT_ID_PATTERN)]
    map: Path
    zones: Path | None = None
    sensor: SensorConfig = SensorConfig()
    robot: RobotConfig = RobotConfig()
    planner: PlannerConfig = PlannerConfig()
    zenoh: ZenohConfig = ZenohConfig()
    patrol: PatrolConfig = PatrolConfig()
    revisit: RevisitConfig = RevisitConfig()
    failure: FailureConfig = FailureConfig()
    bridge: BridgeConfig = BridgeConfig()
    logging: LoggingConfig = LoggingConfig()
    remote_commands: RemoteCommandsConfig = RemoteCommandsConfig()
    state_dir: Path = Path("state")
    map_watch_interval_s: Positive = 2.0
    status_interval_s: Positive = 1.0
    tick_interval_s: Annotated[float, Field(gt=0.0, le=1.0, allow_inf_nan=False)] = 0.05
    stop_timeout_s: Positive = 10.0
    source: str = "<memory>"

    @field_validator("map")
    @classmethod
    def _map_is_yaml(cls, value: Path) -> Path:
        if value.suffix.lower() not in (".yaml", ".yml"):
            raise ValueError(f"{value} is not a map_server YAML file (.yaml)")
        return value

    @field_validator("zones")
    @classmethod
    def _zones_is_yaml(cls, value: Path | None) -> Path | None:
        if value is not None and value.suffix.lower() not in (".yaml", ".yml"):
            raise ValueError(f"{value} is not a zones YAML file (.yaml)")
        return value

    def plan_options(self) -> PlanOptions:
        """The planner options this config asks for."""
        return PlanOptions(
            sensor=SensorModel(math.radians(self.sensor.fov_deg), self.sensor.range_m),
            robot=RobotModel(self.robot.radius_m, self.robot.v_lin_mps, self.robot.v_ang_radps),
            strategy=self.planner.strategy,
            frontier_stop=self.planner.frontier_stop,
            coverage_target=self.planner.coverage_target,
            seed=self.planner.seed,
            heading_step_deg=self.planner.heading_step_deg,
            time_budget_s=self.planner.time_budget_s,
            refine_ruins=self.planner.refine_ruins,
        )

    def zenoh_settings(self) -> Any:
        """``daemon.zenoh_config.ZenohSettings`` of the ``zenoh`` section."""
        from fare_patrol.daemon.bus.zenoh_config import ZenohSettings

        section = self.zenoh
        return ZenohSettings(
            file=str(section.file) if section.file is not None else None,
            mode=section.mode,
            listen=tuple(section.listen) if section.listen is not None else None,
            connect=tuple(section.connect) if section.connect is not None else None,
            lease_ms=section.lease_ms,
            scouting_delay_ms=section.scouting_delay_ms,
            allow_remote=section.allow_remote,
            options={**section.options, **self._downsampling(section.options)},
        )

    def _downsampling(self, options: dict[str, Any]) -> dict[str, Any]:
        """The session's ingress downsampling of Nav2 feedback (``bridge.nav2.feedback_max_hz``,
        wall Hz): messages beyond the rate are dropped by Zenoh before they cost Python time.
        Added to any ``downsampling`` rules the ``zenoh.options`` give."""
        nav2 = self.bridge.nav2
        if self.bridge.kind != "nav2" or nav2.feedback_max_hz <= 0.0:
            return {}
        rule = {
            "flows": ["ingress"],
            "messages": ["put"],
            "rules": [{"key_expr": nav2.wire().feedback.key, "freq": nav2.feedback_max_hz}],
        }
        return {"downsampling": [*options.get("downsampling", []), rule]}


def _resolve(base: Path, value: Path) -> Path:
    return value if value.is_absolute() else (base / value)


def _dotted(loc: tuple[int | str, ...]) -> str:
    parts = [str(part) for part in loc]
    return ".".join(parts) or "<top level>"


def config_from_mapping(
    data: object, source: str = "<memory>", base: Path | None = None
) -> DaemonConfig:
    """Validate an already-parsed YAML mapping; relative paths are resolved against ``base``."""
    if not isinstance(data, dict):
        kind = "empty" if data is None else type(data).__name__
        raise ConfigError(source, "<top level>", f"expected a mapping of settings, got {kind}")
    if "source" in data:
        raise ConfigError(source, "source", "Extra inputs are not permitted")
    try:
        config = DaemonConfig.model_validate({**data, "source": source})
    except ValidationError as error:
        first = error.errors()[0]
        more = error.error_count() - 1
        suffix = f" (and {more} more problem{'s' if more > 1 else ''})" if more else ""
        raise ConfigError(source, _dotted(first["loc"]), f"{first['msg']}{suffix}") from None
    if base is None:
        return config
    zenoh = config.zenoh
    if zenoh.file is not None:
        zenoh = zenoh.model_copy(update={"file": _resolve(base, zenoh.file)})
    return config.model_copy(
        update={
            "map": _resolve(base, config.map),
            "zones": _resolve(base, config.zones) if config.zones is not None else None,
            "state_dir": _resolve(base, config.state_dir),
            "logging": config.logging.model_copy(
                update={"mcap_dir": _resolve(base, config.logging.mcap_dir)}
            ),
            "zenoh": zenoh,
        }
    )


def load_config(path: str | Path) -> DaemonConfig:
    """Read and validate a YAML config file; raises ``ConfigError`` (one line) on any problem."""
    file_path = Path(path)
    source = str(path)
    try:
        text = file_path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise ConfigError(source, "<file>", "not found") from None
    except (OSError, UnicodeDecodeError) as error:
        raise ConfigError(source, "<file>", f"unreadable: {error}") from None
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as error:
        mark = getattr(error, "problem_mark", None)
        where = f"line {mark.line + 1}" if mark is not None else "<yaml>"
        problem = getattr(error, "problem", None) or str(error)
        raise ConfigError(source, where, f"invalid YAML: {problem}") from None
    return config_from_mapping(data, source, file_path.resolve().parent)
