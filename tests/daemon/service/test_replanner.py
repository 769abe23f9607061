"""Replanning: content-hash change detection, upload paths, and the worker process."""

from __future__ import annotations

import os
import threading
from pathlib import Path

import pytest

from fare_patrol.daemon.service.map_watch import MapWatcher, map_digest
from fare_patrol.daemon.service.replanner import PlanRequest, PlanResult, Replanner, plan_job
from fare_patrol.daemon.service.uploads import upload_path
from fare_patrol.planner.map_io import encode_pgm, metadata_yaml, save_map
from fare_patrol.planner.types import PlanOptions
from tests.helpers.maps import room_grid

FAST = PlanOptions(time_budget_s=0.2, heading_step_deg=30.0)


def test_touching_the_map_without_changing_it_triggers_nothing(tmp_path: Path) -> None:
    path = save_map(room_grid(), tmp_path / "m.yaml")
    watcher = MapWatcher(path)
    assert not watcher.check() and watcher.hashes == 0  # stat unchanged: no hashing
    stat = path.stat()
    os.utime(path, ns=(stat.st_atime_ns, stat.st_mtime_ns + 10**9))
    assert not watcher.check() and watcher.hashes == 1  # stat changed, content the same
    save_map(room_grid(pillar=False), path)
    assert watcher.check()
    assert not watcher.check()
    assert watcher.digest == map_digest(path)


def test_the_digest_covers_the_yaml_and_the_image(tmp_path: Path) -> None:
    path = save_map(room_grid(), tmp_path / "m.yaml")
    before = map_digest(path)
    path.write_text(path.read_text().replace("resolution: 0.1", "resolution: 0.2"))
    assert map_digest(path) != before
    assert map_digest(tmp_path / "missing.yaml") == ""


@pytest.mark.parametrize("name", ["..", ".", "a/b", "", "x\\y"])
def test_upload_names_cannot_leave_the_state_dir(tmp_path: Path, name: str) -> None:
    with pytest.raises(ValueError):
        upload_path(tmp_path, name)


def test_upload_path_is_inside_the_state_dir(tmp_path: Path) -> None:
    assert upload_path(tmp_path, "site-2").parent == (tmp_path / "maps").resolve()


def test_a_bad_map_is_an_error_result_not_an_exception(tmp_path: Path) -> None:
    path = tmp_path / "bad.yaml"
    path.write_text("image: nothing.pgm\nresolution: 0.05\norigin: [0, 0, 0]\n")
    result = plan_job(PlanRequest(1, FAST, "test", map_path=str(path)))
    assert not result.ok and result.plan is None
    assert "\n" not in result.error and "nothing.pgm" in result.error


def test_an_upload_is_validated_planned_and_saved_in_process(tmp_path: Path) -> None:
    grid = room_grid()
    target = upload_path(tmp_path, "up")
    target.parent.mkdir(parents=True)
    request = PlanRequest(
        1,
        FAST,
        "upload",
        yaml_text=metadata_yaml(grid, "up.pgm"),
        image=encode_pgm(grid),
        label="upload:up",
        save_to=str(target),
    )
    result = plan_job(request)
    assert result.ok, result.error
    assert result.map_path == str(target) and target.is_file()
    assert result.plan_id.startswith(result.map_sha256[:8])


def test_the_worker_process_plans_and_coalesces_triggers(tmp_path: Path) -> None:
    path = save_map(room_grid(), tmp_path / "m.yaml")
    results: list[PlanResult] = []
    done = threading.Event()

    def on_result(result: PlanResult) -> None:
        results.append(result)
        if len(results) >= 2:
            done.set()

    replanner = Replanner(on_result)
    try:
        first = replanner.plan_now(PlanRequest(0, FAST, "startup", map_path=str(path)), 120.0)
        assert first.ok, first.error
        for index in range(1, 5):  # 1 runs, 2 and 3 are superseded by 4
            replanner.submit(PlanRequest(index, FAST, "test", map_path=str(path)))
        assert done.wait(120.0)
        assert [r.request.request_id for r in results] == [1, 4]
        assert replanner.coalesced == 2
        assert all(r.ok and r.plan_id != first.plan_id for r in results)
    finally:
        replanner.close()
