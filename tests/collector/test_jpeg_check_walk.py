"""The C Huffman walk (collector/camera/_jpegscan.c) against the Python reference walk, and on
real frames.

The property tests generate intact, truncated, damaged and random entropy data, for real libjpeg
tables and for arbitrary (also over-subscribed) Huffman tables built into a header here, and ask
both walks: any difference in the answer is a bug of the C walk (or of the reference).
"""

from __future__ import annotations

import struct
import threading

import hypothesis.strategies as st
import numpy as np
import pytest
from hypothesis import given

from collector.camera import _jpegscan
from collector.camera.check import (
    HuffmanTables,
    ScanResult,
    parse_tables,
    scan_entropy,
    scan_entropy_py,
    walk_py,
)
from firmware_stubs.faults import Faults
from firmware_stubs.jpeg import encode_gap8
from firmware_stubs.world.drone import Drone
from tests.collector.gap8_stream import encode_gray, split_jpeg
from tests.conftest import property_settings

PROPERTY = property_settings(300)  # derandomized unless DRONET_FUZZ_EXAMPLES is set


def _both(header: bytes, entropy: bytes) -> ScanResult:
    c, py = scan_entropy(header, entropy), scan_entropy_py(header, entropy)
    assert c is py, f"C walk says {c}, Python walk says {py} ({len(entropy)} B)"
    return c


# ---------------------------------------------------------------------------- inputs
@st.composite
def encoded_images(draw: st.DrawFn) -> tuple[bytes, bytes]:
    """(header, entropy) of a real libjpeg encode: smooth, textured or noise, any quality."""
    width, height = draw(st.integers(1, 72)), draw(st.integers(1, 56))
    seed = draw(st.integers(0, 2**32 - 1))
    kind = draw(st.sampled_from(["noise", "smooth", "flat", "edges"]))
    rng = np.random.default_rng(seed)
    if kind == "noise":
        image = rng.integers(0, 256, size=(height, width), dtype=np.uint8)
    elif kind == "flat":
        image = np.full((height, width), rng.integers(0, 256), dtype=np.uint8)
    else:
        y, x = np.mgrid[0:height, 0:width]
        freq = rng.uniform(0.05, 1.5 if kind == "edges" else 0.3)
        wave = 127 + 120 * np.sin(freq * x + 0.7 * freq * y)
        image = (np.sign(wave - 127) * 120 + 127 if kind == "edges" else wave).astype(np.uint8)
    quality = draw(st.integers(1, 100))
    return split_jpeg(encode_gray(image, quality))


def _dht(klass: int, counts: list[int], symbols: bytes) -> bytes:
    body = bytes([klass << 4]) + bytes(counts) + symbols
    return b"\xff\xc4" + struct.pack(">H", 2 + len(body)) + body


def _header(
    dc: tuple[list[int], bytes], ac: tuple[list[int], bytes], width: int, height: int
) -> bytes:
    sof = b"\xff\xc0\x00\x0b\x08" + struct.pack(">HH", height, width) + b"\x01\x01\x11\x00"
    sos = bytes.fromhex("ffda000801010000" + "3f00")
    return b"\xff\xd8" + _dht(0, *dc) + _dht(1, *ac) + sof + sos


@st.composite
def arbitrary_tables_header(draw: st.DrawFn, short_codes: bool = False) -> bytes:
    """A header whose DC and AC tables are any code-length counts and symbols (possibly
    over-subscribed, DC symbols > 11, AC runs of 15 with size 0, ...). ``short_codes``: codes
    of 1-4 bits, small DC magnitudes and few blocks, so that scans end on every bit of a byte
    and the boundary cases (exactly one byte left, one bit short) come up often."""

    def table(dc: bool) -> tuple[list[int], bytes]:
        if short_codes:
            counts = draw(st.lists(st.integers(0, 3), min_size=4, max_size=4)) + [0] * 12
        else:
            counts = draw(st.lists(st.integers(0, 6), min_size=16, max_size=16))
        if sum(counts) == 0:
            counts[draw(st.integers(0, 3 if short_codes else 15))] = 1
        n = sum(counts)
        if short_codes and dc:
            symbols = bytes(draw(st.lists(st.integers(0, 3), min_size=n, max_size=n)))
        else:
            symbols = draw(st.binary(min_size=n, max_size=n))
        return counts, symbols

    limit = 24 if short_codes else 64
    width, height = draw(st.integers(1, limit)), draw(st.integers(1, limit))
    return _header(table(True), table(False), width, height)


def _damage(data: bytes, edits: list[tuple[int, int, int]]) -> bytes:
    """Apply (kind, position, value) edits: 0 flip bits, 1 insert, 2 delete, 3 set to FF."""
    out = bytearray(data)
    for kind, position, value in edits:
        if kind == 1 or not out:
            out.insert(position % (len(out) + 1), value)
            continue
        i = position % len(out)
        if kind == 0:
            out[i] ^= value or 1
        elif kind == 2:
            del out[i]
        else:
            out[i] = 0xFF
    return bytes(out)


EDITS = st.lists(
    st.tuples(st.integers(0, 3), st.integers(0, 1 << 16), st.integers(0, 255)), max_size=6
)


# ---------------------------------------------------------------------------- properties
@PROPERTY
@given(image=encoded_images())
def test_intact_scans_are_complete_for_both_walks(image: tuple[bytes, bytes]) -> None:
    assert _both(*image) is ScanResult.COMPLETE


@PROPERTY
@given(image=encoded_images(), start=st.integers(0, 1 << 16), stop=st.integers(0, 1 << 16))
def test_both_walks_agree_on_any_slice_of_a_scan(
    image: tuple[bytes, bytes], start: int, stop: int
) -> None:
    header, entropy = image
    a, b = sorted((start % (len(entropy) + 1), stop % (len(entropy) + 1)))
    result = _both(header, entropy[a:b])
    if a == 0 and b < len(entropy) - 1:  # the end cut (not just a stuffing 00): never complete
        assert result is not ScanResult.COMPLETE


@PROPERTY
@given(image=encoded_images(), edits=EDITS, repeat=st.integers(1, 3))
def test_both_walks_agree_on_damaged_and_merged_scans(
    image: tuple[bytes, bytes], edits: list[tuple[int, int, int]], repeat: int
) -> None:
    header, entropy = image
    _both(header, _damage(entropy * repeat, edits))


@PROPERTY
@given(image=encoded_images(), data=st.binary(max_size=4096))
def test_both_walks_agree_on_random_bytes(image: tuple[bytes, bytes], data: bytes) -> None:
    _both(image[0], data)
    _both(image[0], data.replace(b"\xff", b"\xff\x00"))  # random but validly stuffed


@PROPERTY
@given(header=arbitrary_tables_header(), data=st.binary(max_size=2048), edits=EDITS)
def test_both_walks_agree_with_arbitrary_huffman_tables(
    header: bytes, data: bytes, edits: list[tuple[int, int, int]]
) -> None:
    _both(header, data)
    _both(header, _damage(data, edits))


@PROPERTY
@given(header=arbitrary_tables_header(short_codes=True), data=st.binary(max_size=48))
def test_both_walks_agree_at_the_byte_boundaries(header: bytes, data: bytes) -> None:
    _both(header, data)


@pytest.mark.parametrize(
    ("blocks_wide", "entropy", "expected"),
    [
        (4, b"", ScanResult.SHORT),
        (4, b"\x00", ScanResult.COMPLETE),  # 4 blocks x (DC "0" + EOB "0") = 8 bits exactly
        (4, b"\x00\x00", ScanResult.EXTRA),  # exactly one whole byte left
        (3, b"\x03", ScanResult.COMPLETE),  # 6 bits and 2 bits of padding (any value)
        (5, b"\x00", ScanResult.SHORT),  # one block (2 bits) short
        (4, b"\xff\x00", ScanResult.INVALID),  # stuffed FF: the bit 1 is no code
        (4, b"\x00\xff\x00", ScanResult.EXTRA),
    ],
)
def test_one_bit_codes_end_where_counted(
    blocks_wide: int, entropy: bytes, expected: ScanResult
) -> None:
    one_code = ([1] + [0] * 15, b"\x00")  # the code "0": DC size 0 / AC end of block
    header = _header(one_code, one_code, 8 * blocks_wide, 8)
    assert _both(header, entropy) is expected


@pytest.mark.parametrize(
    ("ac_symbols", "entropy", "expected"),
    [
        # DC "0"; AC "0" = ZRL (16 zeros), "1" = the second symbol; one block, 1-bit padding
        (b"\xf0\x00", bytes([0b0_0000_1_11]), ScanResult.INVALID),  # 4 ZRL: coefficient 65
        (b"\xf0\x00", bytes([0b0_000_1_111]), ScanResult.COMPLETE),  # 3 ZRL + end of block
        (b"\xf0\xe1", bytes([0b0_000_1_0_11]), ScanResult.COMPLETE),  # 49 + run 14 + 1 = 64
        (b"\xf0\xe4", bytes([0b0_000_1_010]), ScanResult.SHORT),  # 4 magnitude bits, 3 left
    ],
)
def test_the_coefficient_count_ends_a_block_at_64(
    ac_symbols: bytes, entropy: bytes, expected: ScanResult
) -> None:
    header = _header(([1] + [0] * 15, b"\x00"), ([2] + [0] * 15, ac_symbols), 8, 8)
    assert _both(header, entropy) is expected


def test_each_result_code_is_reachable() -> None:
    # the generated inputs reach every result code (else a wrong code could go unnoticed)
    y, x = np.mgrid[0:40, 0:48]
    header, entropy = split_jpeg(encode_gray((127 + 100 * np.sin(x / 3 + y / 5)).astype(np.uint8)))
    seen = {
        _both(header, entropy),
        _both(header, entropy[:-5]),
        _both(header, entropy + entropy),
        _both(header, b"\xff\xff\xff\xff" * 40),
    }
    assert seen == {ScanResult.COMPLETE, ScanResult.SHORT, ScanResult.EXTRA, ScanResult.INVALID}


# ---------------------------------------------------------------------------- real frames
@pytest.fixture(scope="module")
def emulator_frames() -> list[tuple[bytes, bytes]]:
    """Frames as the emulated GAP8 encodes them (rendered scene, GAP8 header, Annex K tables)."""
    drone = Drone("u-turn", 3, Faults())
    frames = []
    for i in range(3):
        t_ns = 1_000_000_000 + i * 700_000_000
        capture = drone.camera.capture(drone.pose_at(t_ns), t_ns, i)
        encoded = encode_gap8(capture.image)
        frames.append((encoded.header, encoded.entropy))
    return frames


def test_a_real_frame_is_complete_and_a_cut_one_is_not(
    emulator_frames: list[tuple[bytes, bytes]],
) -> None:
    for header, entropy in emulator_frames:
        tables = parse_tables(header)
        assert tables is not None and tables.blocks == 41 * 31  # 324x244 in 8x8 blocks
        assert len(entropy) > 1000
        assert _both(header, entropy) is ScanResult.COMPLETE
        # an overflowed encoder buffer: the scan cut at 60 %, OpenCV would still "decode" it
        assert _both(header, entropy[: len(entropy) * 6 // 10]) is ScanResult.SHORT
        # a connection that began on a chunk boundary (>= 765 B into the frame)
        assert _both(header, entropy[765:]) in (ScanResult.SHORT, ScanResult.INVALID)
        assert _both(header, entropy + entropy) is ScanResult.EXTRA  # two frames merged


def test_the_c_walk_rejects_tables_of_the_wrong_size() -> None:
    ok = parse_tables(split_jpeg(encode_gray(np.zeros((8, 8), np.uint8)))[0])
    assert isinstance(ok, HuffmanTables)
    with pytest.raises(ValueError, match="lookup table"):
        _jpegscan.walk(b"\x00" * 10, ok.ac, 1, b"\x00")
    with pytest.raises(ValueError, match="blocks"):
        _jpegscan.walk(ok.dc, ok.ac, -1, b"\x00")
    with pytest.raises(TypeError):
        _jpegscan.walk(ok.dc, ok.ac, 1, "not bytes")  # type: ignore[arg-type]
    # any buffer: bytearray and memoryview give the same answer as bytes
    header, entropy = split_jpeg(encode_gray(np.arange(64, dtype=np.uint8).reshape(8, 8)))
    tables = parse_tables(header)
    assert tables is not None
    expected = walk_py(tables, entropy)
    for buffer in (entropy, bytearray(entropy), memoryview(entropy)):
        assert _jpegscan.walk(tables.dc, tables.ac, tables.blocks, buffer) == 0
    assert expected is ScanResult.COMPLETE


def test_the_c_walk_runs_on_many_threads_at_once(
    emulator_frames: list[tuple[bytes, bytes]],
) -> None:
    # the walk releases the GIL: concurrent walks of shared tables must not disturb each other
    header, entropy = emulator_frames[0]
    results: list[ScanResult] = []
    lock = threading.Lock()

    def work() -> None:
        mine = [scan_entropy(header, entropy if i % 2 else entropy[:-9]) for i in range(200)]
        with lock:
            results.extend(mine)

    threads = [threading.Thread(target=work) for _ in range(4)]
    for thread in threads:
        thread.start()
    for thread in threads:
        thread.join()
    assert results.count(ScanResult.COMPLETE) == results.count(ScanResult.SHORT) == 400
