"""A real Foxglove-compatible viewer for tests: Lichtblick 1.28.1 web in headless Chromium.

``../shared/viewer/lichtblick-web-1.28.1.tgz`` (a production build; see its README) is
extracted at test time into a temporary folder, served with the data over HTTP on
127.0.0.1 by ``RangeServer`` (the viewer's remote-file reader needs HTTP Range requests),
and driven by playwright with Debian's ``/usr/bin/chromium`` (never ``playwright install``).

``require_viewer()`` skips the calling test with a reason when Chromium, playwright or the
viewer build is absent. ``Viewer`` opens a data source (an MCAP over HTTP, or a Foxglove
WebSocket URL) with a layout and reads what a person would: the sidebar's Alerts and
Topics tabs and the topics the 3D panel offers to draw.
"""

from __future__ import annotations

import contextlib
import os
import re
import shutil
import tarfile
import threading
import time
import urllib.parse
from collections.abc import Callable, Collection, Mapping
from functools import partial
from http.server import SimpleHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path
from typing import IO, Any

import pytest

from tests.helpers.maps import ROOT

VIEWER_TGZ = ROOT.parent / "shared" / "viewer" / "lichtblick-web-1.28.1.tgz"
CHROMIUM = Path("/usr/bin/chromium")
CHROMIUM_ARGS = [
    "--no-sandbox",
    "--ignore-gpu-blocklist",
    "--enable-unsafe-swiftshader",
    "--use-angle=swiftshader",
]
READY_TIMEOUT_S = 90.0
"""The app is ready ~20-25 s after the page opens on 2 idle cores; generous for a busy CI."""


def require_viewer() -> None:
    """Skip the test (with the reason) unless Chromium, playwright and the viewer exist."""
    if not VIEWER_TGZ.is_file():
        pytest.skip(f"viewer build {VIEWER_TGZ} not present (../shared is outside the repo)")
    if not CHROMIUM.is_file():
        pytest.skip(f"{CHROMIUM} not installed (apt-get install chromium; .ci/run does it)")
    try:
        import playwright.sync_api  # noqa: F401
    except ImportError:
        pytest.skip("python package playwright not installed (pip install -e '.[test]')")


def extract_viewer(directory: Path) -> Path:
    """Extract the viewer build into ``directory`` (once); returns its web root."""
    root = directory / ".webpack"
    if (root / "index.html").is_file():
        return root
    directory.mkdir(parents=True, exist_ok=True)
    with tarfile.open(VIEWER_TGZ) as archive:
        archive.extractall(directory, filter="data")
    if not (root / "index.html").is_file():
        raise RuntimeError(f"{VIEWER_TGZ} has no .webpack/index.html")
    return root


# --- HTTP with Range ----------------------------------------------------------------------
_RANGE = re.compile(r"bytes=(\d*)-(\d*)$")


class _Handler(SimpleHTTPRequestHandler):
    """Static files from the routed folders, with single-range requests (206) and CORS."""

    routes: Mapping[str, Path] = {}

    def log_message(self, format: str, *args: Any) -> None:
        pass  # quiet test output

    def end_headers(self) -> None:
        self.send_header("Accept-Ranges", "bytes")
        self.send_header("Access-Control-Allow-Origin", "*")
        self.send_header(
            "Access-Control-Expose-Headers", "Accept-Ranges, Content-Range, Content-Length"
        )
        self.send_header("Cache-Control", "no-store")
        super().end_headers()

    def translate_path(self, path: str) -> str:
        clean = urllib.parse.unquote(urllib.parse.urlsplit(path).path)
        for prefix in sorted(self.routes, key=len, reverse=True):
            if clean == prefix.rstrip("/") or clean.startswith(prefix):
                rest = clean[len(prefix) :].lstrip("/")
                base = self.routes[prefix].resolve()
                target = (base / rest).resolve()
                if target != base and base not in target.parents:
                    return str(base / "__outside__")  # no escaping the routed folder
                return str(target)
        return "/__unrouted__"

    def send_head(self) -> Any:
        header = self.headers.get("Range")
        path = Path(self.translate_path(self.path))
        if not header or not path.is_file():
            return super().send_head()
        match = _RANGE.match(header.strip())
        size = path.stat().st_size
        if match is None:
            self.send_error(416)
            return None
        first, last = match.groups()
        if first == "":
            start, end = max(0, size - int(last or 0)), size - 1
        else:
            start, end = int(first), min(int(last) if last else size - 1, size - 1)
        if start > end or start >= size:
            self.send_response(416)
            self.send_header("Content-Range", f"bytes */{size}")
            self.end_headers()
            return None
        handle = path.open("rb")
        handle.seek(start)
        self.send_response(206)
        self.send_header("Content-Type", self.guess_type(str(path)))
        self.send_header("Content-Range", f"bytes {start}-{end}/{size}")
        self.send_header("Content-Length", str(end - start + 1))
        self.end_headers()
        self._remaining = end - start + 1
        return handle

    def copyfile(self, source: IO[bytes], outputfile: Any) -> None:  # type: ignore[override]
        remaining = getattr(self, "_remaining", None)
        if remaining is None:
            super().copyfile(source, outputfile)
            return
        while remaining > 0:
            block = source.read(min(65536, remaining))
            if not block:
                break
            outputfile.write(block)
            remaining -= len(block)
        self._remaining = None


class _QuietServer(ThreadingHTTPServer):
    """A browser closing a connection mid-file is normal: no traceback on stderr."""

    def handle_error(self, request: Any, client_address: Any) -> None:
        pass


class RangeServer:
    """A threaded HTTP server on 127.0.0.1 (free port) serving ``routes`` (URL prefix ->
    folder) with Range support; a context manager."""

    def __init__(self, routes: Mapping[str, Path]) -> None:
        handler = type("RoutedHandler", (_Handler,), {"routes": dict(routes)})
        self._server = _QuietServer(("127.0.0.1", 0), partial(handler))
        self._server.daemon_threads = True
        self.port = int(self._server.server_address[1])
        self._thread = threading.Thread(
            target=self._server.serve_forever, name="viewer-http", daemon=True
        )
        self._thread.start()

    def url(self, path: str = "/") -> str:
        return f"http://127.0.0.1:{self.port}{path}"

    def close(self) -> None:
        self._server.shutdown()
        self._server.server_close()
        self._thread.join(timeout=5.0)

    def __enter__(self) -> RangeServer:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


# --- the viewer -----------------------------------------------------------------------------
def artifact_dir(name: str) -> Path:
    """Where a test leaves screenshots: ``$FARE_TEST_ARTIFACTS`` (or ``out/test-artifacts``)
    under ``name``; the path is printed so a person can look."""
    base = Path(os.environ.get("FARE_TEST_ARTIFACTS", ROOT / "out" / "test-artifacts"))
    path = base / name
    path.mkdir(parents=True, exist_ok=True)
    return path


class Viewer:
    """Headless Chromium with the Lichtblick web app, opened on one data source.

    ``open_mcap(url, layout_url)`` or ``open_websocket(ws_url, layout_url)`` loads the app;
    ``wait_ready()`` waits until the player has topics; ``alerts()``, ``topics()`` and
    ``panel_topics()`` read the sidebar and the 3D panel's settings; ``screenshot(path)``.
    Console errors are kept in ``console``.
    """

    def __init__(self, app_url: str, *, width: int = 1600, height: int = 1000) -> None:
        from playwright.sync_api import sync_playwright

        self.app_url = app_url
        self._manager = sync_playwright()
        self._playwright = self._manager.start()
        try:
            self._browser = self._playwright.chromium.launch(
                executable_path=str(CHROMIUM), args=CHROMIUM_ARGS, headless=True
            )
            self._context = self._browser.new_context(viewport={"width": width, "height": height})
            self.page = self._context.new_page()
        except Exception:
            self._playwright.stop()
            raise
        self.console: list[str] = []
        self.page.on("console", lambda msg: self.console.append(f"{msg.type}: {msg.text}"))

    def _open(self, params: dict[str, str]) -> None:
        query = urllib.parse.urlencode(params)
        self.page.goto(f"{self.app_url}?{query}", wait_until="domcontentloaded")

    def open_mcap(self, mcap_url: str, layout_url: str | None = None) -> None:
        params = {"ds": "remote-file", "ds.url": mcap_url}
        if layout_url:
            params["layoutUrl"] = layout_url
        self._open(params)

    def open_websocket(self, ws_url: str, layout_url: str | None = None) -> None:
        params = {"ds": "foxglove-websocket", "ds.url": ws_url}
        if layout_url:
            params["layoutUrl"] = layout_url
        self._open(params)

    # --- reading the app ------------------------------------------------------------------
    def _sidebar(self, tab: str) -> str:
        """Open the left sidebar's tab (``topics``, ``alerts``, ``panel-settings``); its text."""
        self.page.locator(f"[data-testid={tab}-left]").click()
        self.page.wait_for_timeout(300)
        return str(self.page.locator("[data-testid=sidebar-left]").inner_text())

    def wait_ready(
        self, required: Collection[str] = (), timeout_s: float = READY_TIMEOUT_S
    ) -> list[str]:
        """Wait until the Topics tab lists every ``required`` topic (at least one topic);
        returns the topics listed then."""
        self.page.locator("[data-testid=topics-left]").wait_for(timeout=timeout_s * 1000)
        deadline = time.monotonic() + timeout_s
        topics: list[str] = []
        while time.monotonic() < deadline:
            topics = self.topics()
            if topics and set(required) <= set(topics):
                return topics
            self.page.wait_for_timeout(500)
        missing = sorted(set(required) - set(topics))
        raise TimeoutError(f"viewer not ready after {timeout_s:.0f} s: missing {missing}")

    def topics(self) -> list[str]:
        """The topic names in the sidebar's Topics tab (sorted)."""
        return _topic_names(self._sidebar("topics"))

    def alerts(self) -> list[str]:
        """The lines of the sidebar's Alerts tab (empty when it says there are none)."""
        text = self._sidebar("alerts")
        lines = [line.strip() for line in text.splitlines() if line.strip()]
        body = lines[lines.index("Layouts") + 1 :] if "Layouts" in lines else lines
        return [line for line in body if line != "No alerts found"]

    def panel_topics(self, panel_id: str) -> list[str]:
        """The topics a panel's settings list (the 3D panel: the ones it can draw)."""
        self.page.locator("[data-testid=panel-settings-left]").click()
        header = self.page.locator(f"[data-testid='panel-mouseenter-container {panel_id}'] header")
        header.click()
        self.page.wait_for_timeout(800)
        text = str(self.page.locator("[data-testid=sidebar-left]").inner_text())
        return _topic_names(text)

    def seek(self, fraction: float) -> None:
        """Click the playback bar at ``fraction`` of its length (0..1) and let it draw."""
        slider = self.page.locator("[data-testid=playback-slider]")
        box = slider.bounding_box()
        assert box is not None, "no playback bar (not a recording?)"
        x = box["x"] + box["width"] * min(max(fraction, 0.0), 1.0)
        self.page.mouse.click(x, box["y"] + box["height"] / 2)
        self.page.mouse.move(box["x"] + box["width"] / 2, 5)  # no time tooltip in screenshots
        self.page.wait_for_timeout(3000)

    def set_panel_path(self, panel_id: str, path: str) -> None:
        """Type a message path into a panel's path field (Raw Messages, ...)."""
        field = self.page.locator(f"[data-testid='panel-mouseenter-container {panel_id}'] input")
        field.first.click()
        field.first.fill(path)
        field.first.press("Enter")
        self.page.wait_for_timeout(500)

    def wait_text(self, read: Callable[[], str], timeout_s: float) -> str:
        """Poll ``read()`` (in the page's time) until it returns a non-empty text."""
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            text = read()
            if text:
                return text
            self.page.wait_for_timeout(250)
        return ""

    def text_of(self, panel_id: str) -> str:
        """The visible text of a panel (e.g. a Raw Messages panel)."""
        return str(
            self.page.locator(f"[data-testid='panel-mouseenter-container {panel_id}']").inner_text()
        )

    def screenshot(self, path: Path) -> Path:
        path.parent.mkdir(parents=True, exist_ok=True)
        self.page.screenshot(path=str(path))
        return path

    def close(self) -> None:
        with contextlib.suppress(Exception):
            self._context.close()
        with contextlib.suppress(Exception):
            self._browser.close()
        self._playwright.stop()  # must not fail quietly: it ends the sync API's event loop

    def __enter__(self) -> Viewer:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def _topic_names(text: str) -> list[str]:
    return sorted(
        {line.strip() for line in text.splitlines() if line.strip().startswith(("/", "fare/"))}
    )


def copy_into(directory: Path, *files: Path) -> list[str]:
    """Copy ``files`` into ``directory``; their names there."""
    directory.mkdir(parents=True, exist_ok=True)
    names = []
    for file in files:
        shutil.copyfile(file, directory / file.name)
        names.append(file.name)
    return names
