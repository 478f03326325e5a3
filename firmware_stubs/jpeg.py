"""Pure. JPEG in the GAP8's layout: libjpeg's entropy data behind the GAP8's constant 306-byte
header (``FF D8``, DQT, Annex K DHT, SOF0 244×324, SOS; no APP0)."""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from firmware_stubs.errors import EmulatorError
from schemas.wire import IMAGE_HEIGHT, IMAGE_WIDTH, JPEG_EOI, JPEG_HEADER_SIZE, JPEG_SOI

JPEG_QUALITY = 50

# Annex K.3: luminance DC and AC Huffman tables (code-length counts, then symbols).
_DC_BITS = bytes([0, 1, 5, 1, 1, 1, 1, 1, 1, 0, 0, 0, 0, 0, 0, 0])
_DC_VALS = bytes(range(12))
_AC_BITS = bytes([0, 2, 1, 3, 3, 2, 4, 3, 5, 5, 4, 4, 0, 0, 1, 0x7D])
_AC_VALS = bytes.fromhex(
    "01020300041105122131410613516107227114328191a1082342b1c11552d1f02433627282090a161718191a"
    "25262728292a3435363738393a434445464748494a535455565758595a636465666768696a737475767778"
    "797a838485868788898a92939495969798999aa2a3a4a5a6a7a8a9aab2b3b4b5b6b7b8b9bac2c3c4c5c6c7"
    "c8c9cad2d3d4d5d6d7d8d9dae1e2e3e4e5e6e7e8e9eaf1f2f3f4f5f6f7f8f9fa"
)
DHT_SEGMENT = b"\xff\xc4\x00\xd2" + b"\x00" + _DC_BITS + _DC_VALS + b"\x10" + _AC_BITS + _AC_VALS
SOF0_SEGMENT = bytes.fromhex("ffc0000b0800f40144010022" + "00")
SOS_SEGMENT = bytes.fromhex("ffda000801000000" + "3f00")


@dataclass(frozen=True, slots=True)
class GapJpeg:
    """One encoded frame: the shared header and this frame's entropy-coded bytes."""

    header: bytes  # 306 B, identical for every frame of one quality
    entropy: bytes  # no SOI, no EOI; FF stuffed as FF 00

    def to_jpeg(self) -> bytes:
        """The complete JPEG a receiver reassembles: header + entropy + ``FF D9``."""
        return self.header + self.entropy + JPEG_EOI


def _segments(data: bytes) -> tuple[dict[int, list[bytes]], int]:
    """Marker segments before the scan data, and the offset where the entropy data starts."""
    if data[:2] != JPEG_SOI:
        raise EmulatorError(f"libjpeg output does not start with SOI: {data[:4]!r}")
    found: dict[int, list[bytes]] = {}
    i = 2
    while i + 4 <= len(data):
        if data[i] != 0xFF:
            raise EmulatorError(f"unexpected byte {data[i]:#x} at {i} in the JPEG header")
        marker = data[i + 1]
        length = int.from_bytes(data[i + 2 : i + 4], "big")
        found.setdefault(marker, []).append(data[i : i + 2 + length])
        i += 2 + length
        if marker == 0xDA:
            return found, i
    raise EmulatorError("libjpeg output has no SOS segment")


def encode_gap8(image: np.ndarray, quality: int = JPEG_QUALITY) -> GapJpeg:
    """Encode a (244, 324) uint8 frame; the header is rebuilt in the GAP8 layout."""
    if image.shape != (IMAGE_HEIGHT, IMAGE_WIDTH) or image.dtype != np.uint8:
        raise EmulatorError(f"frame must be uint8 {(IMAGE_HEIGHT, IMAGE_WIDTH)}, got {image.shape}")
    ok, buf = cv2.imencode(
        ".jpg", image, [cv2.IMWRITE_JPEG_QUALITY, quality, cv2.IMWRITE_JPEG_OPTIMIZE, 0]
    )
    if not ok:
        raise EmulatorError("cv2.imencode failed on a frame")
    data = buf.tobytes()
    found, scan_start = _segments(data)
    (dqt,) = found[0xDB]
    if len(dqt) != 69:
        raise EmulatorError(f"expected one 8-bit luminance DQT (69 B), got {len(dqt)} B")
    if data[-2:] != JPEG_EOI:
        raise EmulatorError("libjpeg output does not end with EOI")
    header = JPEG_SOI + dqt + DHT_SEGMENT + SOF0_SEGMENT + SOS_SEGMENT
    if len(header) != JPEG_HEADER_SIZE:
        raise EmulatorError(f"GAP8 header is {len(header)} B, expected {JPEG_HEADER_SIZE}")
    return GapJpeg(header, data[scan_start:-2])


def split_chunks(size: int, rng: np.random.Generator) -> list[int]:
    """Chunk sizes the FC encoder produces for ``size`` entropy bytes.

    It keeps coding blocks while ≥ 260 B of its 1024-B buffer remain, so non-final chunks are
    765–1024 B, mostly 770–800; the final chunk holds the rest (≥ 1 B).
    """
    chunks = []
    remaining = size
    while remaining > 1024:
        chunk = 765 + min(int(rng.exponential(18.0)), 259)
        chunk = min(chunk, remaining - 1)
        chunks.append(chunk)
        remaining -= chunk
    chunks.append(remaining)
    return chunks
