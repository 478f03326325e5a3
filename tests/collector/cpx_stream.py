"""A slow, obviously correct writer of the CPX image stream: the oracle of the CPX decoder tests.

Written from ``docs/protocols.md`` §5, independently of the emulator.
"""

from __future__ import annotations

import struct

from tests.collector.gap8_stream import split_jpeg

ROUTE = 0x63  # GAP8 -> host, LP set
FUNCTION = 0x05  # APP


def packet(payload: bytes, route: int = ROUTE, function: int = FUNCTION) -> bytes:
    """One CPX packet on TCP: u16 LE length of route + function + payload, then those."""
    return struct.pack("<HBB", len(payload) + 2, route, function) + payload


def image_header(size: int, kind: int = 1, width: int = 324, height: int = 244) -> bytes:
    return struct.pack("<BHHBBI", 0xBC, width, height, 1, kind, size)


def frame_packets(jpeg: bytes, chunk: int = 1020) -> list[bytes]:
    """What the wifi-img-streamer sends for one JPEG: the image header, the JPEG header, the
    entropy data in chunks of ``chunk`` bytes (and an empty one after an exact multiple), the
    footer."""
    header, entropy = split_jpeg(jpeg)
    out = [packet(image_header(len(jpeg))), packet(header)]
    offset = 0
    while True:
        size = min(chunk, len(entropy) - offset)
        out.append(packet(entropy[offset : offset + size]))
        offset += size
        if size < chunk:
            break
    out.append(packet(b"\xff\xd9"))
    return out


def stream(jpegs: list[bytes]) -> bytes:
    return b"".join(b"".join(frame_packets(j)) for j in jpegs)
