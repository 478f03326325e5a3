"""An emulator behind its schedule (a busy box) catches up without sending stale frames.

The emulator renders one frame per loop turn, so after a stall it works through frames whose
time has passed. Writes due before a TCP client went belonged to that connection: the next
client must not get them (it would see frames from before a TCP close). Writes due before the
first client connected still go to it (a lagging emulator at a high --time-scale would else send
nothing at all). The stall is real: the process is SIGSTOPped.
"""

from __future__ import annotations

import os
import signal
import threading
import time
import zlib
from collections.abc import Callable
from typing import cast

import pandas as pd
import pytest

from tests.firmware_stubs.conftest import RunningEmulator
from tests.firmware_stubs.stream_client import receive_frames

SCALE = 3.0
CLOSE_S = 2.0  # simulated
STALL_AT_S = 1.2  # simulated; the stall ends at ~3.0 s simulated, after the close


@pytest.mark.slow
def test_a_client_connecting_during_a_catch_up_gets_no_frame_from_before_the_close(
    emulator_factory: Callable[..., RunningEmulator],
) -> None:
    # simulated time starts with the client's connect, so a slow start-up cannot put the
    # close before the stall
    emu = emulator_factory(
        "--time-scale", str(SCALE), "--fault", f"tcp_close_s={CLOSE_S}", "--start-on-connect"
    )
    pid = emu.proc.pid
    stopped_at: list[float] = []

    def stall() -> None:
        time.sleep(max(0.0, STALL_AT_S / SCALE - 0.1))
        os.kill(pid, signal.SIGSTOP)
        stopped_at.append(time.monotonic())
        time.sleep(0.6)  # 1.8 s simulated: the close is due when it wakes up
        os.kill(pid, signal.SIGCONT)

    stall_thread = threading.Thread(target=stall)
    stall_thread.start()
    first = receive_frames(emu.camera_port, "A", seconds=4.0)  # ends at the close (EOF)
    first_ended_at = time.monotonic()
    stall_thread.join()
    assert stopped_at and stopped_at[0] < first_ended_at  # the close came after the stall
    connected_s = time.monotonic()
    second = receive_frames(emu.camera_port, "A", seconds=1.5)
    assert emu.stop() == 0
    truth = pd.read_parquet(emu.truth / "frames.parquet").set_index("jpeg_crc32")
    assert first and len(second) >= 3, (len(first), len(second))
    exposure_s = [
        [cast(float, truth.loc[zlib.crc32(f.jpeg), "exposure_ns"]) / 1e9 for f in run]
        for run in (first, second)
    ]
    assert max(exposure_s[0]) < CLOSE_S, exposure_s[0]
    # the second client connected after the stall, so after the close: nothing from before
    assert min(exposure_s[1]) > CLOSE_S, (exposure_s[1], connected_s)
