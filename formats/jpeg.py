"""Pure. JPEG bytes <-> grayscale arrays, and the frame size read from the SOF header.

:func:`jpeg_dimensions` reads width and height without decoding the entropy data, so original
frames are exported as received (never re-encoded) at the cost of a header scan.
"""

from __future__ import annotations

import cv2
import numpy as np
from numpy.typing import NDArray

_SOF_MARKERS = frozenset(
    {0xC0, 0xC1, 0xC2, 0xC3, 0xC5, 0xC6, 0xC7, 0xC9, 0xCA, 0xCB, 0xCD, 0xCE, 0xCF}
)
_STANDALONE = frozenset({0x01, *range(0xD0, 0xD8)})


def jpeg_dimensions(jpeg: bytes) -> tuple[int, int]:
    """(width, height) from the first SOFn segment; ValueError when there is none.

    The GAP8 header is ``FF D8``, DQT, DHT, then ``FF C0 00 0B 08 00 F4 01 44``: 244 rows,
    324 columns.
    """
    if jpeg[:2] != b"\xff\xd8":
        raise ValueError("not a JPEG (no SOI)")
    i, n = 2, len(jpeg)
    while i + 4 <= n:
        if jpeg[i] != 0xFF:
            raise ValueError(f"bad JPEG marker at byte {i}")
        marker = jpeg[i + 1]
        if marker == 0xFF:  # fill byte
            i += 1
            continue
        if marker in _STANDALONE:
            i += 2
            continue
        length = int.from_bytes(jpeg[i + 2 : i + 4], "big")
        if marker in _SOF_MARKERS:
            if i + 9 > n:
                break
            height = int.from_bytes(jpeg[i + 5 : i + 7], "big")
            width = int.from_bytes(jpeg[i + 7 : i + 9], "big")
            return width, height
        if marker == 0xDA:  # start of scan before any SOF
            break
        i += 2 + length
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
