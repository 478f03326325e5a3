"""Pure. A camera frame as the stream decoder yields it: its JPEG header, status and counters."""

from __future__ import annotations

from dataclasses import dataclass
from enum import StrEnum

import cv2
import numpy as np

from formats.jpeg import SOF_MARKERS, SOS, iter_segments, sof_dimensions
from schemas.wire import NinaOrder

MAX_HEADER_BYTES = 4096  # the GAP8 header is 306 B; anything longer is not a header


MAX_BODY_BYTES = 512 * 1024  # a QVGA JPEG is < 30 KB; a body this long means a lost delimiter


_HEADER_MARKERS = frozenset({0xDB, 0xC4, 0xC0, 0xC1, 0xC2, 0xDA, 0xDD, 0xFE, *range(0xE0, 0xF0)})


class FrameStatus(StrEnum):
    """Decode status of one frame (``dronet.CameraFrame.status``)."""

    OK = "ok"
    UNDECODABLE = "undecodable"  # structure broken or the JPEG does not decode
    TRUNCATED = "truncated"  # connection lost inside it, or a connection began inside it
    PHANTOM_SOI = "phantom_soi"  # reserved: phantom SOIs are skipped and counted, never framed
    DUPLICATE_TICK = "duplicate_tick"  # decodes, but carries the previous frame's tick


@dataclass(frozen=True, slots=True)
class JpegHeader:
    """A JPEG header (SOI up to and including the SOS segment) and the image size it declares."""

    data: bytes
    width: int
    height: int


@dataclass(frozen=True, slots=True)
class DecodedFrame:
    """One frame as reassembled from the stream.

    ``jpeg`` is the complete JPEG (header + entropy data + ``FF D9``) for every status except
    ``truncated`` (empty). ``tick`` is the trailer's u64 GPIO tick, ``-1`` when unknown
    (truncated). ``host_receive_ns`` is the time the caller passed with the bytes that completed
    the frame (its tick trailer / footer); ``host_first_byte_ns`` the time passed with the bytes
    holding its first entropy byte (−1: unknown). The GAP8 sends each chunk as soon as it is
    coded and latches the tick after the last one, so the difference measures the encode span.
    """

    seq: int
    tick: int
    epoch: int
    status: FrameStatus
    jpeg: bytes
    host_receive_ns: int
    nina_order: NinaOrder | None
    headerless: bool  # the first body of a connection, completed with a header seen later
    host_first_byte_ns: int = -1
    tickless: bool = False  # a stream without ticks (CPX): ``tick`` is -1, /camera/frame has none


@dataclass(frozen=True, slots=True)
class DecoderCounters:
    """What the decoder saw so far; every anomaly has a counter."""

    bytes_in: int = 0
    frames: int = 0  # frames emitted, any status
    ok: int = 0
    truncated: int = 0  # cut by a lost connection, or a fragment starting mid-frame
    undecodable: int = 0
    phantom_soi: int = 0  # FF D8 that does not start a header (a tick trailer)
    duplicate_tick: int = 0
    gaps: int = 0  # tick steps >= 1.5 typical steps (frames lost upstream)
    missing_frames: int = 0  # estimated frames lost in those gaps
    epochs: int = 0  # times the tick went back (GAP8 reboot)
    headerless: int = 0  # first bodies of a connection completed with a later header
    extra_footers: int = 0  # more than one FF D9 in one body (a merged frame)
    merged: int = 0  # bodies holding more entropy data than one frame (NINA's 12-byte filter)
    discarded_bytes: int = 0  # bytes dropped while resynchronising
    order_a: int = 0
    order_b: int = 0
    no_footer: int = 0  # bodies without FF D9 (NINA lost the footer write), rebuilt
    no_header: int = 0  # runs of RUNAWAY_FACTOR frames' bytes without a header, discarded
    packets: int = 0  # CPX packets read
    empty_chunks: int = 0  # CPX zero-length chunks (a JPEG of an exact multiple of 1020 B)
    bad_packets: int = 0  # CPX packets out of place (a broken length, a header without data)
    buffer_full: int = 0  # CPX frames cut at the streamer's 15 KB encoder buffer (truncated)

    @property
    def anomalies(self) -> int:
        return (
            self.truncated
            + self.undecodable
            + self.phantom_soi
            + self.duplicate_tick
            + self.gaps
            + self.extra_footers
            + self.merged
            + self.no_footer
            + self.no_header
            + self.bad_packets
        )


def jpeg_decodes(jpeg: bytes, width: int, height: int) -> bool:
    """True when OpenCV decodes ``jpeg`` to a ``height``×``width`` image.

    Decoded at 1/8 scale (libjpeg's DCT scaling: every Huffman code is still decoded, only the
    DC of each block is transformed; ~0.1 ms against ~0.2 ms at full size): libjpeg's fatal
    errors (header, tables) are the same at any scale (a test holds the two to the same answer
    on damaged JPEGs), and the size is checked in blocks: ``ceil(height/8)``×``ceil(width/8)``.
    """
    try:
        image = cv2.imdecode(np.frombuffer(jpeg, dtype=np.uint8), cv2.IMREAD_REDUCED_GRAYSCALE_8)
    except cv2.error:  # e.g. a header declaring more pixels than OpenCV allows
        return False
    return image is not None and image.shape[:2] == (-(-height // 8), -(-width // 8))


HEADER_NEED_MORE = -1


HEADER_INVALID = -2


def parse_header(buf: bytes | bytearray, start: int) -> tuple[int, JpegHeader | None]:
    """Parse a JPEG header at ``buf[start:]`` (which must begin with ``FF D8``).

    Returns ``(end, header)`` with ``end`` the offset just past the SOS segment, or
    ``(-1, None)`` when more bytes are needed, or ``(-2, None)`` when these bytes are not a
    header (a phantom SOI).
    """
    pos = start + 2
    size: tuple[int, int] | None = None
    try:
        for marker, offset, end in iter_segments(buf, start):
            if marker not in _HEADER_MARKERS or end - offset < 4:
                return HEADER_INVALID, None
            if end - start > MAX_HEADER_BYTES:
                return HEADER_INVALID, None
            if marker in SOF_MARKERS:
                if end > len(buf):
                    return HEADER_NEED_MORE, None
                if end - offset < 10:
                    return HEADER_INVALID, None
                size = sof_dimensions(buf, offset)
            if marker == SOS:  # the entropy data follows
                if end > len(buf):
                    return HEADER_NEED_MORE, None
                if size is None:
                    return HEADER_INVALID, None
                return end, JpegHeader(bytes(buf[start:end]), size[0], size[1])
            pos = end
    except ValueError:  # no marker where one must be
        return HEADER_INVALID, None
    return (HEADER_NEED_MORE, None) if pos - start < MAX_HEADER_BYTES else (HEADER_INVALID, None)
