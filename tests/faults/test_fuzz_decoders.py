"""The decoders fuzzed for a bounded time (hypothesis, max_examples, no deadline).

In the test command the campaign is derandomized: it explores the same 200 examples per test
on every run, so a CI failure always reproduces locally and a landing never fails on luck.
``make fuzz`` runs the open-ended campaign (random seeds, ``DRONET_FUZZ_EXAMPLES`` examples per
test, 20 000 by default); every bug it finds is pinned below as an ``@example``.

* The camera byte stream (:class:`collector.camera.stream.StreamDecoder`): intact streams cut
  at arbitrary read boundaries come out byte-exact; damaged streams (flipped, inserted and
  deleted bytes, cuts, connection ends) raise nothing, and the counters account for every byte
  fed and every frame emitted.
* The CPX image stream (:class:`collector.camera.cpx.CpxDecoder`): the same two properties.
* CRTP log packets: cflib's decoding (``Log._new_packet_cb`` of a real ``Crazyflie``, the code
  the recorder runs) with our blocks of :data:`schemas.wire.LOG_BLOCKS`, then the recorder's
  24-bit tick unwrapper and JSON encoding: a well-formed packet gives exactly its values, a
  malformed one fails only with ``struct.error`` (which cflib's packet thread catches and logs;
  see docs/reliability.md), and the JSON written is strict (no NaN).
"""

from __future__ import annotations

import itertools
import json
import struct
from typing import Any

import hypothesis.strategies as st
import numpy as np
from cflib.crazyflie import Crazyflie
from cflib.crazyflie.log import LogConfig
from cflib.crtp.crtpstack import CRTPPacket, CRTPPort
from hypothesis import example, given

from collector.camera.cpx import CpxDecoder
from collector.camera.frame import FrameStatus
from collector.camera.stream import StreamDecoder
from collector.matching import StateSample
from collector.messages import log_block
from collector.sync.clock import EpochRule, EpochTracker
from schemas.wire import LOG_BLOCKS, LOG_TICK_MODULUS, LOG_TOC, LogType, NinaOrder
from tests.collector.cpx_stream import stream as cpx_stream
from tests.collector.gap8_stream import random_jpeg, split_jpeg, stream_writes
from tests.conftest import property_settings

FUZZ = property_settings(200)  # derandomized unless DRONET_FUZZ_EXAMPLES is set
STATUS_COUNTERS = ("ok", "truncated", "undecodable", "duplicate_tick")

_RNG = np.random.default_rng(21)
JPEGS = [random_jpeg(_RNG) for _ in range(6)]
HEADER = split_jpeg(JPEGS[0])[0]


def _stream(order: NinaOrder, n: int, sizes: list[int]) -> tuple[bytes, list[int]]:
    ticks = [1000 + 7 * i for i in range(n)]
    return b"".join(stream_writes(JPEGS[:n], ticks, order, sizes)), ticks


def _cut(data: bytes, cuts: list[int]) -> list[bytes]:
    points = sorted({c % (len(data) + 1) for c in cuts} | {0, len(data)})
    return [data[a:b] for a, b in itertools.pairwise(points)]


def _assert_accounted(
    decoder: StreamDecoder | CpxDecoder, fed: int, emitted: int, seqs: list[int]
) -> None:
    counters = decoder.counters
    assert counters.bytes_in == fed
    assert counters.frames == emitted == sum(getattr(counters, c) for c in STATUS_COUNTERS)
    assert seqs == list(range(len(seqs)))  # no frame skipped or repeated
    assert 0 <= counters.discarded_bytes <= fed


@FUZZ
@given(
    order=st.sampled_from(list(NinaOrder)),
    n=st.integers(2, 6),
    sizes=st.lists(st.integers(1, 1024), min_size=1, max_size=4),
    cuts=st.lists(st.integers(0, 1 << 20), max_size=40),
)
def test_an_intact_stream_cut_anywhere_comes_out_byte_exact(
    order: NinaOrder, n: int, sizes: list[int], cuts: list[int]
) -> None:
    data, ticks = _stream(order, n, sizes)
    decoder = StreamDecoder()
    frames = []
    for i, piece in enumerate(_cut(data, cuts)):
        frames += decoder.feed(piece, i)
    # every frame is followed by the next one's header; the first, headerless (a boot), is
    # completed once the first header arrives
    assert [f.status for f in frames] == [FrameStatus.OK] * n
    assert [f.jpeg for f in frames] == JPEGS[:n]
    assert [f.tick for f in frames] == ticks
    frames += decoder.end_of_connection(10**9, deliberate=True)
    _assert_accounted(decoder, len(data), len(frames), [f.seq for f in frames])


_edit = st.tuples(
    st.sampled_from(["flip", "insert", "delete", "soi", "eoi", "end"]),
    st.integers(0, 1 << 20),
    st.binary(min_size=1, max_size=8),
)


def _damage(data: bytes, edits: list[tuple[str, int, bytes]]) -> tuple[bytearray, set[int]]:
    buf, ends = bytearray(data), set()
    for kind, where, payload in edits:
        i = where % (len(buf) + 1)
        if kind == "flip" and i < len(buf):
            buf[i] ^= payload[0] or 0xFF
        elif kind == "insert":
            buf[i:i] = payload
        elif kind == "delete":
            del buf[i : i + len(payload)]
        elif kind == "soi":
            buf[i:i] = b"\xff\xd8"  # a phantom SOI, or a start of header
        elif kind == "eoi":
            buf[i:i] = b"\xff\xd9"
        else:
            ends.add(i)  # the connection drops here
    return buf, ends


@FUZZ
@given(
    order=st.sampled_from(list(NinaOrder)),
    n=st.integers(1, 6),
    edits=st.lists(_edit, max_size=12),
    cuts=st.lists(st.integers(0, 1 << 20), max_size=30),
    prefix=st.binary(max_size=600),
    with_headers=st.booleans(),
)
# found by CI: a 9-byte body ending in FF D9 was split as order B with a 7-byte trailer
@example(
    order=NinaOrder.A,
    n=1,
    edits=[("eoi", 5, b"\x00"), ("soi", 0, b"\x00")],
    cuts=[],
    prefix=b"\x00" * 5,
    with_headers=True,
)
def test_a_damaged_stream_raises_nothing_and_every_byte_is_counted(
    order: NinaOrder,
    n: int,
    edits: list[tuple[str, int, bytes]],
    cuts: list[int],
    prefix: bytes,
    with_headers: bool,
) -> None:
    data, _ticks = _stream(order, n, [300, 500])
    if with_headers:
        data = HEADER + data
    buf, ends = _damage(prefix + data, edits)
    decoder = StreamDecoder()
    frames = []
    pos = 0
    for i, piece in enumerate(_cut(bytes(buf), cuts + sorted(ends))):
        frames += decoder.feed(piece, i)
        pos += len(piece)
        if pos in ends:
            frames += decoder.end_of_connection(i)
    frames += decoder.end_of_connection(10**9)
    _assert_accounted(decoder, len(buf), len(frames), [f.seq for f in frames])
    for frame in frames:
        if frame.status is FrameStatus.OK:
            assert frame.jpeg.startswith(b"\xff\xd8") and frame.jpeg.endswith(b"\xff\xd9")
        if frame.status is FrameStatus.TRUNCATED:
            assert frame.jpeg == b""
    # a frame's entropy data comes from the stream: the output cannot hold more stream bytes
    header_len = len(decoder.header.data) if decoder.header is not None else 0
    assert sum(max(0, len(f.jpeg) - header_len - 2) for f in frames) <= len(buf)


@FUZZ
@given(n=st.integers(1, 6), cuts=st.lists(st.integers(0, 1 << 20), max_size=40))
def test_an_intact_cpx_stream_cut_anywhere_comes_out_byte_exact(n: int, cuts: list[int]) -> None:
    data = cpx_stream(JPEGS[:n])
    decoder = CpxDecoder()
    frames = []
    for i, piece in enumerate(_cut(data, cuts)):
        frames += decoder.feed(piece, i)
    assert [f.jpeg for f in frames] == JPEGS[:n]
    assert [f.status for f in frames] == [FrameStatus.OK] * n
    frames += decoder.end_of_connection(10**9, deliberate=True)
    _assert_accounted(decoder, len(data), len(frames), [f.seq for f in frames])


@FUZZ
@given(
    n=st.integers(1, 6),
    edits=st.lists(_edit, max_size=12),
    cuts=st.lists(st.integers(0, 1 << 20), max_size=30),
    prefix=st.binary(max_size=600),
)
def test_a_damaged_cpx_stream_raises_nothing_and_every_byte_is_counted(
    n: int, edits: list[tuple[str, int, bytes]], cuts: list[int], prefix: bytes
) -> None:
    buf, ends = _damage(prefix + cpx_stream(JPEGS[:n]), edits)
    decoder = CpxDecoder()
    frames = []
    pos = 0
    for i, piece in enumerate(_cut(bytes(buf), cuts + sorted(ends))):
        frames += decoder.feed(piece, i)
        pos += len(piece)
        if pos in ends:
            frames += decoder.end_of_connection(i)
    frames += decoder.end_of_connection(10**9)
    _assert_accounted(decoder, len(buf), len(frames), [f.seq for f in frames])
    for frame in frames:
        if frame.status is FrameStatus.OK:
            assert frame.jpeg.startswith(b"\xff\xd8") and frame.jpeg.endswith(b"\xff\xd9")
        if frame.status is FrameStatus.TRUNCATED:
            assert frame.jpeg == b""
    assert sum(max(0, len(f.jpeg) - 2) for f in frames) <= len(buf)  # + FF D9 when lost


# ------------------------------------------------------------------------- CRTP log packets
_FORMATS = {
    LogType.UINT8: ("uint8_t", "<B"),
    LogType.UINT16: ("uint16_t", "<H"),
    LogType.INT16: ("int16_t", "<h"),
    LogType.FLOAT: ("float", "<f"),
}
_TYPES = {v.full_name: v.log_type for v in LOG_TOC}
CHAN_LOGDATA = 2


def _crazyflie() -> tuple[Crazyflie, list[tuple[int, str, dict[str, Any]]]]:
    """A real cflib ``Crazyflie`` (no link) with our log blocks registered as ids 0..n-1."""
    cf = Crazyflie()
    got: list[tuple[int, str, dict[str, Any]]] = []
    for block_id, spec in enumerate(LOG_BLOCKS):
        config = LogConfig(name=spec.name, period_in_ms=spec.period_ms)
        for name in spec.variables:
            config.add_variable(name, _FORMATS[_TYPES[name]][0])
        config.id = block_id
        config.data_received_cb.add_callback(
            lambda ts, data, conf: got.append((ts, conf.name, dict(data)))
        )
        cf.log.log_blocks.append(config)
    return cf, got


def _packet(data: bytes) -> CRTPPacket:
    packet = CRTPPacket()
    packet.set_header(CRTPPort.LOGGING, CHAN_LOGDATA)
    packet.data = data
    return packet


@FUZZ
@given(
    block=st.integers(0, len(LOG_BLOCKS) - 1),
    tick=st.integers(0, LOG_TICK_MODULUS - 1),
    payload=st.binary(max_size=40),
    well_formed=st.booleans(),
)
def test_crtp_log_packets_decode_exactly_or_fail_only_with_struct_error(
    block: int, tick: int, payload: bytes, well_formed: bool
) -> None:
    cf, got = _crazyflie()
    spec = LOG_BLOCKS[block]
    size = spec.payload_bytes()
    if well_formed:
        payload = (payload * (size // max(len(payload), 1) + 1))[:size] if payload else bytes(size)
    data = bytes([block]) + tick.to_bytes(3, "little") + payload
    try:
        cf.log._new_packet_cb(_packet(data))
    except struct.error:
        assert len(payload) < size  # cflib's packet thread catches and logs it: a lost packet
        assert not got
        return
    assert len(got) == 1 and len(payload) >= size
    timestamp, name, values = got[0]
    assert (timestamp, name) == (tick, spec.name)
    offset = 0
    for variable in spec.variables:
        fmt = _FORMATS[_TYPES[variable]][1]
        (expected,) = struct.unpack_from(fmt, payload, offset)
        offset += struct.calcsize(fmt)
        assert values[variable] == expected or (expected != expected and values[variable] != 0)
    # what the recorder writes: strict JSON, NaN/Infinity as null
    unwrapped, epoch, _ = EpochTracker(EpochRule()).push(timestamp, 0)
    body = log_block(StateSample(name, unwrapped, tick, epoch, 0, values))
    doc = json.loads(body, parse_constant=_no_constants)
    for variable in spec.variables:
        group, _, leaf = variable.partition(".")
        value = doc[group][leaf]
        assert value is None or value == values[variable]


def _no_constants(name: str) -> None:
    raise AssertionError(f"non-strict JSON constant {name!r} written")


@FUZZ
@given(
    st.lists(
        st.tuples(st.integers(0, LOG_TICK_MODULUS - 1), st.integers(0, 3_000_000_000)),
        min_size=1,
        max_size=300,
    )
)
def test_the_epoch_rule_keeps_the_raw_ticks_and_epochs_only_grow(
    raws: list[tuple[int, int]],
) -> None:
    tracker = EpochTracker(EpochRule())
    epoch, host = 0, 1_800_000_000_000_000_000
    for raw, step_ns in raws:
        host += step_ns
        tick, out_epoch, _ = tracker.push(raw, host)
        # a late packet from just before a wrap that preceded the first one seen moves the
        # epoch base up (collector.sync.clock.EpochTracker): no tick is ever negative
        assert tick % LOG_TICK_MODULUS == raw and tick >= 0
        assert out_epoch >= epoch
        epoch = out_epoch
