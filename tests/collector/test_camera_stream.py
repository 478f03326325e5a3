"""The AI-deck stream decoder: annotated byte literals, real JPEGs, every split of the stream."""

from __future__ import annotations

import itertools
import zlib

import cv2
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from collector.camera.frame import DecodedFrame, FrameStatus, jpeg_decodes, parse_header
from collector.camera.stream import StreamDecoder
from schemas.wire import NinaOrder
from tests.collector.gap8_stream import random_jpeg, split_jpeg, stream_writes

# A minimal header: SOI, SOF0 and SOS (the GAP8's also has DQT and DHT; the decoder only needs
# well-formed segments up to SOS and the size from SOF).
HDR = bytes.fromhex(
    "FFD8"  # SOI
    "FFC0 000B 08 0002 0003 01 012200"  # SOF0, len 11: 8 bit, 2 rows × 3 columns, 1 component
    "FFDA 0008 01 0100 003F00"  # SOS, len 8: 1 component, spectral 0..63
)
E0 = bytes.fromhex("1234 FF00")  # a non-final entropy chunk; FF is stuffed as FF 00
E1 = bytes.fromhex("56")  # the final chunk
TS42 = bytes.fromhex("2A00000000000000")  # u64 LE tick 42
TS49 = bytes.fromhex("3100000000000000")  # tick 49
FOOTER = bytes.fromhex("FFD9")
JPEG = HDR + E0 + E1 + FOOTER  # what both frames reassemble into


def always_decodes(jpeg: bytes, width: int, height: int) -> bool:
    return True


def decode_all(
    writes: list[bytes], validate: bool = False
) -> tuple[list[DecodedFrame], StreamDecoder]:
    decoder = StreamDecoder() if validate else StreamDecoder(always_decodes)
    frames: list[DecodedFrame] = []
    for i, data in enumerate(writes):
        frames += decoder.feed(data, host_receive_ns=1000 + i)
    return frames, decoder


def test_parse_header_reads_the_size_from_sof() -> None:
    end, header = parse_header(HDR + b"\x00", 0)
    assert end == len(HDR)
    assert header is not None and (header.width, header.height) == (3, 2)
    assert parse_header(HDR[:-3], 0) == (-1, None)  # needs more bytes
    assert parse_header(bytes.fromhex("FFD8 2A00 0000"), 0) == (-2, None)  # not a header


def test_order_a_stream_reassembles_every_frame() -> None:
    # boot: frame 0 has no header before it; order A puts FF D9 before the final chunk
    writes = [E0, FOOTER, E1 + TS42, HDR, E0, FOOTER, E1 + TS49, HDR]
    frames, decoder = decode_all(writes)
    assert [(f.seq, f.tick, f.status, f.nina_order) for f in frames] == [
        (0, 42, FrameStatus.OK, NinaOrder.A),
        (1, 49, FrameStatus.OK, NinaOrder.A),
    ]
    assert all(f.jpeg == JPEG for f in frames)
    assert frames[0].headerless and not frames[1].headerless
    assert frames[0].host_receive_ns == 1002  # the write holding its tick trailer
    assert decoder.counters.order_a == 2 and decoder.counters.anomalies == 0


def test_order_b_stream_reassembles_every_frame() -> None:
    # order B (NINA >= 2021-03): final chunk + tick, then FF D9
    writes = [HDR, E0, E1 + TS42, FOOTER, HDR, E0, E1 + TS49, FOOTER, HDR]
    frames, decoder = decode_all(writes)
    assert [(f.tick, f.nina_order, f.jpeg) for f in frames] == [
        (42, NinaOrder.B, JPEG),
        (49, NinaOrder.B, JPEG),
    ]
    assert decoder.nina_order is NinaOrder.B


def test_phantom_soi_in_the_tick_trailer_is_skipped_and_counted() -> None:
    # tick 0xD8FF is FF D8 00 .. on the wire: an SOI that starts no header
    ts_phantom = bytes.fromhex("FFD8000000000000")
    writes = [
        HDR,
        E0,
        FOOTER,
        E1 + ts_phantom,
        HDR,
        E0,
        FOOTER,
        E1 + bytes.fromhex("06D9"),
        b"\0" * 6,
        HDR,
    ]
    frames, decoder = decode_all(writes)
    assert [f.tick for f in frames] == [0xD8FF, 0xD906]
    assert all(f.status is FrameStatus.OK and f.jpeg == JPEG for f in frames)
    assert decoder.counters.phantom_soi == 1


def test_duplicate_tick_gap_and_reboot_epoch() -> None:
    ticks = [7, 14, 21, 21, 49, 3]  # a duplicate, a gap of 3 frames, then the GAP8 reboots
    writes = [HDR]
    for tick in ticks:
        writes += [E0, FOOTER, E1 + tick.to_bytes(8, "little"), HDR]
    frames, decoder = decode_all(writes)
    assert [f.status for f in frames] == [
        FrameStatus.OK,
        FrameStatus.OK,
        FrameStatus.OK,
        FrameStatus.DUPLICATE_TICK,
        FrameStatus.OK,
        FrameStatus.OK,
    ]
    assert [f.epoch for f in frames] == [0, 0, 0, 0, 0, 1]
    counters = decoder.counters
    assert (counters.duplicate_tick, counters.gaps, counters.missing_frames) == (1, 1, 3)
    assert counters.epochs == 1


def test_connection_loss_mid_frame_gives_a_truncated_frame() -> None:
    decoder = StreamDecoder(always_decodes)
    assert decoder.feed(HDR + E0 + FOOTER + E1 + TS42 + HDR + E0, 5) != []
    (frame,) = decoder.end_of_connection(6)
    assert (frame.status, frame.tick, frame.jpeg) == (FrameStatus.TRUNCATED, -1, b"")
    # the next connection starts mid-stream: its first body is completed with the known header
    frames = decoder.feed(E1 + TS49 + HDR, 7)
    assert [(f.seq, f.tick, f.headerless) for f in frames] == [(2, 49, True)]
    assert decoder.counters.truncated == 1


def test_marker_in_entropy_data_is_undecodable() -> None:
    writes = [HDR, bytes.fromhex("12FF34"), FOOTER, E1 + TS42, HDR]
    frames, decoder = decode_all(writes)
    assert [f.status for f in frames] == [FrameStatus.UNDECODABLE]
    assert decoder.counters.undecodable == 1


def test_every_single_split_point_gives_the_same_frames() -> None:
    stream = b"".join(
        [E0, FOOTER, E1 + bytes.fromhex("FFD8000000000000"), HDR, E0, FOOTER, E1 + TS49, HDR]
    )
    expected, _ = decode_all([stream])
    assert len(expected) == 2
    for cut in range(len(stream) + 1):
        frames, decoder = decode_all([stream[:cut], stream[cut:]])
        assert [(f.tick, f.jpeg, f.status) for f in frames] == [
            (f.tick, f.jpeg, f.status) for f in expected
        ], cut
        assert decoder.counters.phantom_soi == 1


@pytest.mark.parametrize("order", list(NinaOrder))
def test_real_jpegs_come_back_byte_for_byte(order: NinaOrder) -> None:
    rng = np.random.default_rng(4)
    jpegs = [random_jpeg(rng) for _ in range(4)]
    ticks = [100, 107, 113, 120]
    frames, decoder = decode_all(stream_writes(jpegs, ticks, order, [300, 250]), validate=True)
    # the last frame waits for the header that follows it, which stream_writes sends
    assert [f.jpeg for f in frames] == jpegs  # reassembled, never re-encoded
    assert [f.tick for f in frames] == ticks
    assert all(f.status is FrameStatus.OK for f in frames)
    assert decoder.counters.anomalies == 0


_jpegs = [random_jpeg(np.random.default_rng(seed)) for seed in range(3)]


@settings(max_examples=60, deadline=None)
@given(
    order=st.sampled_from(list(NinaOrder)),
    ticks=st.lists(st.integers(0, 2**40), min_size=3, max_size=3, unique=True).map(sorted),
    cuts=st.lists(st.integers(0, 10_000), max_size=12),
)
def test_any_split_of_the_stream_gives_the_same_frames(
    order: NinaOrder, ticks: list[int], cuts: list[int]
) -> None:
    stream = b"".join(stream_writes(_jpegs, ticks, order, [256, 300]))
    bounds = sorted({min(c, len(stream)) for c in cuts} | {0, len(stream)})
    pieces = [stream[a:b] for a, b in itertools.pairwise(bounds)]
    frames, decoder = decode_all(pieces, validate=True)
    assert [f.jpeg for f in frames] == _jpegs
    assert [f.tick for f in frames] == ticks
    phantoms = sum(
        tick.to_bytes(8, "little")[i : i + 2] == b"\xff\xd8" for tick in ticks for i in range(7)
    )
    assert decoder.counters.phantom_soi == phantoms


def test_a_connection_that_begins_mid_frame_gives_a_truncated_first_frame() -> None:
    rng = np.random.default_rng(9)
    jpegs = [random_jpeg(rng) for _ in range(3)]
    stream = b"".join(stream_writes(jpegs, [10, 17, 24], NinaOrder.A))
    first_len = len(jpegs[0]) + 8  # roughly where frame 1 begins
    frames, decoder = decode_all([stream[first_len // 2 :]], validate=True)
    assert [(f.tick, f.status) for f in frames] == [
        (10, FrameStatus.TRUNCATED),  # its tick survives; its image does not
        (17, FrameStatus.OK),
        (24, FrameStatus.OK),
    ]
    assert frames[0].jpeg == b"" and frames[1].jpeg == jpegs[1]
    assert decoder.counters.truncated == 1


def test_the_boot_frame_without_header_is_complete() -> None:
    rng = np.random.default_rng(10)
    jpegs = [random_jpeg(rng) for _ in range(2)]
    frames, _ = decode_all(stream_writes(jpegs, [3, 9], NinaOrder.B), validate=True)
    assert [(f.status, f.headerless) for f in frames] == [
        (FrameStatus.OK, True),
        (FrameStatus.OK, False),
    ]
    assert [f.jpeg for f in frames] == jpegs


def test_a_deliberate_close_discards_the_partial_frame() -> None:
    decoder = StreamDecoder(always_decodes)
    decoder.feed(HDR + E0 + FOOTER + E1 + TS42 + HDR + E0, 5)
    assert decoder.end_of_connection(6, deliberate=True) == []
    assert decoder.counters.truncated == 0 and decoder.counters.discarded_bytes == len(E0)


def test_a_dropped_4_byte_final_chunk_merges_two_frames_and_is_flagged() -> None:
    # NINA drops every 12-byte packet: a 4-B final chunk + its 8-B tick; the footer and the
    # header after it are never sent, so frame k's entropy runs into frame k+1's
    rng = np.random.default_rng(12)
    jpegs = [random_jpeg(rng) for _ in range(5)]
    ticks = [10, 17, 24, 31, 38]
    writes: list[bytes] = []
    for i, (jpeg, tick) in enumerate(zip(jpegs, ticks, strict=True)):
        header, entropy = split_jpeg(jpeg)
        if i == 2:
            writes += [entropy[:-4]]  # final chunk (4 B) + tick dropped, no footer, no header
        else:
            writes += [entropy[:-4], b"\xff\xd9", entropy[-4:] + tick.to_bytes(8, "little"), header]
    frames, decoder = decode_all(writes, validate=True)
    assert [(f.tick, f.status) for f in frames] == [
        (10, FrameStatus.OK),
        (17, FrameStatus.OK),
        (31, FrameStatus.UNDECODABLE),  # frames 2 and 3 merged, with frame 3's tick
        (38, FrameStatus.OK),
    ]
    assert decoder.counters.merged == 1 and decoder.counters.gaps == 1


@pytest.mark.parametrize("seed", [2, 5])
def test_frames_merged_by_nina_never_pass_as_images(seed: int) -> None:
    # The emulated GAP8 drops 30 % of final chunks as NINA's `size != 12` filter does
    # (aideck-stream.md §4 row 3): frame k's entropy runs into k+1's. Seed 5 merges the second
    # frame, before the decoder knows the frame period; both seeds merge many in a row.
    from firmware_stubs.faults import parse_faults
    from firmware_stubs.gap8 import Gap8, Gap8Config
    from firmware_stubs.world.drone import Drone

    gap8 = Gap8(Drone("u-turn", seed, parse_faults([])), Gap8Config(final_4b_rate=0.3))
    decoder = StreamDecoder()
    encoded: set[int] = set()
    images = []
    t_ns = 0
    while t_ns < 8_000_000_000:
        t_ns = gap8.next_event_ns()
        for write in gap8.pop_due(t_ns):
            if write.truth is not None:
                encoded.add(write.truth.jpeg_crc32)
            for frame in decoder.feed(write.data, write.t_ns):
                if frame.status not in (FrameStatus.UNDECODABLE, FrameStatus.TRUNCATED):
                    images.append(zlib.crc32(frame.jpeg))
    assert len(images) > 20
    assert decoder.counters.merged > 0
    assert [crc for crc in images if crc not in encoded] == []  # no image the GAP8 never made


def test_every_frame_is_walked_so_a_slightly_cut_scan_among_good_ones_is_truncated() -> None:
    jpeg = random_jpeg(np.random.default_rng(5))
    header, entropy = split_jpeg(jpeg)
    ticks = [100 + 7 * i for i in range(12)]
    writes = [header, *stream_writes([jpeg] * 12, ticks, NinaOrder.A)]
    # a scan cut to 95 % (an overflowed encoder buffer) with an intact footer, in the middle of
    # a steady stream (no gap, a size near the mean): OpenCV takes it, the Huffman walk does not
    cut = header + entropy[: len(entropy) * 95 // 100] + b"\xff\xd9"
    writes += stream_writes([cut, jpeg], [ticks[-1] + 7, ticks[-1] + 14], NinaOrder.A)
    decoder = StreamDecoder()
    frames: list[DecodedFrame] = []
    for i, data in enumerate(writes):
        frames += decoder.feed(data, host_receive_ns=i)
    statuses = [f.status for f in frames]
    assert statuses == [FrameStatus.OK] * 12 + [FrameStatus.TRUNCATED, FrameStatus.OK]
    assert decoder.counters.truncated == 1 and decoder.counters.gaps == 0


def _decodes_at_full_size(jpeg: bytes, width: int, height: int) -> bool:
    """The check as it was: a full-size decode to ``height``×``width``."""
    try:
        image = cv2.imdecode(np.frombuffer(jpeg, dtype=np.uint8), cv2.IMREAD_UNCHANGED)
    except cv2.error:
        return False
    return image is not None and image.shape[:2] == (height, width)


def test_the_reduced_size_check_rejects_what_libjpeg_rejects() -> None:
    jpeg = random_jpeg(np.random.default_rng(8), 40, 24)
    header, entropy = split_jpeg(jpeg)
    assert jpeg_decodes(jpeg, 40, 24)
    assert jpeg_decodes(header + entropy[:50] + b"\xff\xd9", 40, 24)  # a cut scan: why we walk
    assert not jpeg_decodes(jpeg, 48, 24)  # not the size the caller expects
    assert not jpeg_decodes(jpeg, 40, 32)
    dqt = jpeg.index(b"\xff\xdb")
    (length,) = np.frombuffer(jpeg[dqt + 2 : dqt + 4], dtype=">u2")
    no_tables = jpeg[:dqt] + jpeg[dqt + 2 + int(length) :]  # "quantization table not defined"
    assert not jpeg_decodes(no_tables, 40, 24)
    assert not jpeg_decodes(b"\xff\xd8" + b"\x00" * 100, 40, 24)
    assert not jpeg_decodes(b"", 40, 24)


@settings(max_examples=300, deadline=None)
@given(
    seed=st.integers(0, 2**32 - 1),
    edits=st.lists(st.tuples(st.integers(0, 1 << 16), st.integers(0, 255)), min_size=1, max_size=4),
    cut=st.integers(0, 1 << 16),
)
def test_the_reduced_size_check_agrees_with_a_full_decode_on_damaged_jpegs(
    seed: int, edits: list[tuple[int, int]], cut: int
) -> None:
    width, height = 8 + seed % 57, 8 + seed % 31
    jpeg = bytearray(random_jpeg(np.random.default_rng(seed), width, height))
    for position, value in edits:  # header and entropy bytes alike
        jpeg[position % len(jpeg)] = value
    damaged = bytes(jpeg[: max(2, cut % (len(jpeg) + 1))])
    for data in (bytes(jpeg), damaged):
        assert jpeg_decodes(data, width, height) == _decodes_at_full_size(data, width, height)
