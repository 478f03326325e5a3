"""Pure. Decoder of the AI-deck TCP byte stream (``docs/protocols.md``): bytes and host ns in,
frames and counters out; the header is the frame delimiter, JPEGs rebuilt byte for byte."""

from __future__ import annotations

import re
import struct
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field

from collector.camera.check import ScanResult, scan_entropy
from collector.camera.frame import (
    HEADER_NEED_MORE,
    MAX_BODY_BYTES,
    DecodedFrame,
    DecoderCounters,
    FrameStatus,
    JpegHeader,
    jpeg_decodes,
    parse_header,
)
from schemas.wire import JPEG_EOI, JPEG_SOI, TICK_TRAILER_SIZE, NinaOrder

_MARKER_IN_ENTROPY = re.compile(rb"\xff[^\x00]")  # stuffing: entropy FF is always FF 00
_GAP_FACTOR = 1.5  # a tick step this many typical steps or more counts as a gap
RUNAWAY_FACTOR = 12  # a body this many typical frames long has lost its delimiters
MIN_RUNAWAY_BYTES = 64 * 1024


# last tick, typical step, epoch, gaps, missing frames, epochs, typical size
_TickHistory = tuple[int | None, float | None, int, int, int, int, float | None]


@dataclass(slots=True)
class _Counts:
    """Mutable twin of :class:`DecoderCounters`."""

    values: dict[str, int] = field(
        default_factory=lambda: dict.fromkeys(DecoderCounters.__dataclass_fields__, 0)
    )

    def add(self, name: str, n: int = 1) -> None:
        self.values[name] += n

    def freeze(self) -> DecoderCounters:
        return DecoderCounters(**self.values)


class StreamDecoder:
    """Incremental decoder: ``feed`` bytes as they arrive, get the frames they complete.

    ``validate(jpeg, width, height)`` decides whether a reassembled JPEG decodes (default:
    OpenCV). Call :meth:`end_of_connection` when the TCP connection ends; the decoder keeps the
    header it learned, the tick history (epochs, duplicates, gaps) and the frame sequence.
    """

    def __init__(self, validate: Callable[[bytes, int, int], bool] = jpeg_decodes) -> None:
        self._validate = validate
        self._buf = bytearray()
        self._base = 0  # stream offset of _buf[0]
        self._body_start = 0  # index in _buf where the current body starts
        self._scan = 0  # index in _buf where the next SOI search starts
        self._in_body = False  # a header has been seen on this connection
        self._feeds: deque[tuple[int, int]] = deque()  # (stream end offset, host ns) per feed
        self._header: JpegHeader | None = None
        self._pending: tuple[bytes, int, int] | None = None  # headerless body, header unknown
        self._counts = _Counts()
        self._seq = 0
        self._epoch = 0
        self._last_tick: int | None = None
        self._typical_step: float | None = None
        self._typical_size: float | None = None  # entropy bytes of a good frame (running mean)
        self.nina_order: NinaOrder | None = None

    @property
    def counters(self) -> DecoderCounters:
        return self._counts.freeze()

    @property
    def header(self) -> JpegHeader | None:
        return self._header

    def feed(self, data: bytes, host_receive_ns: int) -> list[DecodedFrame]:
        """Add the bytes of one ``recv``; return the frames completed by them, in order."""
        self._counts.add("bytes_in", len(data))
        self._buf += data
        self._feeds.append((self._base + len(self._buf), host_receive_ns))
        frames: list[DecodedFrame] = []
        while True:
            soi = self._buf.find(JPEG_SOI, self._scan)
            if soi < 0:
                # keep a trailing FF: it may be the first half of an SOI split across reads
                self._scan = max(self._body_start, len(self._buf) - 1)
                break
            end, header = parse_header(self._buf, soi)
            if end == HEADER_NEED_MORE:
                self._scan = soi
                break
            if header is None:
                self._counts.add("phantom_soi")
                self._scan = soi + 1
                continue
            frames += self._close_body(soi)
            if self._header is None or self._header.data != header.data:
                self._header = header
            if self._pending is not None:
                body, host_ns, first_ns = self._pending
                frames += self._emit(body, host_ns, first_ns, headerless=True)
                self._pending = None
            self._body_start = self._scan = end
            self._in_body = True
        self._guard_runaway_body()
        self._compact()
        return frames

    def end_of_connection(
        self, host_receive_ns: int, *, deliberate: bool = False
    ) -> list[DecodedFrame]:
        """The connection ended: what was left of a frame is a truncated frame.

        ``deliberate``: we closed it (end of the recording); the partial frame is discarded.
        """
        frames: list[DecodedFrame] = []
        leftover = len(self._buf) - self._body_start
        if deliberate:
            self._counts.add("discarded_bytes", max(leftover, 0))
        elif self._pending is not None or (self._in_body and leftover > 0):
            frames.append(self._make(-1, FrameStatus.TRUNCATED, b"", host_receive_ns, None, False))
            self._counts.add("truncated")
        elif leftover > 0:
            self._counts.add("discarded_bytes", leftover)
        self._pending = None
        self._base += len(self._buf)
        self._buf.clear()
        self._feeds.clear()
        self._body_start = self._scan = 0
        self._in_body = False
        return frames

    # ------------------------------------------------------------------------------ internals
    def _close_body(self, soi: int) -> list[DecodedFrame]:
        """The header at ``soi`` ends the current body (if any)."""
        body = bytes(self._buf[self._body_start : soi])
        if not body:
            return []
        host_ns = self._host_ns_at(self._base + soi - 1)
        first_ns = self._host_ns_at(self._base + self._body_start)
        if self._in_body:
            return self._emit(body, host_ns, first_ns, headerless=False)
        if self._header is None:
            self._pending = (body, host_ns, first_ns)  # first frame after boot: wait for header
            return []
        return self._emit(body, host_ns, first_ns, headerless=True)

    def _emit(
        self, body: bytes, host_ns: int, first_ns: int = -1, *, headerless: bool
    ) -> list[DecodedFrame]:
        assert self._header is not None  # callers only emit once a header is known
        if headerless:
            self._counts.add("headerless")
        if len(body) <= TICK_TRAILER_SIZE:
            self._counts.add("undecodable")
            return [self._make(-1, FrameStatus.UNDECODABLE, b"", host_ns, None, headerless)]
        order, entropy, trailer = self._split_body(body)
        (tick,) = struct.unpack("<Q", trailer)
        history = self._tick_history()
        status = self._tick_status(tick)
        distrust = self._epoch != history[2] or self._counts.values["gaps"] != history[3]
        jpeg = self._header.data + entropy + JPEG_EOI
        typical_size = self._typical_size
        scan = ScanResult.UNSUPPORTED
        stuffed = _MARKER_IN_ENTROPY.search(entropy) is None  # else a marker: undecodable
        if stuffed:
            # OpenCV "decodes" a truncated scan, a fragment (a connection that began mid-frame)
            # or two merged frames (NINA dropped a 4-B final chunk with its footer and header)
            # without telling: walk the Huffman codes
            scan = scan_entropy(self._header.data, entropy)
            if scan is ScanResult.EXTRA:
                self._counts.add("merged")
        if scan in (ScanResult.SHORT, ScanResult.INVALID):
            status, jpeg = FrameStatus.TRUNCATED, b""
        elif scan is ScanResult.EXTRA or not (
            stuffed and self._validate(jpeg, self._header.width, self._header.height)
        ):
            status = FrameStatus.UNDECODABLE
        after_gap = self._counts.values["gaps"] > history[3]
        if status is FrameStatus.TRUNCATED and distrust:
            # a truncated frame's trailer may be entropy bytes (a GAP8 reset mid-frame): its
            # tick must not open a gap or an epoch for the frames after it
            self._restore_tick_history(history)
            tick = -1
        elif status is FrameStatus.OK and not (after_gap or headerless):
            size = len(entropy)
            self._typical_size = size if typical_size is None else 0.8 * typical_size + 0.2 * size
        self._counts.add(status.value)
        return [self._make(tick, status, jpeg, host_ns, order, headerless, first_ns)]

    def _tick_history(self) -> _TickHistory:
        v = self._counts.values
        return (
            self._last_tick,
            self._typical_step,
            self._epoch,
            v["gaps"],
            v["missing_frames"],
            v["epochs"],
            self._typical_size,
        )

    def _restore_tick_history(self, history: _TickHistory) -> None:
        self._last_tick, self._typical_step, self._epoch = history[:3]
        v = self._counts.values
        v["gaps"], v["missing_frames"], v["epochs"] = history[3:6]
        self._typical_size = history[6]

    def _split_body(self, body: bytes) -> tuple[NinaOrder | None, bytes, bytes]:
        """``(order, entropy, tick trailer)`` of one body, the footer cut out."""
        if body.endswith(JPEG_EOI) and len(body) >= TICK_TRAILER_SIZE + len(JPEG_EOI):
            # order B: entropy ‖ TS ‖ FF D9 (a shorter body cannot hold a trailer before FF D9)
            order: NinaOrder | None = NinaOrder.B
            trailer = body[-TICK_TRAILER_SIZE - 2 : -2]
            entropy = body[: -TICK_TRAILER_SIZE - 2]
        else:  # order A: entropy[:-1] ‖ FF D9 ‖ entropy[-1] ‖ TS  (a TS never ends in FF D9)
            trailer = body[-TICK_TRAILER_SIZE:]
            entropy = body[:-TICK_TRAILER_SIZE]
            order = NinaOrder.A if JPEG_EOI in entropy else None
        footers = entropy.count(JPEG_EOI)
        if footers:
            if footers > 1 or order is NinaOrder.B:
                self._counts.add("extra_footers")
            entropy = entropy.replace(JPEG_EOI, b"")
        if order is not None:
            self.nina_order = order
            self._counts.add("order_a" if order is NinaOrder.A else "order_b")
        else:
            self._counts.add("no_footer")
        return order, entropy, trailer

    def _tick_status(self, tick: int) -> FrameStatus:
        last, self._last_tick = self._last_tick, tick
        if last is None:
            return FrameStatus.OK
        if tick == last:
            return FrameStatus.DUPLICATE_TICK
        if tick < last:  # the GAP8 counter never wraps: it rebooted
            self._epoch += 1
            self._counts.add("epochs")
            self._typical_step = None
            self._typical_size = None
            return FrameStatus.OK
        step = tick - last
        typical = self._typical_step
        if typical is not None and step >= _GAP_FACTOR * typical:
            self._counts.add("gaps")
            self._counts.add("missing_frames", max(1, round(step / typical) - 1))
        else:  # gaps do not teach us the frame period
            self._typical_step = step if typical is None else 0.8 * typical + 0.2 * step
        return FrameStatus.OK

    def _make(
        self,
        tick: int,
        status: FrameStatus,
        jpeg: bytes,
        host_ns: int,
        order: NinaOrder | None,
        headerless: bool,
        first_ns: int = -1,
    ) -> DecodedFrame:
        frame = DecodedFrame(
            self._seq, tick, self._epoch, status, jpeg, host_ns, order, headerless, first_ns
        )
        self._seq += 1
        self._counts.add("frames")
        return frame

    def _host_ns_at(self, offset: int) -> int:
        """Host time of the feed that delivered stream byte ``offset``."""
        for end, host_ns in self._feeds:
            if end > offset:
                return host_ns
        return self._feeds[-1][1]

    def _guard_runaway_body(self) -> None:
        """No header for RUNAWAY_FACTOR typical frames (or MAX_BODY_BYTES before a frame size
        is known): not this protocol, or the headers are gone. Discard and go on."""
        limit = MAX_BODY_BYTES
        if self._typical_size is not None:
            limit = min(limit, max(MIN_RUNAWAY_BYTES, int(RUNAWAY_FACTOR * self._typical_size)))
        if len(self._buf) - self._body_start <= limit:
            return
        keep_from = len(self._buf) - 1
        self._counts.add("no_header")
        self._counts.add("discarded_bytes", keep_from - self._body_start)
        self._in_body = False
        self._pending = None
        self._body_start = self._scan = keep_from

    def _compact(self) -> None:
        cut = min(self._body_start, self._scan)
        if cut > 0:
            del self._buf[:cut]
            self._base += cut
            self._body_start -= cut
            self._scan -= cut
        while len(self._feeds) > 1 and self._feeds[0][0] <= self._base:
            self._feeds.popleft()
