"""Golden bytes: every Nav2 payload serialised from our definitions, byte for byte against hex
worked out by hand from the CDR rules (not produced by the code under test).

CDR (XCDR1, little endian): a 4-byte encapsulation header ``00 01 00 00``; then each
primitive aligned to its size counted from the end of the header (8 for float64); strings as
uint32 length including the NUL, the bytes and the NUL; sequences as a uint32 count and the
elements; fixed arrays (UUID uint8[16], covariance float64[36]) without a count; an empty
message (std_msgs/Empty) as one uint8. Float constants used: 1.0 = 000000000000f03f,
2.0 = 0000000000000040, -1.0 = 000000000000f0bf, -2.0 = 00000000000000c0,
0.6 = 333333333333e33f, 0.8 = 9a9999999999e93f (float64 LE); 3.5f = 00006040,
0.05f = cdcc4c3d (float32 LE).
"""

from __future__ import annotations

import numpy as np
import pytest

from fare_patrol.daemon.protocol.ros2 import (
    CancelCode,
    CancelReply,
    Distro,
    Feedback,
    GoalInfo,
    GoalRequest,
    GoalResult,
    GoalStatusCode,
    GoalStatusEntry,
    GridMessage,
    Pose3,
    PoseStamped,
    PoseWithCovarianceStamped,
    SendGoalReply,
    Stamp,
    TransformStamped,
    codec,
)

HEADER = "00010000"
GOAL_ID = bytes(range(16))
UUID_HEX = "000102030405060708090a0b0c0d0e0f"
POSE = Pose3(1.0, 2.0, 0.0, 0.0, 0.0, 0.6, 0.8)
POINT_HEX = "000000000000f03f00000000000000400000000000000000"  # x=1 y=2 z=0
QUAT_HEX = "00000000000000000000000000000000333333333333e33f9a9999999999e93f"
MAP_HEX = "040000006d617000"  # "map": length 4 (incl. NUL), then m a p NUL


def unhex(*parts: str) -> bytes:
    return bytes.fromhex("".join(parts))


SEND_GOAL = unhex(
    HEADER,
    UUID_HEX,  # 0..15 goal_id
    "0300000004000000",  # 16 header.stamp sec=3 nanosec=4
    MAP_HEX,  # 24 frame_id
    POINT_HEX,  # 32 (8-aligned) position
    QUAT_HEX,  # 56 orientation
    "03000000627400",  # 88 behavior_tree "bt": length 3, b t NUL
)
SEND_GOAL_REPLY = unhex(HEADER, "010000000500000006000000")  # accepted, pad, stamp 5.6
GET_RESULT = unhex(HEADER, UUID_HEX)
RESULT_JAZZY = unhex(
    HEADER,
    "04",  # 0 status SUCCEEDED
    "00",  # 1 pad to 2
    "2823",  # 2 error_code 9000 (0x2328)
    "080000006e6f207061746800",  # 4 error_msg "no path": length 8, then NUL
)
RESULT_HUMBLE = unhex(HEADER, "0600")  # status ABORTED, std_msgs/Empty's one uint8
FEEDBACK = unhex(
    HEADER,
    UUID_HEX,  # 0 goal_id
    "0700000008000000",  # 16 current_pose.header.stamp 7.8
    MAP_HEX,  # 24
    POINT_HEX,  # 32
    QUAT_HEX,  # 56
    "010000000065cd1d",  # 88 navigation_time 1 s + 500000000 ns
    "0200000080b2e60e",  # 96 estimated_time_remaining 2 s + 250000000 ns
    "0300",  # 104 number_of_recoveries int16 3
    "0000",  # 106 pad to 4
    "00006040",  # 108 distance_remaining float32 3.5
)
CANCEL = unhex(HEADER, UUID_HEX, "090000000a000000")  # goal_info: uuid, stamp 9.10
CANCEL_REPLY = unhex(
    HEADER,
    "00000000",  # 0 return_code NONE, pad to 4
    "01000000",  # 4 goals_canceling: 1 element
    UUID_HEX,  # 8
    "090000000a000000",  # 24 stamp
)
STATUS_ARRAY = unhex(
    HEADER,
    "01000000",  # 0 status_list: 1 element
    UUID_HEX,  # 4 goal_info.goal_id
    "0b0000000c000000",  # 20 goal_info.stamp 11.12
    "02",  # 28 status EXECUTING
)
COVARIANCE = [0.0] * 36
COVARIANCE[0], COVARIANCE[35] = 1.0, 0.5
AMCL_POSE = unhex(
    HEADER,
    "0100000002000000",  # 0 header.stamp 1.2
    MAP_HEX,  # 8
    POINT_HEX,  # 16
    QUAT_HEX,  # 40
    "000000000000f03f",  # 72 covariance[0] = 1.0
    "0000000000000000" * 34,  # covariance[1..34]
    "000000000000e03f",  # covariance[35] = 0.5
)
TF = unhex(
    HEADER,
    "01000000",  # 0 transforms: 1 element
    "0300000004000000",  # 4 header.stamp 3.4
    MAP_HEX,  # 12 header.frame_id
    "050000006f646f6d00",  # 20 child_frame_id "odom"
    "000000",  # 29 pad to 32 (8-aligned translation)
    POINT_HEX,  # 32 translation
    QUAT_HEX,  # 56 rotation
)
GRID = unhex(
    HEADER,
    "0100000000000000",  # 0 header.stamp 1.0
    MAP_HEX,  # 8
    "0200000000000000",  # 16 info.map_load_time 2.0
    "cdcc4c3d",  # 24 resolution 0.05f
    "03000000",  # 28 width
    "02000000",  # 32 height
    "00000000",  # 36 pad to 40
    "000000000000f0bf00000000000000c00000000000000000",  # 40 origin (-1, -2, 0)
    "000000000000000000000000000000000000000000000000000000000000f03f",  # 64 q = 1
    "06000000",  # 96 data: 6 cells
    "0064ff000032",  # 100 row 0 (bottom): 0 100 -1, row 1: 0 0 50
)
CLOCK = unhex(HEADER, "0700000008000000")


@pytest.mark.parametrize("distro", list(Distro))
def test_action_requests_and_replies(distro: Distro) -> None:
    target = PoseStamped(POSE, "map", Stamp(3, 4))
    assert codec.encode_send_goal(distro, GOAL_ID, target, "bt") == SEND_GOAL
    assert codec.decode_send_goal(distro, SEND_GOAL) == GoalRequest(GOAL_ID, target, "bt")
    reply = SendGoalReply(True, Stamp(5, 6))
    assert codec.encode_send_goal_reply(distro, reply) == SEND_GOAL_REPLY
    assert codec.decode_send_goal_reply(distro, SEND_GOAL_REPLY) == reply
    assert codec.encode_get_result(distro, GOAL_ID) == GET_RESULT
    assert codec.decode_get_result(distro, GET_RESULT) == GOAL_ID
    info = GoalInfo(GOAL_ID, Stamp(9, 10))
    assert codec.encode_cancel(distro, info) == CANCEL
    assert codec.decode_cancel(distro, CANCEL) == info
    cancel_reply = CancelReply(CancelCode.NONE, (info,))
    assert codec.encode_cancel_reply(distro, cancel_reply) == CANCEL_REPLY
    assert codec.decode_cancel_reply(distro, CANCEL_REPLY) == cancel_reply
    entries = (GoalStatusEntry(GOAL_ID, Stamp(11, 12), GoalStatusCode.EXECUTING),)
    assert codec.encode_status_array(distro, entries) == STATUS_ARRAY
    assert codec.decode_status_array(distro, STATUS_ARRAY) == entries


def test_results_have_the_layout_of_their_distro() -> None:
    jazzy = GoalResult(GoalStatusCode.SUCCEEDED, 9000, "no path")
    for distro in (Distro.JAZZY, Distro.KILTED):
        assert codec.encode_result(distro, jazzy) == RESULT_JAZZY
        assert codec.decode_result(distro, RESULT_JAZZY) == jazzy
    humble = GoalResult(GoalStatusCode.ABORTED, 1, "dropped: Humble has no error fields")
    assert codec.encode_result(Distro.HUMBLE, humble) == RESULT_HUMBLE
    assert codec.decode_result(Distro.HUMBLE, RESULT_HUMBLE) == GoalResult(GoalStatusCode.ABORTED)


@pytest.mark.parametrize("distro", list(Distro))
def test_feedback(distro: Distro) -> None:
    feedback = Feedback(GOAL_ID, PoseStamped(POSE, "map", Stamp(7, 8)), 1.5, 2.25, 3, 3.5)
    assert codec.encode_feedback(distro, feedback) == FEEDBACK
    assert codec.decode_feedback(distro, FEEDBACK) == feedback


@pytest.mark.parametrize("distro", list(Distro))
def test_topics(distro: Distro) -> None:
    amcl = PoseWithCovarianceStamped(PoseStamped(POSE, "map", Stamp(1, 2)), tuple(COVARIANCE))
    assert codec.encode_pose_with_covariance(distro, amcl) == AMCL_POSE
    assert codec.decode_pose_with_covariance(distro, AMCL_POSE) == amcl
    transform = TransformStamped("map", "odom", POSE, Stamp(3, 4))
    assert codec.encode_tf(distro, [transform]) == TF
    assert codec.decode_tf(distro, TF) == (transform,)
    data = np.array([[0, 100, -1], [0, 0, 50]], dtype=np.int8)
    grid = GridMessage(data, 0.05, Pose3(-1.0, -2.0), "map", Stamp(1, 0), Stamp(2, 0))
    assert codec.encode_grid(distro, grid) == GRID
    decoded = codec.decode_grid(distro, GRID)
    assert np.array_equal(decoded.data, data) and decoded.width == 3 and decoded.height == 2
    assert decoded.resolution_m == pytest.approx(0.05, rel=1e-7)  # float32 on the wire
    assert (decoded.origin, decoded.stamp, decoded.map_load_time) == (
        Pose3(-1.0, -2.0),
        Stamp(1, 0),
        Stamp(2, 0),
    )
    assert codec.encode_clock(distro, Stamp(7, 8)) == CLOCK
    assert codec.decode_clock(distro, CLOCK) == Stamp(7, 8)


def test_big_endian_input_is_accepted() -> None:
    body_be = bytes.fromhex("0000000700000008")
    assert codec.decode_clock(Distro.JAZZY, bytes.fromhex("00000000") + body_be) == Stamp(7, 8)
