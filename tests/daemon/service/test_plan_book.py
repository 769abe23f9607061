"""daemon.service.plan_book: the warm nearest-waypoint rule never blocks the patrol loop."""

from __future__ import annotations

import threading

from fare_patrol.daemon.service.plan_book import WarmNearest
from fare_patrol.planner.nearest import GeodesicNearest
from fare_patrol.planner.pipeline import plan_patrol
from fare_patrol.planner.types import PlanOptions, SensorModel
from tests.helpers.maps import room_grid
from tests.helpers.zenoh import wait_until


class SlowGraph(GeodesicNearest):
    """A GeodesicNearest whose graph build waits for the test to release it."""

    release = threading.Event()

    def _build(self) -> None:
        assert self.release.wait(30.0)
        super()._build()


def test_answers_are_none_until_the_graph_is_built_then_geodesic() -> None:
    plan = plan_patrol(
        room_grid(), PlanOptions(sensor=SensorModel.from_degrees(90, 2.5), time_budget_s=0.2)
    )
    warm = WarmNearest(SlowGraph(plan))
    w = plan.waypoints[2]
    assert warm(w.x_m, w.y_m) is None and not warm.ready  # the loop is answered at once
    SlowGraph.release.set()
    assert wait_until(lambda: warm.ready, 30.0)
    assert warm(w.x_m, w.y_m) == 2 and warm.on_free_space(w.x_m, w.y_m)
