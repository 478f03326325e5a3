"""Pure. Decoder of Bitcraze's CPX image stream (``docs/protocols.md`` §5): frames counted in bytes
from each 0xBC image header, all ``tickless``; statuses and counters as for the pulp stream."""

from __future__ import annotations

import re
import struct
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field

from collector.camera.check import ScanResult, scan_entropy
from collector.camera.frame import (
    MAX_BODY_BYTES,
    DecodedFrame,
    DecoderCounters,
    FrameStatus,
    jpeg_decodes,
    parse_header,
)
from schemas.wire import (
    CPX_FUNCTION_APP,
    CPX_IMAGE_HEADER,
    CPX_IMAGE_HEADER_SIZE,
    CPX_IMAGE_MAGIC,
    CPX_JPEG_BUFFER_BYTES,
    CPX_LENGTH_SIZE,
    CPX_MAX_LENGTH,
    CPX_ROUTE_IMAGE,
    CPX_ROUTE_LP,
    CPX_TYPE_JPEG,
    JPEG_EOI,
    JPEG_SOI,
)

_MARKER_IN_ENTROPY = re.compile(rb"\xff[^\x00]")  # stuffing: entropy FF is always FF 00
_ROUTE = CPX_ROUTE_IMAGE & ~CPX_ROUTE_LP
_SIGNATURE = re.compile(  # an image-header packet, LP set or not, for resynchronising
    rb"\x0d\x00[\x23\x63]\x05\xbc", re.DOTALL
)
_DATA_UNIT_BYTES = 260  # the encoder stops a data unit short of a full buffer


@dataclass(slots=True)
class _Frame:
    """The frame being received: its 0xBC header and the data so far."""

    size: int
    jpeg_type: int
    shape: tuple[int, int, int]  # width, height, depth
    data: bytearray = field(default_factory=bytearray)
    # (index in data, host ns) where each data packet's payload starts
    starts: list[tuple[int, int]] = field(default_factory=list)


class CpxDecoder:
    """Incremental decoder: ``feed`` bytes as they arrive, get the frames they complete.

    ``validate(jpeg, width, height)`` decides whether a rebuilt JPEG decodes (default: OpenCV).
    Call :meth:`end_of_connection` when the TCP connection ends (the frame sequence goes on).
    """

    def __init__(self, validate: Callable[[bytes, int, int], bool] = jpeg_decodes) -> None:
        self._validate = validate
        self._buf = bytearray()
        self._base = 0  # stream offset of _buf[0]
        self._pos = 0  # index in _buf of the next packet
        self._aligned = True  # _pos is a packet boundary
        self._feeds: deque[tuple[int, int]] = deque()  # (stream end offset, host ns) per feed
        self._frame: _Frame | None = None
        self._shape: tuple[int, int, int] | None = None  # of the last image header
        self._fragment = 0  # image bytes of this connection before its first image header
        self._seen_header = False  # on this connection
        self._counts = dict.fromkeys(DecoderCounters.__dataclass_fields__, 0)
        self._seq = 0

    @property
    def counters(self) -> DecoderCounters:
        return DecoderCounters(**self._counts)

    def feed(self, data: bytes, host_receive_ns: int) -> list[DecodedFrame]:
        """Add the bytes of one ``recv``; return the frames completed by them, in order."""
        self._counts["bytes_in"] += len(data)
        self._buf += data
        self._feeds.append((self._base + len(self._buf), host_receive_ns))
        frames: list[DecodedFrame] = []
        while self._aligned or self._resync():
            if len(self._buf) - self._pos < CPX_LENGTH_SIZE:
                break
            (length,) = struct.unpack_from("<H", self._buf, self._pos)
            if not 2 <= length <= CPX_MAX_LENGTH:  # not a packet boundary: lost alignment
                self._counts["bad_packets"] += 1
                frames += self._abandon(self._host_ns_at(self._base + self._pos))
                self._aligned = False
                continue
            end = self._pos + CPX_LENGTH_SIZE + length
            if end > len(self._buf):
                break
            route, function = self._buf[self._pos + 2], self._buf[self._pos + 3]
            payload = bytes(self._buf[self._pos + 4 : end])
            start_ns = self._host_ns_at(self._base + self._pos + 4)
            end_ns = self._host_ns_at(self._base + end - 1)
            self._pos = end
            self._counts["packets"] += 1
            if route & ~CPX_ROUTE_LP == _ROUTE and function == CPX_FUNCTION_APP:
                frames += self._packet(payload, start_ns, end_ns)
        self._compact()
        return frames

    def end_of_connection(
        self, host_receive_ns: int, *, deliberate: bool = False
    ) -> list[DecodedFrame]:
        """The connection ended: what was left of a frame is a truncated frame.

        ``deliberate``: we closed it (end of the recording); the partial frame is discarded.
        """
        frames: list[DecodedFrame] = []
        if self._frame is not None and deliberate:
            self._counts["discarded_bytes"] += len(self._frame.data)
            self._frame = None
        frames += self._abandon(host_receive_ns)
        self._counts["discarded_bytes"] += len(self._buf) - self._pos + self._fragment
        self._base += len(self._buf)
        self._buf.clear()
        self._feeds.clear()
        self._pos = self._fragment = 0
        self._aligned = True
        self._seen_header = False
        return frames

    # ------------------------------------------------------------------------------ internals
    def _packet(self, payload: bytes, start_ns: int, end_ns: int) -> list[DecodedFrame]:
        if self._is_image_header(payload):
            frames = self._abandon(start_ns)
            frames += self._close_fragment(start_ns)
            _, width, height, depth, jpeg_type, size = struct.unpack(CPX_IMAGE_HEADER, payload)
            self._seen_header = True
            if size > MAX_BODY_BYTES or width == 0 or height == 0:
                self._counts["bad_packets"] += 1
                return frames
            self._shape = (width, height, depth)
            self._frame = _Frame(size, jpeg_type, self._shape)
            if size == 0:
                frames.append(self._finish(end_ns))
            return frames
        if not payload:
            self._counts["empty_chunks"] += 1
        frame = self._frame
        if frame is None:
            if not self._seen_header:
                self._fragment += len(payload)  # a connection that began mid-frame
            else:  # data after a complete frame, before the next header
                self._counts["bad_packets"] += 1
                self._counts["discarded_bytes"] += len(payload)
            return []
        frame.starts.append((len(frame.data), start_ns))
        frame.data += payload
        if len(frame.data) < frame.size:
            return []
        if len(frame.data) > frame.size:  # a chunk past the announced size
            self._counts["bad_packets"] += 1
            self._counts["discarded_bytes"] += len(frame.data) - frame.size
            del frame.data[frame.size :]
        return [self._finish(end_ns)]

    def _is_image_header(self, payload: bytes) -> bool:
        """A 0xBC header: 11 bytes, the magic, a known type; mid-frame also the previous
        header's shape (an 11-byte final chunk that looks like that is a 2^-56 accident)."""
        if len(payload) != CPX_IMAGE_HEADER_SIZE or payload[0] != CPX_IMAGE_MAGIC:
            return False
        _, width, height, depth, jpeg_type, _ = struct.unpack(CPX_IMAGE_HEADER, payload)
        if jpeg_type > CPX_TYPE_JPEG:
            return False
        return self._frame is None or (width, height, depth) == self._frame.shape

    def _finish(self, host_ns: int) -> DecodedFrame:
        frame, self._frame = self._frame, None
        assert frame is not None
        data = bytes(frame.data)
        if frame.jpeg_type != CPX_TYPE_JPEG or not data.startswith(JPEG_SOI):
            return self._make(FrameStatus.UNDECODABLE, data, host_ns, -1)  # raw: not a JPEG
        end, header = parse_header(data, 0)
        if header is None:
            return self._make(FrameStatus.UNDECODABLE, data, host_ns, -1)
        entropy = data[end:]
        if entropy.endswith(JPEG_EOI):
            entropy = entropy[: -len(JPEG_EOI)]
        else:
            self._counts["no_footer"] += 1
        first_ns = next((t for i, t in reversed(frame.starts) if i <= end), -1)
        jpeg = header.data + entropy + JPEG_EOI
        scan = ScanResult.UNSUPPORTED
        stuffed = _MARKER_IN_ENTROPY.search(entropy) is None
        if stuffed:
            scan = scan_entropy(header.data, entropy)
            if scan is ScanResult.EXTRA:
                self._counts["merged"] += 1
        if scan in (ScanResult.SHORT, ScanResult.INVALID):
            if len(entropy) >= CPX_JPEG_BUFFER_BYTES - _DATA_UNIT_BYTES:
                self._counts["buffer_full"] += 1
            return self._make(FrameStatus.TRUNCATED, b"", host_ns, first_ns)
        if scan is ScanResult.EXTRA or not (
            stuffed and self._validate(jpeg, header.width, header.height)
        ):
            return self._make(FrameStatus.UNDECODABLE, jpeg, host_ns, first_ns)
        return self._make(FrameStatus.OK, jpeg, host_ns, first_ns)

    def _abandon(self, host_ns: int) -> list[DecodedFrame]:
        """The frame in progress will not complete: a truncated frame."""
        if self._frame is None:
            return []
        self._frame = None
        return [self._make(FrameStatus.TRUNCATED, b"", host_ns, -1)]

    def _close_fragment(self, host_ns: int) -> list[DecodedFrame]:
        """The bytes before a connection's first header were the end of a frame: truncated."""
        if not self._fragment:
            return []
        self._fragment = 0
        return [self._make(FrameStatus.TRUNCATED, b"", host_ns, -1)]

    def _make(self, status: FrameStatus, jpeg: bytes, host_ns: int, first_ns: int) -> DecodedFrame:
        frame = DecodedFrame(
            self._seq, -1, 0, status, jpeg, host_ns, None, False, first_ns, tickless=True
        )
        self._seq += 1
        self._counts["frames"] += 1
        self._counts[status.value] += 1
        return frame

    def _resync(self) -> bool:
        """Find the next image-header packet; False when the buffer holds none yet."""
        found = _SIGNATURE.search(self._buf, self._pos)
        keep = found.start() if found else max(self._pos, len(self._buf) - 4)
        self._counts["discarded_bytes"] += keep - self._pos
        self._pos = keep
        self._aligned = found is not None
        return self._aligned

    def _host_ns_at(self, offset: int) -> int:
        """Host time of the feed that delivered stream byte ``offset``."""
        for end, host_ns in self._feeds:
            if end > offset:
                return host_ns
        return self._feeds[-1][1]

    def _compact(self) -> None:
        if self._pos > 0:
            del self._buf[: self._pos]
            self._base += self._pos
            self._pos = 0
        while len(self._feeds) > 1 and self._feeds[0][0] <= self._base:
            self._feeds.popleft()
