"""The one JPEG marker walk (formats.jpeg.iter_segments) on annotated byte literals."""

from __future__ import annotations

import pytest

from formats.jpeg import iter_segments, jpeg_dimensions

HEADER = bytes.fromhex(
    "FFD8"  # SOI
    "FFFE 0004 4142"  # COM, length 4 ("AB"), offset 2
    "FF"  # a fill byte before the next marker, offset 8
    "FFD0"  # RST0, standalone, offset 9
    "FFC0 000B 08 00F4 0144 01 0111 00"  # SOF0: 244 rows, 324 columns, offset 11
    "FFDA 0008 01 0100 003F 00"  # SOS, offset 24
    "1234"  # entropy data: never walked
)


def test_the_walk_yields_each_segment_up_to_sos() -> None:
    assert list(iter_segments(HEADER)) == [
        (0xFE, 2, 8),
        (0xFF, 8, 9),
        (0xD0, 9, 11),
        (0xC0, 11, 24),
        (0xDA, 24, 34),
    ]
    assert jpeg_dimensions(HEADER) == (324, 244)


def test_the_walk_starts_at_an_offset_and_stops_where_bytes_run_out() -> None:
    assert [s[0] for s in iter_segments(b"\x00\x00" + HEADER[:14], 2)] == [0xFE, 0xFF, 0xD0]


def test_a_byte_that_is_no_marker_is_refused() -> None:
    with pytest.raises(ValueError, match="bad JPEG marker at byte 2"):
        list(iter_segments(bytes.fromhex("FFD8 2A00 0000")))
    with pytest.raises(ValueError, match="no SOF"):
        jpeg_dimensions(bytes.fromhex("FFD8 FFDA 0002 0000"))
