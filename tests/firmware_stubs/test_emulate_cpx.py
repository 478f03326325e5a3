"""The emulated CPX image streamer: its packets, and a plain TCP client written from §5."""

from __future__ import annotations

import json
import socket
import struct
import subprocess
import sys
import time
import zlib
from collections.abc import Callable

import pandas as pd
import pytest

from firmware_stubs.cpx import cpx_frame
from tests.firmware_stubs.conftest import RunningEmulator

HEADER = b"\xff\xd8" + bytes(304)  # any 306 bytes: the packet writer does not look inside


def _lengths(packets: list[bytes]) -> list[int]:
    return [struct.unpack_from("<H", p)[0] for p in packets]


def test_a_frame_is_an_image_header_the_jpeg_header_1020_byte_chunks_and_the_footer() -> None:
    frame = cpx_frame(HEADER, bytes(2100), buffer_bytes=15 * 1024)
    assert frame.packets[0] == bytes.fromhex("0D00 63 05 BC 4401 F400 01 01") + struct.pack(
        "<I", 306 + 2100 + 2
    )
    assert _lengths(frame.packets) == [13, 308, 1022, 1022, 62, 4]
    assert all(p[2:4] == b"\x63\x05" for p in frame.packets)  # LP on every chunk
    assert (frame.damage, frame.carry) == ("", b"")


def test_an_exact_multiple_of_1020_ends_with_a_zero_length_chunk_which_can_be_lost() -> None:
    frame = cpx_frame(HEADER, bytes(2040), buffer_bytes=15 * 1024)
    assert _lengths(frame.packets) == [13, 308, 1022, 1022, 2, 4]
    lost = cpx_frame(HEADER, bytes(2040), buffer_bytes=15 * 1024, drop_empty_chunk=True)
    assert _lengths(lost.packets) == [13, 308, 1022, 1022, 4] and lost.lost_empty_chunk
    assert lost.damage == ""  # the frame is intact: a receiver counts bytes


def test_a_frame_over_the_buffer_is_cut_and_shifts_into_the_next() -> None:
    cut = cpx_frame(HEADER, bytes(5000), buffer_bytes=4096)
    assert cut.damage == "cpx_buffer_full" and len(cut.carry) == 904
    assert struct.unpack_from("<I", cut.packets[0], 11)[0] == 306 + 4096 + 2
    shifted = cpx_frame(HEADER, bytes(1000), buffer_bytes=4096, carry=cut.carry)
    assert shifted.damage == "cpx_shifted" and shifted.carry == b""


def read_cpx_frames(port: int, seconds: float) -> list[bytes]:
    """The JPEGs of a CPX stream, read as Bitcraze's viewer does: packet by packet, a frame is
    ``size`` bytes of payload after a 0xBC image header (frames begun before connect skipped)."""
    frames: list[bytes] = []
    buf = bytearray()
    image: bytearray | None = None
    size = 0
    with socket.create_connection(("127.0.0.1", port), timeout=5.0) as sock:
        sock.settimeout(0.2)
        deadline = time.monotonic() + seconds
        while time.monotonic() < deadline:
            try:
                data = sock.recv(4096)
            except TimeoutError:
                continue
            if not data:
                break
            buf += data
            while len(buf) >= 2 and len(buf) >= 2 + struct.unpack_from("<H", buf)[0]:
                length, route, function = struct.unpack_from("<HBB", buf)
                payload = bytes(buf[4 : 2 + length])
                del buf[: 2 + length]
                assert (route, function) == (0x63, 0x05)
                if len(payload) == 11 and payload[0] == 0xBC:
                    image, size = bytearray(), struct.unpack("<BHHBBI", payload)[5]
                elif image is not None:
                    image += payload
                    if len(image) == size:
                        frames.append(bytes(image))
                        image = None
    return frames


@pytest.mark.slow
def test_every_frame_read_from_the_cpx_stream_is_one_of_the_truth(
    emulator_factory: Callable[..., RunningEmulator],
) -> None:
    emu = emulator_factory("--time-scale", "3", "--camera-protocol", "cpx")
    frames = read_cpx_frames(emu.camera_port, seconds=2.5)
    assert emu.stop() == 0
    assert len(frames) >= 50, len(frames)
    truth = pd.read_parquet(emu.truth / "frames.parquet")
    assert (truth["tick"] == -1).all()  # no tick on this stream
    assert {zlib.crc32(f) for f in frames} <= set(truth["jpeg_crc32"])


@pytest.mark.slow
def test_frames_cut_at_a_small_encoder_buffer_are_not_in_the_truth_but_counted(
    emulator_factory: Callable[..., RunningEmulator],
) -> None:
    emu = emulator_factory(
        "--time-scale", "3", "--camera-protocol", "cpx", "--fault", "cpx_buffer_bytes=4100"
    )
    frames = read_cpx_frames(emu.camera_port, seconds=2.5)
    assert emu.stop() == 0
    truth = pd.read_parquet(emu.truth / "frames.parquet")
    injected = json.loads((emu.truth / "faults.json").read_text())
    assert injected.get("frames_cpx_buffer_full", 0) > 0, injected
    assert injected.get("frames_cpx_shifted", 0) > 0, injected
    intact = set(truth["jpeg_crc32"])
    damaged = [f for f in frames if zlib.crc32(f) not in intact]
    assert len(damaged) >= injected["frames_cpx_buffer_full"] - 2  # the last may be unread
    assert all(len(f) <= 306 + 4100 + 2 for f in frames)


@pytest.mark.parametrize(
    ("args", "needle"),
    [
        (["--camera-protocol", "wifi"], "bad --camera-protocol 'wifi'"),
        (["--camera-protocol", "cpx", "--fault", "final_4b=0.1"], "fault 'final_4b' belongs"),
    ],
)
def test_a_bad_protocol_or_a_pulp_fault_on_cpx_is_one_line_and_exit_2(
    args: list[str], needle: str
) -> None:
    done = subprocess.run(
        [sys.executable, "-m", "firmware_stubs", *args],
        capture_output=True,
        text=True,
        timeout=120,
        check=False,
    )
    assert done.returncode == 2
    assert needle in done.stderr and len(done.stderr.strip().splitlines()) == 1, done.stderr
