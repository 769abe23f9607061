"""Frozen data passed between the planner stages, and the options object of ``plan_patrol``.

Every stage is a pure function of these values (see ``planner/pipeline.py``). Arrays held
here are read-only. Fields may be added; existing names are a contract read by the daemon,
the simulator, the report and ``plan.json``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Literal

import numpy as np
from numpy.typing import NDArray

from fare_patrol.planner.grid import Cell, OccupancyGrid, Pose

if TYPE_CHECKING:
    from fare_patrol.planner.zones import ZonePlan

Strategy = Literal["lattice", "frontier"]
FrontierStop = Literal["coverage", "paper"]


@dataclass(frozen=True, slots=True)
class SensorModel:
    """A camera footprint: a circular sector of ``range_m`` and ``fov_rad`` centred on the yaw."""

    fov_rad: float = math.radians(90.0)
    range_m: float = 5.0

    @classmethod
    def from_degrees(cls, fov_deg: float, range_m: float) -> SensorModel:
        return cls(math.radians(fov_deg), range_m)


@dataclass(frozen=True, slots=True)
class RobotModel:
    """Footprint radius and the speeds the revisit time is computed with (paper: 0.3, 0.52)."""

    radius_m: float = 0.15
    v_lin_mps: float = 0.3
    v_ang_radps: float = 0.52


@dataclass(frozen=True, slots=True)
class PlanOptions:
    """Everything ``plan_patrol`` needs besides the map; set from the CLI or the daemon config.

    ``coverage_target`` is a fraction in (0, 1]. ``heading_step_deg`` is the resolution of the
    heading search for candidate poses. ``time_budget_s`` bounds the ordering search (the
    plan is still returned, with the best order found so far). ``start`` of ``None`` means
    "the free cell of largest clearance in the largest free component". ``frontier_stop``
    chooses when the ``frontier`` strategy stops: ``"coverage"`` (default) once the exact
    coverage reaches ``coverage_target`` (or no pose adds a worthwhile gain), ``"paper"`` by
    the paper's rules on ``frontier_area_min_fraction`` and ``frontier_gain_eps``.
    ``refine_ruins`` is how many ruins the lattice selection's refinement tries (0: none;
    ``docs/selection.md``, *Refinement*).
    """

    sensor: SensorModel = SensorModel()
    robot: RobotModel = RobotModel()
    strategy: Strategy = "lattice"
    coverage_target: float = 0.95
    seed: int = 0
    start: Pose | None = None
    heading_step_deg: float = 15.0
    time_budget_s: float = 1.0
    # frontier strategy stopping rules (paper Step 3)
    frontier_area_min_fraction: float = 0.95
    frontier_gain_eps: float = 0.005
    # GRASP
    grasp_alpha: float = 0.3
    grasp_iterations: int = 32
    # frontier: "coverage" stops at coverage_target (like lattice); "paper" at the paper's
    # rules (A_total > frontier_area_min_fraction or dA/A < frontier_gain_eps)
    frontier_stop: FrontierStop = "coverage"
    # lattice: ruin-and-recreate refinement of the selection on the loop time (0: off)
    refine_ruins: int = 20


@dataclass(frozen=True, slots=True, eq=False)
class FreeSpace:
    """The navigable part of a map for one robot radius and start.

    ``traversable``: free cells farther than the robot radius from any non-free cell.
    ``reachable``: the 8-connected component of ``traversable`` containing ``start``.
    ``floor``: free cells (before inflation) of the free component the start lies in; the
    denominator of coverage. ``clearance_m``: distance of each cell to the nearest non-free
    cell. All arrays are read-only and shaped like the grid.
    """

    grid: OccupancyGrid
    robot_radius_m: float
    start: Cell
    traversable: NDArray[np.bool_]
    reachable: NDArray[np.bool_]
    floor: NDArray[np.bool_]
    clearance_m: NDArray[np.float32]


@dataclass(frozen=True, slots=True)
class Waypoint:
    """A patrol stop: where the robot stands and where the camera looks (map frame)."""

    x_m: float
    y_m: float
    yaw_rad: float

    @property
    def pose(self) -> Pose:
        return Pose(self.x_m, self.y_m, self.yaw_rad)


@dataclass(frozen=True, slots=True)
class ZoneMetrics:
    """The revisit figures of one zone of a loop (``docs/zones.md``, ``planner/zone_metrics.py``).

    Over the zone's floor cells (``floor_cells``) that the loop sees (``seen_cells``):
    ``worst_revisit_s`` and ``mean_revisit_s`` of the per-place revisit period (the metrics'
    rule, ``docs/metrics.md``). With a deadline: ``lateness = worst / deadline`` and
    ``miss_s = max(0, worst - deadline)``; without: ``None`` and 0. ``sightings_per_cycle``
    counts the loop's waypoints that see part of the zone.
    """

    name: str
    revisit_deadline_s: float | None
    weight: float
    floor_cells: int
    seen_cells: int
    worst_revisit_s: float
    mean_revisit_s: float
    lateness: float | None
    miss_s: float
    sightings_per_cycle: int

    @property
    def coverage(self) -> float:
        return self.seen_cells / self.floor_cells if self.floor_cells else 0.0


@dataclass(frozen=True, slots=True)
class PlanMetrics:
    """The figures of one closed loop; defined once in ``docs/metrics.md``.

    ``revisit_time_s = length_m / v_lin + rotation_rad / v_ang``. ``coverage`` is a
    fraction of ``FreeSpace.floor``. ``leg_lengths_m[i]`` and ``leg_times_s[i]`` are for
    the leg from waypoint ``i`` to ``i + 1`` (the last one closes the loop) and
    ``leg_times_s`` includes the rotation at the arrival waypoint.
    """

    waypoint_count: int
    length_m: float
    rotation_rad: float
    revisit_time_s: float
    coverage: float
    seen_cells: int
    floor_cells: int
    compute_time_s: float
    leg_lengths_m: tuple[float, ...] = ()
    leg_times_s: tuple[float, ...] = ()
    max_cell_revisit_s: float = 0.0
    mean_cell_revisit_s: float = 0.0
    # informative: the smoothed (driven) path's own length and along-path turning
    driven_length_m: float = 0.0
    path_turning_rad: float = 0.0
    # per zone (plans made with zones only; docs/zones.md)
    zones: tuple[ZoneMetrics, ...] = ()


@dataclass(frozen=True, slots=True)
class PlanWarning:
    """Something about the input that makes a plan mislead, though it is right by the rules.

    ``kind`` is stable for code to match (``"see_through_unknown"``: walls that look greyed
    into unknown, docs/maps.md); ``message`` is one line naming the file and what to do.
    """

    kind: str
    message: str


@dataclass(frozen=True, slots=True, eq=False)
class PatrolPlan:
    """A closed patrol loop: waypoints in visiting order and the drivable path through them.

    ``path_m`` is an ``(N, 2)`` array of map-frame points, closed (first == last).
    ``waypoint_path_index[i]`` is the index in ``path_m`` where waypoint ``i`` is reached.
    ``seen`` is the boolean mask of cells the waypoints see (read-only). ``zones``: the
    zones the plan was made for and which waypoints repeat a stop (``None``: no zones).
    ``warnings``: what about the input makes the plan mislead (``PlanWarning``); ``notes``
    are how the stages went.
    """

    grid: OccupancyGrid
    options: PlanOptions
    start: Pose
    waypoints: tuple[Waypoint, ...]
    path_m: NDArray[np.float64]
    waypoint_path_index: tuple[int, ...]
    seen: NDArray[np.bool_]
    metrics: PlanMetrics
    notes: tuple[str, ...] = field(default=())
    zones: ZonePlan | None = None
    warnings: tuple[PlanWarning, ...] = field(default=())


@dataclass(frozen=True, slots=True)
class Viewpoint:
    """A selected camera pose. ``yaw_rad`` is in the map frame.

    ``gain_cells`` is the number of floor cells it added when greedily selected.
    ``heading_options`` are alternative yaws (map frame, including ``yaw_rad``) that the
    ordering stage may choose instead to save rotation: swapping any one of them in keeps the
    selection's coverage at or above the target (see ``planner/selection.py``).
    """

    cell: Cell
    yaw_rad: float
    gain_cells: int
    heading_options: tuple[float, ...] = ()


@dataclass(frozen=True, slots=True, eq=False)
class Selection:
    """The output of waypoint selection: viewpoints (unordered) and what they see together.

    ``initial_order``: a loop the selection already knows (indices into ``viewpoints``, a
    permutation), e.g. the lane sweep with the gap fills inserted where they were cheapest;
    the ordering stage uses it as one of its constructions. ``None``: no suggestion.
    """

    viewpoints: tuple[Viewpoint, ...]
    seen: NDArray[np.bool_]
    coverage: float
    strategy: Strategy
    stop_reason: str
    initial_order: tuple[int, ...] | None = None
