"""The GAP8 JPEG layout (aideck-stream.md §1.3) and the chunking of §1.3 / §1.4."""

from __future__ import annotations

import cv2
import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from firmware_stubs.jpeg import encode_gap8, split_chunks


def _frame(seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    base: np.ndarray = cv2.resize(rng.integers(0, 255, (31, 41), dtype=np.uint8), (324, 244))
    noisy: np.ndarray = np.clip(base.astype(np.int16) + rng.integers(-8, 8, base.shape), 0, 255)
    return noisy.astype(np.uint8)


def test_header_is_306_bytes_in_the_gap8_layout() -> None:
    header = encode_gap8(_frame(0)).header
    assert len(header) == 306
    assert header[:2] == b"\xff\xd8"  # SOI
    assert header[2:7] == b"\xff\xdb\x00\x43\x00"  # DQT, one 8-bit table 0
    assert header[71:75] == b"\xff\xc4\x00\xd2"  # one DHT segment, both tables
    assert header[75] == 0x00 and header[75 + 29] == 0x10  # DC table 0, then AC table 0
    assert header[283:296] == bytes.fromhex("ffc0000b0800f4014401002200")  # SOF0 244x324
    assert header[296:] == bytes.fromhex("ffda0008010000003f00")  # SOS
    assert b"\xff\xe0" not in header  # no APP0/JFIF
    assert header.count(b"\xff\xd8") == 1 and b"\xff\xd9" not in header


def test_header_is_constant_and_frames_decode_to_244x324() -> None:
    a, b = encode_gap8(_frame(1)), encode_gap8(_frame(2))
    assert a.header == b.header
    for enc, src in ((a, _frame(1)), (b, _frame(2))):
        assert b"\xff\xd8" not in enc.entropy and b"\xff\xd9" not in enc.entropy
        image = cv2.imdecode(np.frombuffer(enc.to_jpeg(), np.uint8), cv2.IMREAD_UNCHANGED)
        assert image is not None
        assert image.shape == (244, 324) and image.dtype == np.uint8
        assert np.abs(image.astype(int) - src).mean() < 6  # it is the same picture


@settings(max_examples=200, deadline=None)
@given(size=st.integers(1, 40_000), seed=st.integers(0, 2**32 - 1))
def test_chunks_cover_the_entropy_and_non_final_are_765_to_1024(size: int, seed: int) -> None:
    chunks = split_chunks(size, np.random.default_rng(seed))
    assert sum(chunks) == size
    assert all(765 <= c <= 1024 for c in chunks[:-1])
    assert 1 <= chunks[-1] <= 1024
