"""Acceptance: the MCAP of a patrol through the fake Nav2 (rmw_zenoh) opened in the real
viewer (Lichtblick 1.28.1 web, headless Chromium): the decoded Nav2 traffic on ``/nav2/...``
is listed with no topic alert (the viewer rejects a whole channel whose schema it cannot
parse), and a screenshot is left for a person to look at."""

from __future__ import annotations

from pathlib import Path

import pytest

from tests.helpers.maps import ROOT
from tests.helpers.rig import make_nav2_rig
from tests.helpers.viewer import RangeServer, Viewer, artifact_dir, copy_into

pytestmark = [pytest.mark.integration, pytest.mark.slow]

LAYOUT = ROOT / "configs" / "foxglove-layout.json"
NAV2_TOPICS = (
    "/nav2/goal",
    "/nav2/goal_response",
    "/nav2/result",
    "/nav2/status",
    "/nav2/feedback",
    "/nav2/amcl_pose",
    "/nav2/map",
    "/robot/pose",
)


def test_a_nav2_log_loads_without_alerts_and_lists_the_nav2_traffic(
    tmp_path: Path, viewer_web: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    with make_nav2_rig(tmp_path / "run", "nav2-rmw-zenoh") as rig:
        assert rig.wait(lambda: len(rig.observed.kinds("goal_reached")) >= 4, 60.0)
    (mcap,) = rig.service.recorder.files  # type: ignore[union-attr]
    data = tmp_path / "served"
    (name,) = copy_into(data, Path(mcap))
    copy_into(data, LAYOUT)
    with (
        RangeServer({"/data/": data, "/": viewer_web}) as server,
        Viewer(server.url("/")) as viewer,
    ):
        viewer.open_mcap(server.url(f"/data/{name}"), server.url(f"/data/{LAYOUT.name}"))
        topics = viewer.wait_ready(NAV2_TOPICS)
        assert set(NAV2_TOPICS) <= set(topics), topics
        alerts = viewer.alerts()
        assert alerts == [], f"topic alerts in the viewer: {alerts}"
        viewer.seek(0.9)  # the robot under way, not the empty start
        shot = viewer.screenshot(artifact_dir("viewer-nav2") / "nav2-mcap.png")
        assert viewer.alerts() == []
    with capsys.disabled():
        print(f"\nviewer screenshot: {shot}")
