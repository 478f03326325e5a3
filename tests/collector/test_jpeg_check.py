"""The Huffman walk that tells a complete frame from a fragment OpenCV would silently fill."""

from __future__ import annotations

import numpy as np
import pytest

from collector.camera.check import ScanResult, scan_entropy
from tests.collector.gap8_stream import encode_gray, random_jpeg, split_jpeg


@pytest.fixture(scope="module")
def corridor() -> tuple[bytes, bytes]:
    y, x = np.mgrid[0:244, 0:324]
    image = np.clip(80 + 60 * np.sin(x / 30.0) + 40 * y / 244.0, 0, 255).astype(np.uint8)
    return split_jpeg(encode_gray(image))


def test_complete_frames_are_complete(corridor: tuple[bytes, bytes]) -> None:
    assert scan_entropy(*corridor) is ScanResult.COMPLETE
    rng = np.random.default_rng(0)
    for _ in range(5):
        assert scan_entropy(*split_jpeg(random_jpeg(rng, 40, 24))) is ScanResult.COMPLETE


@pytest.mark.parametrize("cut", [1, 10, 100, 700])
def test_a_frame_missing_its_end_is_short(corridor: tuple[bytes, bytes], cut: int) -> None:
    header, entropy = corridor
    assert scan_entropy(header, entropy[:-cut]) is ScanResult.SHORT


# A connection begins on a chunk boundary (>= 765 B into the frame). Huffman codes resynchronise,
# so a fragment missing only a few bytes of a smooth image can pass; a chunk cannot.
@pytest.mark.parametrize("start", [765, 800, 1024, 1500, 3000])
def test_a_frame_missing_its_start_is_not_complete(
    corridor: tuple[bytes, bytes], start: int
) -> None:
    header, entropy = corridor
    assert scan_entropy(header, entropy[start:]) in (ScanResult.SHORT, ScanResult.INVALID)


def test_two_frames_merged_have_extra_data(corridor: tuple[bytes, bytes]) -> None:
    header, entropy = corridor
    assert scan_entropy(header, entropy + entropy) is ScanResult.EXTRA


def test_a_header_without_huffman_tables_cannot_tell() -> None:
    header = bytes.fromhex(
        "FFD8 FFC0000B08000200030101 2200 FFDA000801010000 3F00".replace(" ", "")
    )
    assert scan_entropy(header, b"\x12\x34") is ScanResult.UNSUPPORTED
