"""The host-clock matcher on the emulator's own CPX streamer and STM32, in process (no sockets).

The emulator's GAP8 writes and log samples are stamped with their simulated times (+ 0.3 ms) as
host times, decoded by the CPX decoder and matched; the truth is the emulator's frame truth.
"""

from __future__ import annotations

import zlib

import numpy as np

from collector.camera.cpx import CpxDecoder
from collector.matching import FrameEvent, StateSample
from collector.sync.online import host_clock_matcher
from firmware_stubs.faults import Faults
from firmware_stubs.gap8 import Gap8, Gap8Config
from firmware_stubs.world.drone import Drone
from schemas.wire import LOG_BLOCKS, LOG_TICK_MODULUS, CameraProtocol

HOST0 = 1_700_000_000_000_000_000
DELAY_NS = 300_000
FLIGHT_NS = 12_000_000_000


def test_cpx_frames_are_matched_within_the_time_budget_of_their_true_exposure() -> None:
    drone = Drone("u-turn", 4, Faults())
    gap8 = Gap8(drone, Gap8Config(protocol=CameraProtocol.CPX))
    events: list[tuple[int, int, object]] = [(w.t_ns, 0, w) for w in gap8.pop_due(FLIGHT_NS)]
    for block in LOG_BLOCKS:
        events += [(t, 1, block) for t in range(200_000_000, FLIGHT_NS, block.period_ms * 10**6)]
    events.sort(key=lambda e: (e[0], e[1]))
    decoder, matcher = CpxDecoder(), host_clock_matcher(LOG_BLOCKS, {})
    exposure: dict[int, int] = {}
    crc_of: dict[int, int] = {}
    for t, kind, item in events:
        host = HOST0 + t + DELAY_NS
        if kind == 0:
            truth = getattr(item, "truth", None)
            if truth is not None:
                exposure[truth.jpeg_crc32] = truth.exposure_ns
            for f in decoder.feed(getattr(item, "data", b""), host):
                crc_of[f.seq] = zlib.crc32(f.jpeg)
                jpeg = f.jpeg if f.status.value == "ok" else b""
                matcher.add_frame(
                    FrameEvent(
                        f.seq, f.tick, f.epoch, host, f.status.value, jpeg, f.host_first_byte_ns
                    )
                )
        else:
            values = drone.log_values(t)
            tick = drone.stm32_tick(t)
            names = getattr(item, "variables", ())
            sample = StateSample(
                getattr(item, "name", ""), tick, tick % LOG_TICK_MODULUS, 0, host,
                {k: values[k] for k in names},
            )  # fmt: skip
            matcher.add_state(sample)
    rows = [m.body for m in matcher.finish()]
    assert {r["method"] for r in rows} == {"host_clock"}
    held = [r for r in rows if crc_of[int(r["frame_seq"])] in exposure]  # type: ignore[call-overload]
    matched = [r for r in held if r["matched"]]
    assert len(matched) >= 0.95 * len(held) > 250
    errors = [
        abs(int(r["t_exposure_ns"]) - exposure[crc_of[int(r["frame_seq"])]]) / 1e6  # type: ignore[call-overload]
        for r in matched
    ]
    error_ms = np.array(errors, dtype=np.float64)
    assert np.percentile(error_ms, 50) <= 10 and np.percentile(error_ms, 99) <= 30
    assert matcher.metadata()["method"] == "host_clock"
