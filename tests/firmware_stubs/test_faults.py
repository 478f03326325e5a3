"""Fault switches: what each one does to the streams (pure parts, then the real sockets)."""

from __future__ import annotations

import itertools
import socket
import struct
import threading
import zlib
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from typing import Any, cast

import numpy as np
import pytest

from firmware_stubs.clock import ClockConfig, TickClock
from firmware_stubs.config import EmulatorConfig
from firmware_stubs.faults import Faults, parse_faults
from firmware_stubs.gap8 import Gap8, Gap8Config
from firmware_stubs.server import Emulator
from firmware_stubs.world.drone import Drone
from tests.firmware_stubs.conftest import RunningEmulator
from tests.firmware_stubs.stream_client import receive_frames


def test_final_4b_makes_nina_drop_final_footer_and_header() -> None:
    gap8 = Gap8(Drone("u-turn", 0, Faults()), Gap8Config(final_4b_rate=1.0))
    writes = gap8.pop_due(2_000_000_000)
    assert writes and all(w.truth is None for w in writes)  # no frame ever completes
    assert b"\xff\xd9" not in [w.data for w in writes]
    assert not any(w.data.startswith(b"\xff\xd8") for w in writes)


def test_camera_stall_leaves_a_gap_but_ticks_run_on() -> None:
    config = Gap8Config(stall_at_ns=2_000_000_000, stall_ns=1_500_000_000)
    gap8 = Gap8(Drone("u-turn", 0, Faults()), config)
    truths = [w.truth for w in gap8.pop_due(6_000_000_000) if w.truth is not None]
    gaps = np.diff([t.exposure_ns for t in truths])
    assert gaps.max() >= 1_400_000_000 and np.median(gaps) < 150_000_000
    tick_gap = np.diff([t.tick for t in truths]).max()
    assert tick_gap >= 1_400_000_000 / 15_100_000


def test_stm32_counter_offset_and_lost_ticks() -> None:
    config = ClockConfig(stm32_offset=1, stm32_lost_ticks_ns=3_000_000_000)
    clock = TickClock(config, np.random.default_rng(0))
    assert clock.stm32_tick_at(1_000_000_000) == clock.gap8_tick_at(1_000_000_000) + 1
    assert clock.stm32_tick_at(4_000_000_000) == clock.gap8_tick_at(4_000_000_000) - 1


# ------------------------------------------------------------------ the real sockets


@contextmanager
def running(*faults: str, time_scale: float = 5.0) -> Iterator[Emulator]:
    config = EmulatorConfig(
        scenario="u-turn",
        time_scale=time_scale,
        radio_port=0,
        camera_port=0,
        faults=parse_faults(faults),
    )
    emu = Emulator(config)
    thread = threading.Thread(target=emu.serve, daemon=True)
    thread.start()
    try:
        yield emu
    finally:
        emu.request_stop()
        thread.join(timeout=10)


def _log_packets(emu: Emulator, seconds: float) -> list[bytes]:
    """Create and start one 100 Hz block (range.front, u16) from a raw UDP client."""
    port = int(emu.radio_uri.rsplit(":", 1)[1])
    got = []
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
        sock.connect(("127.0.0.1", port))
        sock.settimeout(0.5)
        sock.send(b"\x5d\x06\x01\x22\x00\x00")  # CREATE_V2 block 1: range.front
        assert sock.recv(64) == b"\x51\x06\x01\x00"
        sock.send(b"\x5d\x03\x01\x01")  # START, 10 ms
        assert sock.recv(64) == b"\x51\x03\x01\x00"
        deadline = threading.Event()
        threading.Timer(seconds, deadline.set).start()
        while not deadline.is_set():
            try:
                data = sock.recv(64)
            except TimeoutError:
                continue
            if data[:1] == b"\x52":
                got.append(data)
            sock.send(b"\xfc\x00")  # keep the 2 s watchdog happy, as cflib's pings do
    return got


def _keys(rows: list[dict[str, Any]]) -> list[tuple[int, int]]:
    return [(int(r["tick"]) & 0xFFFFFF, int(r["range.front"])) for r in rows]


def _wire_keys(packets: list[bytes]) -> list[tuple[int, int]]:
    return [(int.from_bytes(p[2:5], "little"), struct.unpack("<H", p[5:7])[0]) for p in packets]


@pytest.mark.slow
@pytest.mark.parametrize("fault", ["radio_loss=0.2", "radio_dup=0.2", "radio_reorder=0.2"], ids=str)
def test_radio_faults_touch_logdata_only_and_the_truth_says_what_was_sent(fault: str) -> None:
    with running(fault) as emu:
        packets = _log_packets(emu, 1.0)
    rows: list[dict[str, Any]] = emu.truth.samples
    assert len(packets) > 50  # ~300 on an idle box (100 Hz, 3 blocks); fewer on a loaded one
    # what arrived is what the truth says was sent, in order (a busy test client may miss a
    # few datagrams from a full receive buffer: allow that, never anything unsent)
    sent = iter(_keys(rows))
    assert all(key in sent for key in _wire_keys(packets))
    assert len(packets) >= 0.95 * len([r for r in rows if r["true_ns"] <= rows[0]["true_ns"] + 1e9])
    n_expected = (max(r["true_ns"] for r in rows) - min(r["true_ns"] for r in rows)) / 10e6
    keys = _keys(rows)
    if fault.startswith("radio_loss"):
        assert 0.7 < len(rows) / n_expected < 0.9
    elif fault.startswith("radio_dup"):
        assert 1.1 < len(rows) / n_expected < 1.3 and len(set(keys)) < len(keys)
    else:
        times = [int(r["true_ns"]) for r in rows]
        assert any(b < a for a, b in itertools.pairwise(times))


@pytest.mark.slow
def test_stm32_reboot_starts_a_new_epoch_from_tick_0() -> None:
    with running("stm32_reboot_s=2.0", time_scale=2.0) as emu:  # silent 300 ms, pulse at 600
        _log_packets(emu, 1.6)
    rows: list[dict[str, Any]] = emu.truth.samples
    epochs = [int(r["epoch"]) for r in rows]
    assert epochs[0] == 0 and epochs[-1] == 1
    after = [r for r in rows if r["epoch"] == 1]
    # silent while rebooting, tick 0 until the new reset pulse, then counting from 0
    assert min(int(r["true_ns"]) for r in after) >= 2_300_000_000
    ticks = [int(r["tick"]) for r in after]
    assert ticks[0] == 0 and 0 < ticks[-1] < 200 and ticks == sorted(ticks)


@pytest.mark.slow
def test_tcp_close_mid_frame_then_reconnect(
    emulator_factory: Callable[..., RunningEmulator],
) -> None:
    emu = emulator_factory("--time-scale", "3", "--fault", "tcp_close_s=2.0")
    first = receive_frames(emu.camera_port, "A", seconds=3.0)  # ends at the close (EOF)
    second = receive_frames(emu.camera_port, "A", seconds=1.0)
    assert emu.stop() == 0
    import pandas as pd

    truth = pd.read_parquet(emu.truth / "frames.parquet").set_index("jpeg_crc32")
    assert len(first) >= 5 and len(second) >= 3
    exposure = [
        [cast(float, truth.loc[zlib.crc32(f.jpeg), "exposure_ns"]) for f in run]
        for run in (first, second)
    ]
    assert max(exposure[0]) < 2.0e9 < min(exposure[1])  # the close ended the first stream
