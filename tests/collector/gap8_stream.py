"""A slow, obviously correct writer of the GAP8/NINA byte stream: the oracle of the decoder tests.

Written from ``docs/protocols.md`` §1.4, independently of the emulator.
"""

from __future__ import annotations

import struct

import cv2
import numpy as np

from schemas.wire import NinaOrder


def split_jpeg(jpeg: bytes) -> tuple[bytes, bytes]:
    """(header through SOS, entropy data) of a baseline JPEG ending in FF D9."""
    assert jpeg[:2] == b"\xff\xd8" and jpeg[-2:] == b"\xff\xd9"
    pos = 2
    while True:
        marker = jpeg[pos + 1]
        (length,) = struct.unpack_from(">H", jpeg, pos + 2)
        pos += 2 + length
        if marker == 0xDA:
            return jpeg[:pos], jpeg[pos:-2]


def encode_gray(image: np.ndarray, quality: int = 50) -> bytes:
    ok, buf = cv2.imencode(".jpg", image, [cv2.IMWRITE_JPEG_QUALITY, quality])
    assert ok
    return bytes(buf)


def random_jpeg(rng: np.random.Generator, width: int = 48, height: int = 32) -> bytes:
    image = rng.integers(0, 256, size=(height, width), dtype=np.uint8)
    return encode_gray(image)


def chunk(entropy: bytes, sizes: list[int]) -> list[bytes]:
    """Cut entropy into chunks of the given sizes (the last chunk takes the rest, >= 1 B)."""
    out, pos = [], 0
    for size in sizes:
        if pos + size >= len(entropy):
            break
        out.append(entropy[pos : pos + size])
        pos += size
    out.append(entropy[pos:])
    return out


def frame_writes(
    header: bytes, entropy: bytes, tick: int, order: NinaOrder, chunk_sizes: list[int]
) -> list[bytes]:
    """The NINA's send() calls for one frame, header (of the *next* frame) last."""
    chunks = chunk(entropy, chunk_sizes)
    final = chunks[-1] + struct.pack("<Q", tick)
    if order is NinaOrder.A:
        return [*chunks[:-1], b"\xff\xd9", final, header]
    return [*chunks[:-1], final, b"\xff\xd9", header]


def stream_writes(
    jpegs: list[bytes], ticks: list[int], order: NinaOrder, chunk_sizes: list[int] | None = None
) -> list[bytes]:
    """A boot-time stream: the first frame has no header in front of it."""
    writes: list[bytes] = []
    for jpeg, tick in zip(jpegs, ticks, strict=True):
        header, entropy = split_jpeg(jpeg)
        writes += frame_writes(header, entropy, tick, order, chunk_sizes or [800, 1000, 770])
    return writes
