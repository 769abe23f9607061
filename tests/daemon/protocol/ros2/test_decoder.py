"""CdrDecoder never raises and counts every rejection by reason; Humble/Jazzy mismatch is one
clear error; truncations and garbage of every payload type are fuzzed."""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from fare_patrol.daemon.protocol.ros2 import (
    CdrDecoder,
    CdrError,
    Distro,
    DistroMismatchError,
    Feedback,
    GoalResult,
    GoalStatusCode,
    GridMessage,
    Pose3,
    PoseStamped,
    codec,
)

GOAL_ID = bytes(range(16))
POSE = PoseStamped(Pose3.planar(1.0, 2.0, 0.3))


def samples() -> dict[str, tuple[Callable[[Distro, bytes], Any], bytes]]:
    """One valid payload per type, with its decoder."""
    d = Distro.JAZZY
    grid = GridMessage(np.zeros((4, 5), np.int8), 0.05)
    return {
        "send_goal": (codec.decode_send_goal, codec.encode_send_goal(d, GOAL_ID, POSE, "bt")),
        "result": (
            codec.decode_result,
            codec.encode_result(d, GoalResult(GoalStatusCode.ABORTED, 9000, "blocked")),
        ),
        "feedback": (
            codec.decode_feedback,
            codec.encode_feedback(d, Feedback(GOAL_ID, POSE, 1.0, 2.0, 0, 3.0)),
        ),
        "grid": (codec.decode_grid, codec.encode_grid(d, grid)),
        "tf": (codec.decode_tf, codec.encode_tf(d, [])),
    }


@pytest.mark.parametrize("name", sorted(samples()))
def test_every_truncation_is_rejected_with_a_reason(name: str) -> None:
    parse, payload = samples()[name]
    decoder = CdrDecoder(name, lambda raw: parse(Distro.JAZZY, raw))
    assert decoder.decode(payload) is not None
    for cut in range(len(payload)):
        decoder.decode(payload[:cut])
    assert decoder.accepted == 1
    assert decoder.rejected_total == len(payload)
    assert set(decoder.rejected) - {"distro_mismatch"} <= {"truncated", "too_short", "invalid"}
    assert decoder.rejected["too_short"] == 4
    # a Jazzy result cut after status + 1 byte *is* a valid Humble result: said so, not misread
    assert decoder.rejected["distro_mismatch"] == (1 if name == "result" else 0)


@settings(max_examples=300, deadline=None)
@given(st.binary(max_size=300), st.sampled_from(sorted(samples())))
def test_garbage_never_raises(garbage: bytes, name: str) -> None:
    parse, _ = samples()[name]
    decoder = CdrDecoder(name, lambda raw: parse(Distro.JAZZY, raw))
    decoder.decode(garbage)
    decoder.decode(b"\x00\x01\x00\x00" + garbage)
    assert decoder.accepted + decoder.rejected_total == 2


@settings(max_examples=200, deadline=None)
@given(st.integers(min_value=4, max_value=200), st.integers(min_value=0, max_value=255))
def test_corrupted_bytes_never_raise(position: int, value: int) -> None:
    parse, payload = samples()["feedback"]
    corrupted = bytearray(payload)
    corrupted[position % len(payload)] = value
    decoder = CdrDecoder("feedback", lambda raw: parse(Distro.JAZZY, raw))
    result = decoder.decode(bytes(corrupted))
    assert result is not None or decoder.rejected_total == 1


def test_reasons() -> None:
    decoder = CdrDecoder("feedback", lambda raw: codec.decode_feedback(Distro.JAZZY, raw))
    _, payload = samples()["feedback"]
    decoder.decode(b"\x00\x01")
    decoder.decode(b"\x00\x07\x00\x00" + payload[4:])  # XCDR2 header
    decoder.decode(payload + b"\x00" * 8)
    decoder.decode("not bytes")
    decoder.decode(b"x" * (decoder.max_bytes + 1))
    nan_pose = PoseStamped(Pose3(math.nan, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0))
    decoder.decode(codec.encode_feedback(Distro.JAZZY, Feedback(GOAL_ID, nan_pose)))
    zero_quaternion = PoseStamped(Pose3(1.0, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0))
    decoder.decode(codec.encode_feedback(Distro.JAZZY, Feedback(GOAL_ID, zero_quaternion)))
    assert dict(decoder.rejected) == {
        "too_short": 1,
        "bad_header": 1,
        "wrong_layout": 1,
        "invalid": 2,
        "oversized": 1,
        "not_finite": 1,
    }
    assert decoder.last_error.startswith("feedback: invalid: orientation")


def test_trailing_zero_padding_up_to_3_bytes_is_accepted() -> None:
    _, payload = samples()["send_goal"]
    assert codec.decode_send_goal(Distro.JAZZY, payload + b"\x00\x00\x00").behavior_tree == "bt"
    with pytest.raises(CdrError, match="wrong_layout"):
        codec.decode_send_goal(Distro.JAZZY, payload + b"\x00\x00\x01")


@pytest.mark.parametrize(
    ("sent", "configured"),
    [(Distro.JAZZY, Distro.HUMBLE), (Distro.KILTED, Distro.HUMBLE), (Distro.HUMBLE, Distro.JAZZY)],
)
def test_humble_jazzy_result_mismatch_is_one_clear_error(sent: Distro, configured: Distro) -> None:
    for result in (
        GoalResult(GoalStatusCode.SUCCEEDED, 0, ""),
        GoalResult(GoalStatusCode.ABORTED, 9000, "a long error message from the server"),
    ):
        payload = codec.encode_result(sent, result)
        with pytest.raises(DistroMismatchError) as raised:
            codec.decode_result(configured, payload)
        error = raised.value
        assert error.reason == "distro_mismatch"
        assert f"configured distro is {configured.value}" in str(error)
        assert "set distro:" in str(error)
    decoder = CdrDecoder("result", lambda raw: codec.decode_result(configured, raw))
    assert decoder.decode(codec.encode_result(sent, GoalResult(GoalStatusCode.SUCCEEDED))) is None
    assert decoder.rejected == {"distro_mismatch": 1}
    assert "set distro" in decoder.mismatch


def test_grid_checks() -> None:
    grid = GridMessage(np.zeros((2, 2), np.int8), 0.05)
    payload = bytearray(codec.encode_grid(Distro.JAZZY, grid))
    payload[4 + 28] = 3  # width 3 with 4 cells
    with pytest.raises(CdrError, match="invalid: data has 4 cells"):
        codec.decode_grid(Distro.JAZZY, bytes(payload))
    bad = GridMessage(np.full((2, 2), 101, np.int8), 0.05)
    with pytest.raises(CdrError, match=r"-1 or 0\.\.100"):
        codec.decode_grid(Distro.JAZZY, codec.encode_grid(Distro.JAZZY, bad))
