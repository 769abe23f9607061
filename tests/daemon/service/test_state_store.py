"""daemon.service.state_store: state.json read back through the model; atomic writes."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from fare_patrol.daemon.service.state_store import (
    STATE_FILE,
    PersistedState,
    StateStore,
    atomic_write,
)
from fare_patrol.planner.types import PlanOptions


def store(tmp_path: Path) -> StateStore:
    store = StateStore(tmp_path / "state", "r1", PlanOptions())
    store.prepare()
    return store


def test_state_round_trips_and_leaves_no_temporary_file(tmp_path: Path) -> None:
    states = store(tmp_path)
    state = PersistedState(robot_id="r1", plan_id="p1", loop_count=4, stamp_s=12.5)
    assert states.save(state)
    assert states.load() == state and states.problem == ""
    assert sorted(p.name for p in states.state_dir.iterdir()) == [STATE_FILE]


@pytest.mark.parametrize(
    "content, problem",
    [
        ('{"robot_id": "r1", "plan_id": "p", "loop_count": "abc"}', "loop_count"),
        ('{"robot_id": "r1", "plan_id": "p", "loop_count": null}', "loop_count"),
        ('{"robot_id": "r1", "plan_id": "p", "stamp_s": Infinity}', "stamp_s"),
        ('{"robot_id": "r1", "plan_id": "p", "loop_count": -3}', "loop_count"),
        ('{"robot_id": "r1", "plan_id": "p", "version": 7}', "version"),
        ('{"robot_id": "r2", "plan_id": "p"}', "robot_id"),
        ('{"robot_id": "r1", "plan_id": "p", "revisit": ' + "[" * 5000 + "]" * 5000 + "}", ""),
        ("{truncated", "<file>"),
        ("", "<file>"),
    ],
)
def test_a_wrong_state_file_is_not_used_and_says_why(
    tmp_path: Path, content: str, problem: str
) -> None:
    states = store(tmp_path)
    (states.state_dir / STATE_FILE).write_text(content)
    assert states.load() is None
    assert (
        states.problem.startswith(str(states.state_dir / STATE_FILE)) and problem in states.problem
    )


def test_no_state_file_is_no_problem(tmp_path: Path) -> None:
    states = store(tmp_path)
    assert states.load() is None and states.problem == ""


def test_atomic_write_replaces_the_file_in_one_step(tmp_path: Path) -> None:
    target = tmp_path / "f.json"
    atomic_write(target, b"[1]")
    atomic_write(target, json.dumps([2]).encode())
    assert json.loads(target.read_text()) == [2] and not (tmp_path / "f.json.tmp").exists()
