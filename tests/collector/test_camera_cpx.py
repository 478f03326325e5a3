"""The CPX image stream decoder: annotated byte literals, real JPEGs, every split of the stream."""

from __future__ import annotations

import itertools
import struct

import numpy as np
from hypothesis import given
from hypothesis import strategies as st

from collector.camera.cpx import CpxDecoder
from collector.camera.frame import DecodedFrame, FrameStatus
from tests.collector.cpx_stream import frame_packets, image_header, packet, stream
from tests.collector.gap8_stream import encode_gray, random_jpeg, split_jpeg
from tests.conftest import property_settings

_RNG = np.random.default_rng(5)
JPEGS = [random_jpeg(_RNG) for _ in range(4)]


def exact_multiple_jpeg() -> bytes:
    """A JPEG whose entropy data is exactly 1020 B (found by search: amplitude 74, seed 38)."""
    rng = np.random.default_rng(38)
    image = (128 + rng.integers(-74, 75, (32, 96))).clip(0, 255).astype(np.uint8)
    return encode_gray(image)


def decode(pieces: list[bytes]) -> tuple[list[DecodedFrame], CpxDecoder]:
    decoder = CpxDecoder()
    frames: list[DecodedFrame] = []
    for i, piece in enumerate(pieces):
        frames += decoder.feed(piece, host_receive_ns=1000 + i)
    return frames, decoder


def test_one_frame_as_annotated_bytes() -> None:
    jpeg = JPEGS[0]
    header, entropy = split_jpeg(jpeg)
    size = struct.pack("<I", len(jpeg))
    wire = [
        bytes.fromhex("0D00 63 05") + bytes.fromhex("BC 4401 F400 01 01") + size,  # 0xBC header
        struct.pack("<H", 2 + len(header)) + bytes.fromhex("63 05") + header,  # SOI .. SOS
        struct.pack("<H", 2 + len(entropy)) + bytes.fromhex("63 05") + entropy,  # one chunk
        bytes.fromhex("0400 63 05 FFD9"),  # the footer, a packet of its own
    ]
    assert wire == frame_packets(jpeg)  # the oracle writes the same bytes
    frames, decoder = decode(wire)
    assert [(f.seq, f.tick, f.status, f.jpeg, f.tickless) for f in frames] == [
        (0, -1, FrameStatus.OK, jpeg, True)
    ]
    assert frames[0].host_receive_ns == 1003  # the footer completed it
    assert frames[0].host_first_byte_ns == 1002  # the packet holding the first entropy byte
    counters = decoder.counters
    assert (counters.packets, counters.ok, counters.anomalies) == (4, 1, 0)


def test_real_jpegs_come_back_byte_for_byte_and_lp_is_not_a_frame_end() -> None:
    frames, decoder = decode([stream(JPEGS)])
    assert [f.jpeg for f in frames] == JPEGS
    assert all(f.status is FrameStatus.OK for f in frames)
    assert decoder.counters.bytes_in == len(stream(JPEGS))


def test_every_single_split_point_gives_the_same_frames() -> None:
    data = stream(JPEGS[:2])
    for cut in range(len(data) + 1):
        frames, _ = decode([data[:cut], data[cut:]])
        assert [f.jpeg for f in frames] == JPEGS[:2], cut


@property_settings(60)
@given(cuts=st.lists(st.integers(0, 1 << 16), max_size=30))
def test_any_split_of_the_stream_gives_the_same_frames(cuts: list[int]) -> None:
    data = stream(JPEGS)
    points = sorted({c % (len(data) + 1) for c in cuts} | {0, len(data)})
    frames, decoder = decode([data[a:b] for a, b in itertools.pairwise(points)])
    assert [f.jpeg for f in frames] == JPEGS
    assert decoder.counters.anomalies == 0


def test_an_exact_multiple_of_1020_has_a_zero_length_chunk_whose_loss_changes_nothing() -> None:
    jpeg = exact_multiple_jpeg()
    assert len(split_jpeg(jpeg)[1]) == 1020
    packets = frame_packets(jpeg)
    assert packets[3] == bytes.fromhex("0200 63 05")  # the empty chunk before the footer
    for wire in (packets, packets[:3] + packets[4:]):
        frames, decoder = decode([b"".join(wire) + b"".join(frame_packets(JPEGS[0]))])
        assert [f.jpeg for f in frames] == [jpeg, JPEGS[0]]
        assert decoder.counters.anomalies == 0
    assert decode(packets)[1].counters.empty_chunks == 1


def test_a_reconnect_mid_frame_starts_with_a_truncated_fragment_then_resyncs() -> None:
    decoder = CpxDecoder()
    first = frame_packets(JPEGS[0])
    frames = decoder.feed(b"".join(first[:2]) + first[2][:50], 1)  # cut inside a chunk
    frames += decoder.end_of_connection(2)
    # the next connection begins at a packet boundary inside a frame
    later = frame_packets(JPEGS[1])[2:] + frame_packets(JPEGS[2])
    frames += decoder.feed(b"".join(later), 3)
    assert [f.status for f in frames] == [FrameStatus.TRUNCATED] * 2 + [FrameStatus.OK]
    assert frames[-1].jpeg == JPEGS[2]
    assert [f.seq for f in frames] == [0, 1, 2]


def test_bytes_off_a_packet_boundary_are_resynchronised_on_the_next_image_header() -> None:
    data = stream(JPEGS[:3])
    start = len(b"".join(frame_packets(JPEGS[0])[:2])) + 7  # inside a chunk
    frames, decoder = decode([data[start:]])
    assert [f.jpeg for f in frames if f.status is FrameStatus.OK] == JPEGS[1:3]
    assert decoder.counters.bad_packets >= 1 and decoder.counters.discarded_bytes > 0


def test_a_header_before_the_frame_is_complete_ends_it_truncated() -> None:
    first = frame_packets(JPEGS[0])
    frames, _ = decode([b"".join(first[:3] + frame_packets(JPEGS[1]))])  # footer lost
    assert [f.status for f in frames] == [FrameStatus.TRUNCATED, FrameStatus.OK]


def test_connection_loss_mid_frame_is_truncated_and_a_deliberate_close_discards() -> None:
    data = b"".join(frame_packets(JPEGS[0])[:3])
    decoder = CpxDecoder()
    assert decoder.feed(data, 1) == []
    lost = decoder.end_of_connection(2)
    assert [(f.status, f.jpeg) for f in lost] == [(FrameStatus.TRUNCATED, b"")]
    decoder.feed(b"".join(frame_packets(JPEGS[1])[:3]), 3)
    assert decoder.end_of_connection(4, deliberate=True) == []
    assert decoder.counters.discarded_bytes > 0


def test_a_frame_cut_at_the_15_kb_encoder_buffer_is_truncated_and_flagged() -> None:
    image = np.random.default_rng(0).integers(0, 256, (244, 324), dtype=np.uint8)
    header, entropy = split_jpeg(encode_gray(image))
    assert len(entropy) > 15 * 1024
    cut = header + entropy[: 15 * 1024] + b"\xff\xd9"  # size counts what was sent
    wire = [packet(image_header(len(cut))), packet(header)]
    body = entropy[: 15 * 1024]
    wire += [packet(body[i : i + 1020]) for i in range(0, len(body), 1020)]
    wire.append(packet(b"\xff\xd9"))  # 15 360 = 15 x 1020 + 60: no empty chunk
    frames, decoder = decode([b"".join(wire)])
    assert [(f.status, f.jpeg) for f in frames] == [(FrameStatus.TRUNCATED, b"")]
    assert decoder.counters.buffer_full == 1 and decoder.counters.truncated == 1


def test_other_cpx_packets_and_raw_frames_are_not_images() -> None:
    console = packet(b"hello\0", route=0x6B, function=0x02)  # GAP8 console to the host
    raw = packet(image_header(6, kind=0, width=3, height=2)) + packet(bytes(6))
    frames, decoder = decode([console + raw + stream(JPEGS[:1])])
    assert [f.status for f in frames] == [FrameStatus.UNDECODABLE, FrameStatus.OK]
    assert frames[1].jpeg == JPEGS[0]
    assert decoder.counters.packets == 3 + 4
