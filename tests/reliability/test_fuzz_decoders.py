"""Fuzzing every wire decoder of ``daemon.protocol``: nothing escapes, every rejection is counted.

The contract under test (``Decoder.decode``): it returns the message or ``None`` and never
raises, whatever the payload (random bytes, random JSON, valid messages with mutated fields,
non-UTF-8, deep nesting, NaN/inf, huge numbers, oversized, wrong version, wrong Python type);
``accepted + rejected_total`` equals the number of calls; every reason is one of the documented
ones; an accepted message is an instance of the model and round-trips through ``to_bytes``.

Per message type: >= 2000 random byte strings, 400 random JSON documents and 100 mutated
messages (about 25 000 payloads over the ten types), with a fixed seed and no example
database, so the run is bounded (~10 s of CPU) and reproducible.
"""

from __future__ import annotations

import json
import math
from typing import Any

import pytest
from hypothesis import HealthCheck, given, seed, settings
from hypothesis import strategies as st
from pydantic import BaseModel

from fare_patrol.daemon import protocol
from fare_patrol.daemon.protocol import MAX_MESSAGE_BYTES, Decoder

REASONS = {"oversized", "not_json", "wrong_version", "invalid"}

# one valid example per wire message: the fuzzers mutate these
VALID: dict[type[BaseModel], dict[str, Any]] = {
    protocol.Goal: {
        "goal_id": "g1",
        "seq": 3,
        "plan_id": "p1",
        "x_m": 1.5,
        "y_m": -2.0,
        "yaw_rad": 0.5,
    },
    protocol.Cancel: {"goal_id": "g1", "reason": "operator"},
    protocol.GoalStatus: {"goal_id": "g1", "state": "reached", "stamp_s": 12.5},
    protocol.RobotPose: {"stamp_s": 1.0, "x_m": 0.5, "y_m": 0.25, "yaw_rad": 3.0},
    protocol.Clock: {"sim_time_s": 100.0, "time_scale": 20.0},
    protocol.MapUpload: {
        "name": "site-2",
        "yaml_text": "image: m.pgm\nresolution: 0.05\norigin: [0, 0, 0]\n",
        "image_b64": "UDUKMSAxCjI1NQr+",
        "image_format": "pgm",
    },
    protocol.CommandReply: {"ok": True, "command": "pause", "state": "paused"},
    protocol.PatrolStatus: {"robot_id": "r1", "stamp_s": 3.0, "state": "patrolling"},
    protocol.Alert: {
        "robot_id": "r1",
        "alert_id": "a1",
        "kind": "bridge_lost",
        "active": True,
        "stamp_s": 4.0,
        "message": "no pose for 5 s",
    },
    protocol.PatrolEvent: {"robot_id": "r1", "stamp_s": 1.0, "kind": "goal_sent"},
}
MODELS = list(VALID)
FUZZ = settings(
    max_examples=100,
    deadline=None,
    database=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
)


def _wire_models() -> set[type[BaseModel]]:
    """Every concrete wire message class defined in daemon.protocol."""
    found: set[type[BaseModel]] = set()
    for value in vars(protocol).values():
        if (
            isinstance(value, type)
            and issubclass(value, protocol.Message)
            and value is not protocol.Message
        ):
            found.add(value)
    return found


def test_every_wire_message_has_a_fuzz_seed() -> None:
    # a new message type in protocol.py must get an example here (so it gets fuzzed too)
    missing = {m.__name__ for m in _wire_models()} - {m.__name__ for m in VALID}
    allowed_unfuzzed = {"PlanMessage", "RevisitReport"}  # daemon -> monitors only, large
    assert missing <= allowed_unfuzzed, f"add a VALID example for {sorted(missing)}"


class Tally:
    """A decoder plus the number of calls, to check accepted + rejected == calls."""

    def __init__(self, model: type[BaseModel]) -> None:
        self.decoder: Decoder[Any] = Decoder(model)
        self.model = model
        self.calls = 0

    def decode(self, payload: Any) -> BaseModel | None:
        self.calls += 1
        result = self.decoder.decode(payload)  # must never raise
        if result is not None:
            assert isinstance(result, self.model)
            again = self.decoder.decode(result.to_bytes())  # type: ignore[attr-defined]
            self.calls += 1
            assert again == result
        return result

    def check(self) -> None:
        assert self.decoder.accepted + self.decoder.rejected_total == self.calls
        assert set(self.decoder.rejected) <= REASONS
        stats = self.decoder.stats()
        assert stats["accepted"] == self.decoder.accepted


json_scalars = (
    st.none()
    | st.booleans()
    | st.integers(min_value=-(2**70), max_value=2**70)
    | st.floats(allow_nan=True, allow_infinity=True)
    | st.text(max_size=40)
)
json_values = st.recursive(
    json_scalars,
    lambda children: (
        st.lists(children, max_size=5) | st.dictionaries(st.text(max_size=12), children, max_size=6)
    ),
    max_leaves=12,
)


def _dumps(value: Any) -> bytes:
    # allow_nan: Python writes NaN/Infinity literals, which a hostile sender may do too
    return json.dumps(value, allow_nan=True).encode()


@pytest.mark.parametrize("model", MODELS, ids=lambda m: m.__name__)
def test_random_bytes_never_escape(model: type[BaseModel]) -> None:
    tally = Tally(model)

    @FUZZ
    @seed(1)
    @given(st.lists(st.binary(max_size=512), min_size=20, max_size=20))
    def run(payloads: list[bytes]) -> None:
        for payload in payloads:
            assert tally.decode(payload) is None or payload.strip().startswith(b"{")

    run()
    assert tally.calls >= 2000
    tally.check()


@pytest.mark.parametrize("model", MODELS, ids=lambda m: m.__name__)
def test_random_json_documents_never_escape(model: type[BaseModel]) -> None:
    tally = Tally(model)

    @FUZZ
    @seed(2)
    @given(st.lists(json_values, min_size=4, max_size=4))
    def run(values: list[Any]) -> None:
        for value in values:
            tally.decode(_dumps(value))

    run()
    tally.check()


@pytest.mark.parametrize("model", MODELS, ids=lambda m: m.__name__)
def test_mutated_valid_messages_never_escape(model: type[BaseModel]) -> None:
    """Start from a valid message; replace, drop or add fields with hostile values."""
    tally = Tally(model)
    base = VALID[model]
    fields = sorted(set(base) | set(model.model_fields))

    @FUZZ
    @seed(3)
    @given(
        st.dictionaries(st.sampled_from(fields), json_values, max_size=4),
        st.lists(st.sampled_from(fields), max_size=2),
        st.dictionaries(st.text(max_size=8), json_scalars, max_size=2),
        st.sampled_from([None, 1, 2, 0, "1", 1.0, -1]),
    )
    def run(replace: dict[str, Any], drop: list[str], extra: dict[str, Any], version: Any) -> None:
        document = {**base, **replace, **extra}
        for name in drop:
            document.pop(name, None)
        if version is not None:
            document["version"] = version
        result = tally.decode(_dumps(document))
        if result is not None:  # whatever got through satisfies the model's own rules
            for name, value in result.model_dump().items():
                if isinstance(value, float):
                    assert math.isfinite(value), f"{model.__name__}.{name} = {value}"

    run()
    tally.check()


@pytest.mark.parametrize("model", MODELS, ids=lambda m: m.__name__)
def test_valid_examples_are_accepted(model: type[BaseModel]) -> None:
    # guards the fuzzers above against only ever exercising the rejection path
    tally = Tally(model)
    assert tally.decode(_dumps(VALID[model])) is not None
    assert tally.decode(_dumps(VALID[model]).decode()) is not None  # str payloads too
    tally.check()


HOSTILE: list[tuple[Any, str]] = [
    (b"", "not_json"),
    (b"\xff\xfe\x00garbage", "not_json"),
    (b"[" * 50_000, "not_json"),  # nesting bomb: the JSON parser's recursion limit
    (b'{"a":' * 20_000, "oversized"),
    (b" " * (MAX_MESSAGE_BYTES + 1), "oversized"),
    (b"1e999", "invalid"),
    (b'{"version": 2}', "wrong_version"),
    (b"null", "invalid"),
    ("\ud800", "invalid"),  # a lone surrogate cannot even be encoded
    (None, "invalid"),
    (3.5, "invalid"),
    (object(), "invalid"),
    (memoryview(b"[1]"), "invalid"),
    (bytearray(b"not json"), "not_json"),
]


@pytest.mark.parametrize("model", MODELS, ids=lambda m: m.__name__)
def test_hostile_payloads_are_rejected_with_their_reason(model: type[BaseModel]) -> None:
    tally = Tally(model)
    for payload, reason in HOSTILE:
        before = tally.decoder.rejected[reason]
        assert tally.decode(payload) is None, repr(payload)[:60]
        assert tally.decoder.rejected[reason] == before + 1, (repr(payload)[:60], reason)
        assert tally.decoder.last_error.startswith(model.__name__)
        assert "\n" not in tally.decoder.last_error  # one line
    tally.check()


@pytest.mark.parametrize("model", [protocol.RobotPose, protocol.Goal, protocol.Clock])
@pytest.mark.parametrize("bad", ["NaN", "Infinity", "-Infinity", "1e400"])
def test_nan_and_inf_numbers_are_rejected(model: type[BaseModel], bad: str) -> None:
    tally = Tally(model)
    document = _dumps(VALID[model]).decode()
    for name, value in VALID[model].items():
        if isinstance(value, float):
            text = document.replace(f'"{name}": {json.dumps(value)}', f'"{name}": {bad}')
            assert text != document
            assert tally.decode(text.encode()) is None, text
    assert tally.decoder.rejected["invalid"] == tally.calls
    tally.check()
