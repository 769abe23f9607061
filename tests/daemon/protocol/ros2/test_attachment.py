"""rmw_zenoh attachments: layout, round trip, errors, GIDs (XXH3-128) and duplicate filtering."""

from __future__ import annotations

import struct

import pytest

from fare_patrol.daemon.protocol.ros2 import (
    Attachment,
    AttachmentError,
    DuplicateFilter,
    SequenceCounter,
    gid_of,
    parse_attachment,
)


def test_layout_is_two_int64_a_leb128_length_and_16_bytes() -> None:
    gid = bytes(range(16, 32))
    raw = Attachment(7, 1_700_000_000_123_456_789, gid).to_bytes()
    assert len(raw) == 33
    assert raw[:8] == (7).to_bytes(8, "little")
    assert raw[8:16] == (1_700_000_000_123_456_789).to_bytes(8, "little")
    assert raw[16] == 0x10 and raw[17:] == gid
    assert parse_attachment(raw) == Attachment(7, 1_700_000_000_123_456_789, gid)


@pytest.mark.parametrize(
    ("raw", "match"),
    [
        (None, "no attachment"),
        (b"", "0 bytes"),
        (b"\x00" * 32, "32 bytes"),
        (struct.pack("<qqB16s", 1, 0, 15, bytes(16)), "length prefix is 15"),
        (struct.pack("<qqB16s", -1, 0, 16, bytes(16)), "negative sequence"),
    ],
)
def test_malformed_attachments_are_one_clear_error(raw: bytes | None, match: str) -> None:
    with pytest.raises(AttachmentError, match=match):
        parse_attachment(raw)


def test_gid_is_xxh3_128_of_the_token_key_low_half_first() -> None:
    # XXH3-128 of the empty input is 99aa06d3014798d86001c324468d497f (xxHash's test vector);
    # rmw_zenoh copies low64 then high64 in host (little-endian) order
    assert gid_of("") == bytes.fromhex("99aa06d3014798d86001c324468d497f")[::-1]
    assert gid_of("@ros2_lv/0/a") != gid_of("@ros2_lv/0/b")
    assert len(gid_of("@ros2_lv/0/a")) == 16


def test_sequence_numbers_increase_and_duplicates_are_refused() -> None:
    counter = SequenceCounter(gid_of("client"))
    first, second = counter.next(10), counter.next(11)
    assert (first.sequence_number, second.sequence_number) == (1, 2)
    seen = DuplicateFilter(capacity=2)
    assert not seen.seen(first) and not seen.seen(second)
    assert seen.seen(first)
    other_client = Attachment(1, 10, gid_of("other"))
    assert not seen.seen(other_client)  # same sequence, another GID
