"""Pure. Bitcraze's wifi-img-streamer on the GAP8 (``docs/protocols.md`` §5): one JPEG encoded into
the 15 KB buffer, then sent as CPX packets (0xBC header, JPEG header, 1020-B chunks, footer)."""

from __future__ import annotations

import struct
from dataclasses import dataclass

from schemas.wire import (
    CPX_FUNCTION_APP,
    CPX_IMAGE_HEADER,
    CPX_IMAGE_MAGIC,
    CPX_MAX_CHUNK,
    CPX_ROUTE_IMAGE,
    CPX_TYPE_JPEG,
    IMAGE_HEIGHT,
    IMAGE_WIDTH,
    JPEG_EOI,
)


def cpx_packet(payload: bytes) -> bytes:
    """One GAP8 → host APP packet: u16 LE length (2 + payload), route, function, payload."""
    return struct.pack("<HBB", len(payload) + 2, CPX_ROUTE_IMAGE, CPX_FUNCTION_APP) + payload


@dataclass(frozen=True, slots=True)
class CpxFrame:
    """What the streamer sends for one encoded image and why it is damaged ("" = intact)."""

    packets: list[bytes]
    damage: str
    carry: bytes  # encoder output left over for the next frame (a full buffer)
    lost_empty_chunk: bool = False


def cpx_frame(
    header: bytes,
    entropy: bytes,
    *,
    buffer_bytes: int,
    carry: bytes = b"",
    drop_empty_chunk: bool = False,
) -> CpxFrame:
    """The packets of one JPEG frame. A frame over ``buffer_bytes`` is cut there (the encoder's
    "not finished" is ignored) and the rest comes out at the start of the next frame (whose own
    overflow is dropped: the emulated encoder starts afresh after one shifted frame)."""
    damage = "cpx_shifted" if carry else ""
    data = carry + entropy
    left = b""
    if len(data) > buffer_bytes:
        data, left = data[:buffer_bytes], b"" if carry else data[buffer_bytes:]
        damage = damage or "cpx_buffer_full"
    size = len(header) + len(data) + len(JPEG_EOI)
    info = struct.pack(
        CPX_IMAGE_HEADER, CPX_IMAGE_MAGIC, IMAGE_WIDTH, IMAGE_HEIGHT, 1, CPX_TYPE_JPEG, size
    )
    packets = [cpx_packet(info), cpx_packet(header)]
    offset = 0
    lost = False
    while True:  # the streamer's do-while: stops on the first chunk shorter than the MTU
        chunk = data[offset : offset + CPX_MAX_CHUNK]
        offset += len(chunk)
        if chunk or not drop_empty_chunk:
            packets.append(cpx_packet(chunk))
        else:
            lost = True
        if len(chunk) < CPX_MAX_CHUNK:
            break
    packets.append(cpx_packet(JPEG_EOI))
    return CpxFrame(packets, damage, left, lost)
