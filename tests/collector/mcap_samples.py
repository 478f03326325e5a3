"""Small recordings written through the real recorder session (no sockets), for unit tests."""

from __future__ import annotations

import dataclasses
import io
from collections.abc import Iterator
from pathlib import Path

import numpy as np

from collector.camera.frame import DecodedFrame, DecoderCounters
from collector.camera.stream import StreamDecoder
from collector.mcap_sink import McapSink
from collector.radio import RadioSample
from collector.session import LogEvent, RecordConfig, RecordingSession
from schemas.wire import NinaOrder
from tests.collector.gap8_stream import random_jpeg, stream_writes

T0_NS = 1_800_000_000_000_000_000  # host time of the first event


class FakeClock:
    """A monotonic clock the test advances."""

    def __init__(self) -> None:
        self.now_ns = 0

    def __call__(self) -> int:
        return self.now_ns


def decoded_frames(n: int, seed: int = 0) -> list[DecodedFrame]:
    rng = np.random.default_rng(seed)
    jpegs = [random_jpeg(rng) for _ in range(n)]
    ticks = [7 * i + 3 for i in range(n)]
    decoder = StreamDecoder()
    frames: list[DecodedFrame] = []
    for i, data in enumerate(stream_writes(jpegs, ticks, NinaOrder.A)):
        frames += decoder.feed(data, T0_NS + i)
    assert len(frames) == n
    return frames


def events(seconds: float, seed: int = 0) -> Iterator[tuple[int, object]]:
    """(host ns, event) at 10 frames/s and 100 samples/s per 10 ms block, in time order."""
    n_frames = int(seconds * 10)
    frames = decoded_frames(n_frames, seed)
    out: list[tuple[int, object]] = []
    for i, frame in enumerate(frames):
        t = T0_NS + i * 100_000_000
        out.append((t, dataclasses.replace(frame, host_receive_ns=t)))
    for k in range(int(seconds * 100)):
        t = T0_NS + k * 10_000_000 + 1
        tick = (k * 2) // 3
        out.append(
            (
                t,
                RadioSample(
                    "range",
                    tick,
                    {
                        "range.front": 1000 + k,
                        "mRange.rangeStatusFront": 0,
                        "controller.yawRate": 0.5,
                        "ctrltarget.yaw": -3.0,
                        "stateEstimateZ.rateYaw": 7,
                    },
                    t,
                ),
            )
        )
        out.append(
            (
                t + 1,
                RadioSample(
                    "state",
                    tick,
                    {
                        "stateEstimate.x": 0.01 * k,
                        "stateEstimate.y": 0.0,
                        "stateEstimate.z": 0.5,
                        "stateEstimate.yaw": 90.0,
                        "pm.vbat": 3.9,
                    },
                    t + 1,
                ),
            )
        )
    out.append((T0_NS + 5, LogEvent("info", "connect: radio udp://127.0.0.1:1", T0_NS + 5)))
    return iter(sorted(out, key=lambda pair: pair[0]))


def write_recording(
    stream: io.BufferedIOBase | io.BytesIO,
    seconds: float = 2.0,
    *,
    finish: bool = True,
    flush_interval_ns: int = 500_000_000,
    clock: FakeClock | None = None,
) -> RecordingSession:
    """Write ``seconds`` of events; the fake clock follows the host times of the events."""
    clock = clock or FakeClock()
    config = RecordConfig(
        radio_uri="udp://127.0.0.1:1",
        camera_uri="tcp://127.0.0.1:1",
        out_dir=Path(),
        name="test",
        metadata={"acquisition": {"scenario": "indoor", "light": "dark"}},
    )
    sink = McapSink(
        stream,  # type: ignore[arg-type]
        clock_ns=clock,
        flush_interval_ns=flush_interval_ns,
        chunk_size_bytes=8 * 1024 * 1024,
    )
    session = RecordingSession(sink, config, None, DecoderCounters)
    for name, record in config.metadata.items():
        sink.add_metadata(name, record)
    for t_ns, event in events(seconds):
        clock.now_ns = t_ns - T0_NS
        session.handle(event)  # type: ignore[arg-type]
    if finish:
        sink.finish()
    return session
