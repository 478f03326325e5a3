"""Pure. JPEG bytes <-> grayscale arrays, and the one walk over a JPEG header's marker segments
(the frame size read from SOF without decoding)."""

from __future__ import annotations

import struct
from collections.abc import Iterator

import cv2
import numpy as np
from numpy.typing import NDArray

SOF_MARKERS = frozenset(
    {0xC0, 0xC1, 0xC2, 0xC3, 0xC5, 0xC6, 0xC7, 0xC9, 0xCA, 0xCB, 0xCD, 0xCE, 0xCF}
)
SOS = 0xDA
_FILL = 0xFF
_STANDALONE = frozenset({0x01, *range(0xD0, 0xD8)})


Segment = tuple[int, int, int]  # (marker, offset of its FF, end just past the segment)


def iter_segments(buf: bytes | bytearray, start: int = 0) -> Iterator[Segment]:
    """The marker segments ``(marker, offset, end)`` after the SOI at ``buf[start]``, up to and
    including SOS.

    Stops where fewer than 4 bytes are left (the caller tells a cut header by the missing SOS).
    A fill byte (``FF FF``) is a 1-byte segment, a standalone marker (TEM, RSTn) a 2-byte one;
    any other ends where its length field says (unchecked). ValueError at a byte that is no
    marker.
    """
    pos, n = start + 2, len(buf)
    while pos + 4 <= n:
        if buf[pos] != 0xFF:
            raise ValueError(f"bad JPEG marker at byte {pos}")
        marker = buf[pos + 1]
        if marker == _FILL:
            end = pos + 1
        elif marker in _STANDALONE:
            end = pos + 2
        else:
            end = pos + 2 + (buf[pos + 2] << 8 | buf[pos + 3])
        yield marker, pos, end
        if marker == SOS:
            return
        pos = end


def sof_dimensions(buf: bytes | bytearray, offset: int) -> tuple[int, int]:
    """(width, height) of the SOFn segment at ``offset``, whose first 9 bytes are in ``buf``."""
    height, width = struct.unpack_from(">HH", buf, offset + 5)
    return width, height


def jpeg_dimensions(jpeg: bytes) -> tuple[int, int]:
    """(width, height) from the first SOFn segment; ValueError when there is none.

    The GAP8 header is ``FF D8``, DQT, DHT, then ``FF C0 00 0B 08 00 F4 01 44``: 244 rows,
    324 columns.
    """
    if jpeg[:2] != b"\xff\xd8":
        raise ValueError("not a JPEG (no SOI)")
    for marker, offset, _ in iter_segments(jpeg):
        if marker in SOF_MARKERS:
            if offset + 9 > len(jpeg):
                break
            return sof_dimensions(jpeg, offset)
    raise ValueError("no SOF segment in JPEG header")


def decode_gray(jpeg: bytes) -> NDArray[np.uint8]:
    """JPEG bytes -> (H, W) uint8; raises ValueError for undecodable bytes."""
    try:
        image = cv2.imdecode(np.frombuffer(jpeg, dtype=np.uint8), cv2.IMREAD_GRAYSCALE)
    except cv2.error as err:  # e.g. a header declaring more pixels than OpenCV allows
        raise ValueError(f"undecodable JPEG ({err})") from err
    if image is None:
        raise ValueError("undecodable JPEG")
    return np.asarray(image, dtype=np.uint8)


def encode_jpeg(image: NDArray[np.uint8], quality: int) -> bytes:
    ok, encoded = cv2.imencode(
        ".jpg", np.ascontiguousarray(image), [cv2.IMWRITE_JPEG_QUALITY, quality]
    )
    if not ok:
        raise ValueError(f"cannot encode an image of shape {image.shape!r}")
    return bytes(encoded.tobytes())
