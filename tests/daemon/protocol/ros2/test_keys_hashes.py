"""RIHS01 type hashes recomputed from our definitions against the values in ../shared/ROS2.md
(taken from rmw_zenoh's design notes), and the keys and tokens of both deployments."""

from __future__ import annotations

import pytest

from fare_patrol.daemon.protocol.ros2 import Distro, EntityKind, Flavour, Nav2Wire
from fare_patrol.daemon.protocol.ros2 import definitions as defs
from fare_patrol.daemon.protocol.ros2.keys import (
    HUMBLE_TYPE_HASH,
    Ros2NameError,
    parse_rmw_token,
    resolve_name,
    type_hash,
)

ROS2_MD_HASHES = {
    defs.SEND_GOAL: "a4fcb3bee1bf32e21a0e541a943b221aa0826996e2c98f079b47022b256f48b5",
    defs.GET_RESULT: "c407920357d566771e8882b4ef4d1f1a84ee922d609920ccd57faa6d6e391dc5",
    defs.FEEDBACK_MESSAGE: "9d1f6fa2eb975ce733b419ac2e97b134d8ff92b6478b6559feed9a50bdfd82b3",
    defs.CANCEL_GOAL: "573d8b0a534451d7bc2ac8c5ffde8ac14b8593b7001175d0cd6516dcbeb8689a",
    defs.GOAL_STATUS_ARRAY: "6c1684b00f177d37438febe6e709fc4e2b0d4248dca4854946f9ed8b30cda83e",
    defs.POSE_WITH_COVARIANCE_STAMPED: (
        "26432f9803e43727d3c8f668d1fdb3c630f548af631e2f4e31382371bfea3b6e"
    ),
    defs.OCCUPANCY_GRID: "8d348150c12913a31ee0ec170fbf25089e4745d17035792a1ba94d6f0bc0cfc7",
    defs.TF_MESSAGE: "e369d0f05a23ae52508854b66f6aa0437f3449d652e8cbf22d5abe85d020f087",
}


@pytest.mark.parametrize("ros_type", sorted(ROS2_MD_HASHES))
@pytest.mark.parametrize("distro", [Distro.JAZZY, Distro.KILTED])
def test_rihs01_hashes_match_ros2_md(distro: Distro, ros_type: str) -> None:
    assert type_hash(distro, ros_type) == f"RIHS01_{ROS2_MD_HASHES[ros_type]}"


def test_humble_keys_carry_the_constant_hash_chunk() -> None:
    assert type_hash(Distro.HUMBLE, defs.SEND_GOAL) == HUMBLE_TYPE_HASH == "TypeHashNotSupported"
    key = Nav2Wire(Flavour.RMW_ZENOH, Distro.HUMBLE).get_result.key
    assert key == (
        "0/navigate_to_pose/_action/get_result/"
        "nav2_msgs::action::dds_::NavigateToPose_GetResult_/TypeHashNotSupported"
    )


def test_bridge_keys_have_no_type_and_no_domain() -> None:
    wire = Nav2Wire(Flavour.ROS2DDS, Distro.JAZZY, namespace="/bot1", domain_id=7)
    assert wire.send_goal.key == "bot1/navigate_to_pose/_action/send_goal"
    assert wire.cancel_goal.key == "bot1/navigate_to_pose/_action/cancel_goal"
    assert wire.get_result.key == "bot1/navigate_to_pose/_action/get_result"
    assert wire.feedback.key == "bot1/navigate_to_pose/_action/feedback"
    assert wire.status.key == "bot1/navigate_to_pose/_action/status"
    assert wire.topic("amcl_pose", defs.POSE_WITH_COVARIANCE_STAMPED).key == "bot1/amcl_pose"
    assert wire.topic("/clock", defs.CLOCK).key == "clock"
    assert wire.bridge_action_token("z1") == (
        "@/z1/@ros2_lv/AS/bot1§navigate_to_pose/nav2_msgs§action§NavigateToPose"
    )
    assert wire.presence_pattern() == "@/*/@ros2_lv/AS/bot1§navigate_to_pose/*"
    bridged = Nav2Wire(Flavour.ROS2DDS, Distro.JAZZY, bridge_namespace="/site/bot2")
    assert bridged.send_goal.key == "site/bot2/navigate_to_pose/_action/send_goal"


def test_rmw_keys_and_tokens() -> None:
    wire = Nav2Wire(Flavour.RMW_ZENOH, Distro.JAZZY, namespace="/bot1", domain_id=3)
    assert wire.send_goal.key == (
        "3/bot1/navigate_to_pose/_action/send_goal/"
        "nav2_msgs::action::dds_::NavigateToPose_SendGoal_/RIHS01_" + ROS2_MD_HASHES[defs.SEND_GOAL]
    )
    assert wire.status.key.startswith("3/bot1/navigate_to_pose/_action/status/")
    assert "action_msgs::msg::dds_::GoalStatusArray_" in wire.status.key
    assert wire.cancel_goal.key.split("/")[5] == "action_msgs::srv::dds_::CancelGoal_"
    token = wire.rmw_entity_token("z1", 4, 12, EntityKind.SERVICE, wire.send_goal, "bt_navigator")
    assert token.startswith(
        "@ros2_lv/3/z1/4/12/SS/%/%bot1/bt_navigator/%bot1%navigate_to_pose%_action%send_goal/"
    )
    entity = parse_rmw_token(token)
    assert entity is not None
    assert (entity.domain_id, entity.kind, entity.namespace, entity.name) == (
        3,
        EntityKind.SERVICE,
        "/bot1",
        "/bot1/navigate_to_pose/_action/send_goal",
    )
    assert parse_rmw_token("@ros2_lv/3/z1/4/4/NN/%/%bot1/bt_navigator") is not None
    assert parse_rmw_token("bot1/navigate_to_pose") is None
    pattern = wire.presence_pattern()
    assert pattern == "@ros2_lv/3/*/*/*/SS/*/*/*/%bot1%navigate_to_pose%_action%send_goal/**"


@pytest.mark.parametrize(
    ("namespace", "name", "expected"),
    [("/", "map", "/map"), ("/bot1", "map", "/bot1/map"), ("/bot1", "/clock", "/clock")],
)
def test_ros_name_resolution(namespace: str, name: str, expected: str) -> None:
    assert resolve_name(namespace, name) == expected


@pytest.mark.parametrize(("namespace", "name"), [("bot1", "map"), ("/", "a b"), ("/x/", "m")])
def test_bad_names_are_one_clear_error(namespace: str, name: str) -> None:
    with pytest.raises(Ros2NameError, match=r"namespace|ROS name"):
        resolve_name(namespace, name)
