"""The GAP8/NINA TCP stream, read by a plain client written from the protocol doc."""

from __future__ import annotations

import time
import zlib
from collections.abc import Callable

import cv2
import numpy as np
import pandas as pd
import pytest

from tests.firmware_stubs.conftest import RunningEmulator
from tests.firmware_stubs.stream_client import receive_frames, robust_rate

pytestmark = pytest.mark.slow
MEAN_TICK_S = (15e6 * (1 + 80e-6) + 40e3) * 1e-9


@pytest.mark.parametrize(("order", "split"), [("A", 0.0), ("B", 0.3)])
def test_client_reassembles_valid_jpegs_with_increasing_ticks(
    emulator_factory: Callable[..., RunningEmulator], order: str, split: float
) -> None:
    # order B also runs with tcp_split: NINA writes cut into smaller sends change nothing for
    # a client with a carry-over buffer
    emu = emulator_factory(
        "--time-scale", "3", "--fault", f"nina_order={order}", "--fault", f"tcp_split={split}"
    )
    frames = receive_frames(emu.camera_port, order, seconds=2.5)
    assert emu.stop() == 0
    assert len(frames) >= 50, len(frames)  # ~7.5 s simulated at 10 frame/s
    for frame in frames:
        image = cv2.imdecode(np.frombuffer(frame.jpeg, np.uint8), cv2.IMREAD_UNCHANGED)
        assert image is not None and image.shape == (244, 324) and image.dtype == np.uint8
    ticks = np.array([f.tick for f in frames])
    assert np.all(np.diff(ticks) > 0)
    rate_hz = (len(ticks) - 1) / ((ticks[-1] - ticks[0]) * MEAN_TICK_S)
    assert rate_hz == pytest.approx(10.0, rel=0.10)
    # at time-scale 3 the ticks run 3x the clock model's rate against the host clock
    rate = robust_rate(ticks.tolist(), [f.host_ns for f in frames])
    assert rate == pytest.approx(3.0 / MEAN_TICK_S, rel=0.01)
    # every reassembled frame is byte-identical to what the emulator sent
    truth = pd.read_parquet(emu.truth / "frames.parquet").set_index("tick")
    for frame in frames:
        assert zlib.crc32(frame.jpeg) == truth.loc[frame.tick, "jpeg_crc32"]
        assert len(frame.jpeg) == truth.loc[frame.tick, "jpeg_bytes"]


def test_same_scenario_and_seed_give_byte_identical_frames(
    emulator_factory: Callable[..., RunningEmulator],
) -> None:
    runs = []
    for _ in range(2):
        emu = emulator_factory("--scenario", "u-turn", "--seed", "11", "--time-scale", "3")
        frames = receive_frames(emu.camera_port, "A", seconds=2.5)
        assert emu.stop() == 0
        runs.append({f.tick: f.jpeg for f in frames})
    common = set(runs[0]) & set(runs[1])
    assert len(common) >= 30
    assert all(runs[0][t] == runs[1][t] for t in common)
    # (another seed gives other bytes: tests/firmware_stubs/test_world.py, without sockets)


def test_duration_writes_the_truth_and_exits_0(
    emulator_factory: Callable[..., RunningEmulator],
) -> None:
    # through the root command, as the other stages start it (interface contract 1)
    emu = emulator_factory("--duration", "2", "--time-scale", "3", via_root=True)
    frames = receive_frames(emu.camera_port, "A", seconds=1.5)
    assert emu.proc.wait(timeout=20) == 0
    truth = pd.read_parquet(emu.truth / "frames.parquet")
    assert {f.tick for f in frames} <= set(truth["tick"])
    assert list(truth.columns[:10]) == [
        "seq", "tick", "exposure_ns", "latch_ns", "range_true_mm", "yaw_rate_cmd",
        "x_m", "y_m", "z_m", "yaw_rad",
    ]  # fmt: skip
    assert (truth["latch_ns"] > truth["exposure_ns"]).all()


def test_start_on_connect_holds_simulated_time_until_the_first_client(
    emulator_factory: Callable[..., RunningEmulator],
) -> None:
    """``--start-on-connect``: 1.5 s of wall time at 4x before anyone connects is not 6 s of
    flight gone (timed faults would have fired); --duration counts from the connect."""
    emu = emulator_factory("--time-scale", "4", "--duration", "4", "--start-on-connect")
    time.sleep(1.5)
    assert emu.proc.poll() is None  # 4 s simulated (1 s wall) would be over without the option
    frames = receive_frames(emu.camera_port, "A", seconds=2.0)
    assert emu.proc.wait(timeout=20) == 0
    truth = pd.read_parquet(emu.truth / "frames.parquet")
    assert len(frames) >= 20 and {f.tick for f in frames} <= set(truth["tick"])
    assert truth["exposure_ns"].min() < 1e9  # the first frame sent: near simulated 0, not 6 s
    assert truth["exposure_ns"].max() < 4.1e9
