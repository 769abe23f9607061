"""Acceptance: a demo's MCAP opened in a real Foxglove-compatible viewer (Lichtblick 1.28.1
web, headless Chromium) with configs/foxglove-layout.json: no topic alert, every picture offered
by the 3D panel, and a screenshot left for a person to look at.

The demo is the DemoRig on the bundled map (the layout's camera frames it) at 40x: a few
goals, a bridge restart (the daemon's time line must stay monotonic, and the viewer plays
by log time), then the viewer.
"""

from __future__ import annotations

import time
from pathlib import Path

import pytest

from fare_patrol.daemon.recording.logread import LogRecord, read_all
from tests.helpers.maps import BUNDLED_MAP, ROOT
from tests.helpers.rig import make_rig
from tests.helpers.viewer import RangeServer, Viewer, artifact_dir, copy_into

pytestmark = [pytest.mark.integration, pytest.mark.slow]

LAYOUT = ROOT / "configs" / "foxglove-layout.json"
PICTURES = (
    "/map",
    "/plan/path",
    "/plan/waypoints",
    "/robot/pose",
    "/revisit/idleness",
    "/robot/fov",
    "/patrol/goal",
    "/patrol/alerts",
)
"""What the 3D panel must offer to draw: map, plan path, waypoints with FoV wedges, the
robot pose, the idleness heat map, the camera FoV, the goal and the alert annotations."""


DEMO_SENSOR = {"sensor": {"range_m": 5.0, "fov_deg": 90.0}}
"""The demo's camera (configs/default.yaml): about a hundred waypoints on the bundled map."""


def run_demo(directory: Path) -> tuple[Path, float]:
    """A short demo on the bundled map with one bridge restart: its one MCAP file and the
    wall time the patrol ran [s]."""
    rig = make_rig(directory, BUNDLED_MAP, DEMO_SENSOR, time_scale=40.0)
    rig.start()
    started = time.monotonic()
    try:
        reached = lambda: len(rig.observed.kinds("goal_reached"))  # noqa: E731
        assert rig.wait(lambda: reached() >= 4 and rig.observed.revisit is not None, 90.0)
        rig.kill_bridge()
        assert rig.wait(lambda: "bridge_lost" in rig.service.active_alerts, 30.0)
        lost_at = rig.service.now_s()  # 20 s of outage on the daemon's clock, to look at
        assert rig.wait(lambda: rig.service.now_s() > lost_at + 20.0, 30.0)
        before = reached()
        rig.start_bridge()
        assert rig.wait(lambda: reached() >= before + 3, 90.0)
    finally:
        wall_s = time.monotonic() - started
        rig.close()
    (path,) = rig.service.recorder.files
    return Path(path), wall_s


def test_a_demo_mcap_loads_without_alerts_and_draws_every_picture(
    tmp_path: Path, viewer_web: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    mcap, wall_s = run_demo(tmp_path / "demo")
    records, result = read_all([mcap])
    assert result.files[0].complete
    log_times = [r.log_time_ns for r in records]
    assert log_times == sorted(log_times), "log_time runs backwards (bridge restart?)"
    # log time is sim time: at 40x the patrol spans many times its wall time (not 1x)
    assert (log_times[-1] - log_times[0]) / 1e9 > 10.0 * wall_s
    data = tmp_path / "served"
    (name,) = copy_into(data, mcap)
    copy_into(data, LAYOUT)
    shots = artifact_dir("viewer-mcap")
    with (
        RangeServer({"/data/": data, "/": viewer_web}) as server,
        Viewer(server.url("/")) as viewer,
    ):
        viewer.open_mcap(server.url(f"/data/{name}"), server.url(f"/data/{LAYOUT.name}"))
        viewer.wait_ready(PICTURES)
        alerts = viewer.alerts()
        assert alerts == [], f"topic alerts in the viewer: {alerts}"
        offered = viewer.panel_topics("3D!farepatrol")
        assert set(PICTURES) <= set(offered), offered
        viewer.seek(0.98)  # near the end: the heat map, the goal
        end_shot = viewer.screenshot(shots / "demo-mcap-end.png")
        viewer.seek(outage_fraction(records))  # the bridge outage: its alert over the robot
        outage_shot = viewer.screenshot(shots / "demo-mcap-bridge-lost.png")
        assert viewer.alerts() == []
    with capsys.disabled():
        print(f"\nviewer screenshots: {end_shot} {outage_shot}")


def outage_fraction(records: list[LogRecord]) -> float:
    """Where on the playback bar the bridge_lost alert was active (a little after raising)."""
    first, last = records[0].log_time_ns, records[-1].log_time_ns
    raised = next(
        r.log_time_ns
        for r in records
        if r.topic.endswith("patrol/alert") and r.json()["kind"] == "bridge_lost"
    )
    return (raised - first) / max(1, last - first) + 0.005
