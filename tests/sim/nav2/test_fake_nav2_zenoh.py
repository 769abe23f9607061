"""The fake Nav2 over real Zenoh on loopback (unix sockets), both flavours: a raw client with
our codec sends goals and checks what Nav2 would do. The fake runs at 20x sim speed; every
wait is on a condition with a generous bound."""

from __future__ import annotations

import math
import threading
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pytest

from fare_patrol.daemon.bus.base import Sample
from fare_patrol.daemon.bus.zenoh import ZenohBus
from fare_patrol.daemon.protocol.ros2 import (
    CancelCode,
    Distro,
    Flavour,
    GoalResult,
    GoalStatusCode,
    Nav2ErrorCode,
    Pose3,
    PoseStamped,
    codec,
    parse_attachment,
)
from fare_patrol.planner.grid import Pose
from fare_patrol.sim.faults import BlockedRegion
from fare_patrol.sim.nav2 import FakeNav2, Nav2SimConfig
from tests.helpers.maps import room_grid
from tests.helpers.nav2 import RawNav2Client
from tests.helpers.zenoh import TIMESTAMPING, open_pair, wait_until

pytestmark = pytest.mark.integration

START = Pose(1.0, 1.0, 0.0)
NEAR = (2.5, 1.0)  # ~1.5 m away
FAR = (4.8, 3.0)  # beyond the pillar


@dataclass
class Rig:
    fake: FakeNav2
    client: RawNav2Client
    server_bus: ZenohBus
    client_bus: ZenohBus


@contextmanager
def make_rig(tmp_path: Path, flavour: Flavour, **overrides: Any) -> Iterator[Rig]:
    server_bus, client_bus = open_pair(tmp_path, f"nav2-{flavour.value}", options=TIMESTAMPING)
    options: dict[str, Any] = {
        "flavour": flavour,
        "distro": Distro.JAZZY,
        "namespace": "/bot1",
        "time_scale": 20.0,
        "start": START,
        "robot_radius_m": 0.1,
    } | overrides
    fake = FakeNav2(server_bus, room_grid(), Nav2SimConfig(**options)).start()
    client = RawNav2Client(client_bus, fake.wire)
    try:
        assert wait_until(lambda: client_bus.liveliness_get(fake.wire.presence_pattern(), 1.0), 5.0)
        assert wait_until(lambda: client.statuses, 5.0)  # status is cached: late join works
        yield Rig(fake, client, server_bus, client_bus)
    finally:
        client.close()
        fake.stop()
        client_bus.close()
        server_bus.close()


@pytest.fixture(params=[Flavour.ROS2DDS, Flavour.RMW_ZENOH], ids=["ros2dds", "rmw_zenoh"])
def rig(request: pytest.FixtureRequest, tmp_path: Path) -> Iterator[Rig]:
    with make_rig(tmp_path, request.param) as made:
        yield made


def test_goal_accepted_feedback_status_and_result_while_the_robot_moves(rig: Rig) -> None:
    client, fake = rig.client, rig.fake
    goal_id, reply = client.send_goal(*NEAR, 0.0)
    assert reply.accepted
    assert wait_until(lambda: client.seen_status(goal_id, GoalStatusCode.EXECUTING), 5.0)
    assert wait_until(lambda: len(client.feedback) >= 3, 10.0)
    result = client.get_result(goal_id, timeout_s=30.0)  # deferred until the goal ends
    assert result == GoalResult(GoalStatusCode.SUCCEEDED, 0, "")
    state = fake.state
    assert math.hypot(state.x_m - NEAR[0], state.y_m - NEAR[1]) <= 0.25
    with client.lock:
        poses = [f.current_pose.pose.x_m for f in client.feedback if f.goal_id == goal_id]
        remaining = [f.distance_remaining_m for f in client.feedback]
    assert poses[-1] > poses[0] + 0.3  # the robot moved along x while feedback came in
    assert remaining[0] > remaining[-1]
    assert wait_until(lambda: client.status_of(goal_id) == GoalStatusCode.SUCCEEDED, 5.0)
    assert client.get_result(goal_id, 5.0) == result  # an ended goal answers at once


def test_a_newer_goal_aborts_the_older_one(rig: Rig) -> None:
    client = rig.client
    first, _ = client.send_goal(*FAR)
    assert wait_until(lambda: client.seen_status(first, GoalStatusCode.EXECUTING), 5.0)
    holder: list[GoalResult | None] = []
    waiter = threading.Thread(target=lambda: holder.append(client.get_result(first, 30.0)))
    waiter.start()
    second, reply = client.send_goal(*NEAR)
    assert reply.accepted
    waiter.join(30.0)
    assert holder == [GoalResult(GoalStatusCode.ABORTED, int(Nav2ErrorCode.NONE), "")]
    assert client.get_result(second, 30.0) == GoalResult(GoalStatusCode.SUCCEEDED, 0, "")


def test_cancel_goes_through_canceling_to_canceled(rig: Rig) -> None:
    client = rig.client
    goal_id, _ = client.send_goal(*FAR)
    assert wait_until(lambda: client.seen_status(goal_id, GoalStatusCode.EXECUTING), 5.0)
    reply = client.cancel(goal_id)
    assert reply.return_code == CancelCode.NONE
    assert [info.goal_id for info in reply.goals_canceling] == [goal_id]
    assert client.get_result(goal_id, 10.0) == GoalResult(GoalStatusCode.CANCELED, 0, "")
    assert client.seen_status(goal_id, GoalStatusCode.CANCELING)
    assert client.cancel(goal_id).return_code == CancelCode.GOAL_TERMINATED
    assert client.cancel(bytes(range(16))).return_code == CancelCode.UNKNOWN_GOAL_ID


def test_duplicate_uuid_and_inactive_lifecycle_are_refused(rig: Rig) -> None:
    client, fake = rig.client, rig.fake
    goal_id, first = client.send_goal(*NEAR)
    assert first.accepted
    _, again = client.send_goal(*NEAR, goal_id=goal_id)
    assert not again.accepted
    fake.set_active(False)
    _, inactive = client.send_goal(*NEAR)
    assert not inactive.accepted
    fake.set_active(True)
    _, back = client.send_goal(*NEAR)
    assert back.accepted
    assert fake.stats()["refused"] == {"inactive": 1, "duplicate_goal": 1}


def test_non_cdr_payloads_get_no_reply(rig: Rig) -> None:
    client = rig.client
    for garbage in (b"", b"xy", b"\x00\x07\x00\x00abcd", b"\x00\x01\x00\x00\x05"):
        result = client.call(rig.fake.wire.send_goal.key, garbage, 5.0)
        assert result.replies == () and not result.timed_out  # finished at once, no reply
    refused = rig.fake.stats()["wire"]["refused"]
    assert refused == {"undecodable": 4}


def test_rmw_flavour_requires_the_attachment_and_echoes_it(tmp_path: Path) -> None:
    with make_rig(tmp_path, Flavour.RMW_ZENOH) as rig:
        client, key = rig.client, rig.fake.wire.send_goal.key
        target = PoseStamped(Pose3.planar(*NEAR, 0.0))
        payload = codec.encode_send_goal(Distro.JAZZY, bytes(range(16)), target, "")
        assert client.call(key, payload, 5.0, attachment=None).replies == ()
        attachment = client.attachment()
        assert attachment is not None
        replied = client.call(key, payload, 5.0, attachment=attachment)
        echoed = parse_attachment(replied.ok[0].attachment)
        sent = parse_attachment(attachment)
        assert (echoed.sequence_number, echoed.gid) == (sent.sequence_number, sent.gid)
        assert client.call(key, payload, 5.0, attachment=attachment).replies == ()  # duplicate
        assert rig.fake.stats()["wire"]["refused"] == {
            "no_attachment": 1,
            "duplicate_request": 1,
        }
        assert wait_until(lambda: client.feedback_attachments, 10.0)
        assert parse_attachment(client.feedback_attachments[-1]).sequence_number >= 1


def test_late_joiner_gets_status_map_and_amcl_pose_from_the_cache(rig: Rig) -> None:
    client, fake = rig.client, rig.fake
    goal_id, _ = client.send_goal(*NEAR)
    assert client.get_result(goal_id, 30.0) is not None
    late: dict[str, list[Sample]] = {"status": [], "map": [], "amcl": []}
    bus = rig.client_bus
    bus.subscribe_samples(fake.wire.status.key, late["status"].append, history=1)
    bus.subscribe_samples(fake.face.topics["map"].key, late["map"].append, history=1)  # type: ignore[union-attr]
    bus.subscribe_samples(fake.face.topics["amcl_pose"].key, late["amcl"].append, history=1)  # type: ignore[union-attr]
    assert wait_until(lambda: all(late.values()), 5.0)
    status = codec.decode_status_array(Distro.JAZZY, late["status"][-1].payload)
    assert [(e.goal_id, e.status) for e in status] == [(goal_id, GoalStatusCode.SUCCEEDED)]
    grid = codec.decode_grid(Distro.JAZZY, late["map"][-1].payload)
    assert (grid.width, grid.height) == (60, 40)
    amcl = codec.decode_pose_with_covariance(Distro.JAZZY, late["amcl"][-1].payload)
    assert math.hypot(amcl.pose.pose.x_m - NEAR[0], amcl.pose.pose.y_m - NEAR[1]) < 0.5


def test_results_expire_after_result_timeout(tmp_path: Path) -> None:
    with make_rig(tmp_path, Flavour.ROS2DDS, result_timeout_s=2.0) as rig:
        client = rig.client
        goal_id, _ = client.send_goal(*NEAR)
        assert client.get_result(goal_id, 30.0) == GoalResult(GoalStatusCode.SUCCEEDED, 0, "")
        assert wait_until(lambda: client.status_of(goal_id) is None, 10.0)  # left the array
        assert client.get_result(goal_id, 5.0) == GoalResult(GoalStatusCode.UNKNOWN, 0, "")
        assert rig.fake.stats()["results_expired"] == 1


def test_server_going_away_and_returning(rig: Rig) -> None:
    client, fake, bus = rig.client, rig.fake, rig.client_bus
    presence: list[bool] = []
    bus.watch_liveliness(fake.wire.presence_pattern(), lambda _k, alive: presence.append(alive))
    assert wait_until(lambda: presence == [True], 5.0)
    goal_id, _ = client.send_goal(*FAR)
    holder: list[Any] = []
    waiter = threading.Thread(
        target=lambda: holder.append(client.call(
            fake.wire.get_result.key, codec.encode_get_result(Distro.JAZZY, goal_id), 30.0
        ))
    )  # fmt: skip
    waiter.start()
    assert wait_until(lambda: fake.stats()["waiting_results"] == 1, 5.0)
    fake.disappear()
    assert wait_until(lambda: presence == [True, False], 5.0)
    waiter.join(30.0)
    assert holder[0].replies == () and not holder[0].timed_out  # the query ended, unanswered
    fake.reappear()
    assert wait_until(lambda: presence == [True, False, True], 5.0)
    assert client.get_result(goal_id, 5.0) == GoalResult(GoalStatusCode.UNKNOWN, 0, "")
    _, reply = client.send_goal(*NEAR)
    assert reply.accepted


def test_faults_hang_and_blocked(rig: Rig) -> None:
    client, fake = rig.client, rig.fake
    fake.set_hang(True)
    stuck, _ = client.send_goal(*NEAR)
    assert client.get_result(stuck, 0.5) is None  # times out: the goal never ends
    assert client.status_of(stuck) == GoalStatusCode.EXECUTING
    assert client.cancel(stuck).return_code == CancelCode.NONE
    assert client.get_result(stuck, 10.0) == GoalResult(GoalStatusCode.CANCELED, 0, "")
    fake.set_hang(False)
    fake.set_blocked((BlockedRegion(x_m=NEAR[0], y_m=NEAR[1], radius_m=0.3, name="pallet"),))
    blocked, _ = client.send_goal(*NEAR)
    result = client.get_result(blocked, 10.0)
    assert result is not None and result.status == GoalStatusCode.ABORTED
    assert result.error_code == Nav2ErrorCode.UNKNOWN and result.error_msg == "blocked: pallet"
    off_frame, _ = client.send_goal(*NEAR, frame_id="odom")
    result = client.get_result(off_frame, 10.0)
    assert result is not None and result.error_code == Nav2ErrorCode.TF_ERROR
