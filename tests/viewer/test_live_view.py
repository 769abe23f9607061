"""The live view in a real viewer: ``fare-patrol monitor --foxglove`` (a child process) fed by
a running rig over Zenoh, Lichtblick connected with its Foxglove WebSocket data source and
configs/foxglove-layout.json; the robot is seen moving, a screenshot is left, and SIGTERM stops
the server with exit code 0."""

from __future__ import annotations

import re
import signal
import subprocess
import sys
import threading
from pathlib import Path

import pytest

from tests.helpers.maps import BUNDLED_MAP, ROOT
from tests.helpers.rig import make_rig
from tests.helpers.viewer import RangeServer, Viewer, artifact_dir, copy_into

pytestmark = [pytest.mark.integration, pytest.mark.slow]

LAYOUT = ROOT / "configs" / "foxglove-layout.json"
STATUS_PANEL = "RawMessages!farestatus"
LIVE_TOPICS = (
    "/map",
    "/robot/pose",
    "/tf",
    "/plan/path",
    "/plan/waypoints",
    "/robot/fov",
    "/patrol/status",
    "fare/demo/bridge/pose",
    "fare/demo/patrol/plan",
)


def start_live(endpoint: str) -> tuple[subprocess.Popen[str], str]:
    """``fare-patrol monitor --foxglove 127.0.0.1:0`` connected to ``endpoint``; its URL."""
    process = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "fare_patrol.daemon.cli",
            "monitor",
            "--foxglove",
            "127.0.0.1:0",
            "--connect",
            endpoint,
            "--robot-id",
            "demo",
            "--map",
            str(BUNDLED_MAP),
            "--timeout-s",
            "240",
        ],
        cwd=ROOT,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )
    found: list[str] = []
    ready = threading.Event()

    def read() -> None:
        assert process.stdout is not None
        with process.stdout:  # closed at the child's exit
            for line in process.stdout:
                match = re.search(r"foxglove: (ws://127\.0\.0\.1:\d+)", line)
                if match and not found:
                    found.append(match.group(1))
                    ready.set()
        ready.set()

    threading.Thread(target=read, daemon=True).start()
    if not ready.wait(60.0) or not found:
        process.kill()
        pytest.fail("the live view did not print its URL")
    return process, found[0]


def pose_text(viewer: Viewer) -> str:
    """The robot pose as the status panel shows it, once switched to /robot/pose."""
    text = viewer.text_of(STATUS_PANEL)
    numbers = re.findall(r"\b[xy]\s+(-?\d+\.\d+)", text)
    return " ".join(numbers[:2])


def test_the_live_view_shows_the_robot_moving(
    tmp_path: Path, viewer_web: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    rig = make_rig(tmp_path, BUNDLED_MAP, {"sensor": {"range_m": 5.0}}, time_scale=20.0)
    rig.start()
    process: subprocess.Popen[str] | None = None
    try:
        assert rig.wait(lambda: len(rig.observed.poses) > 10, 60.0)
        process, url = start_live(rig.endpoint)
        copy_into(tmp_path / "served", LAYOUT)
        shots = artifact_dir("viewer-live")
        with (
            RangeServer({"/data/": tmp_path / "served", "/": viewer_web}) as server,
            Viewer(server.url("/")) as viewer,
        ):
            viewer.open_websocket(url, server.url(f"/data/{LAYOUT.name}"))
            viewer.wait_ready(LIVE_TOPICS)
            assert viewer.alerts() == []
            viewer.set_panel_path(STATUS_PANEL, "/robot/pose.pose.position")
            first = viewer.wait_text(lambda: pose_text(viewer), 30.0)
            moved = viewer.wait_text(
                lambda: pose_text(viewer) if pose_text(viewer) != first else "", 30.0
            )
            assert moved != first, "the robot pose did not change in the viewer"
            shot = viewer.screenshot(shots / "live.png")
        with capsys.disabled():
            print(f"\nlive view: pose {first!r} then {moved!r}; screenshot: {shot}")
    finally:
        if process is not None and process.poll() is None:
            process.send_signal(signal.SIGTERM)
            try:
                code = process.wait(timeout=15.0)
            except subprocess.TimeoutExpired:
                process.kill()
                raise
            assert code == 0, f"monitor --foxglove exited {code} on SIGTERM"
        rig.close()
