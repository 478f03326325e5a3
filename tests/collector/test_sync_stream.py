"""The stream-span latency: the decoder's first-byte time and the robust span line."""

from __future__ import annotations

import math

import numpy as np
import pytest

from collector.camera.stream import StreamDecoder
from collector.sync import SyncConfig, SyncEngine
from collector.sync.latency import LatencySource, fit_stream_line
from schemas.wire import LOG_BLOCKS, NinaOrder
from tests.collector.gap8_stream import frame_writes, random_jpeg, split_jpeg

MS = 1_000_000


def _always(jpeg: bytes, width: int, height: int) -> bool:
    return True


@pytest.mark.parametrize("order", [NinaOrder.A, NinaOrder.B])
def test_decoder_records_the_host_time_of_the_first_entropy_bytes(order: NinaOrder) -> None:
    header, entropy = split_jpeg(random_jpeg(np.random.default_rng(3), 64, 48))
    assert len(entropy) > 300
    writes = [header]
    for tick in (10, 20):
        writes += frame_writes(header, entropy, tick, order, [100, 100, 100])
    decoder = StreamDecoder(_always)
    frames = []
    times = [1_000 * (i + 1) for i in range(len(writes))]
    for data, t in zip(writes, times, strict=True):
        frames += decoder.feed(data, t)
    assert [f.tick for f in frames] == [10, 20]
    # frame 0: its first chunk is write 1; frame 1's first chunk comes after frame 0's header
    per_frame = (len(writes) - 1) // 2
    assert [f.host_first_byte_ns for f in frames] == [times[1], times[1 + per_frame]]
    assert all(f.host_receive_ns > f.host_first_byte_ns for f in frames)


def test_span_line_ignores_late_first_chunks() -> None:
    rng = np.random.default_rng(0)
    size = rng.uniform(3000, 7000, 400)
    span = -1.5 * MS + size * (3.2 * MS / 785) + rng.normal(0, 0.3 * MS, 400)
    span[::10] -= 12 * MS  # the first chunk was read late, with the next ones
    line = fit_stream_line(size, span, min_frames=20)
    assert line is not None
    assert line.slope_ns_per_byte == pytest.approx(3.2 * MS / 785, rel=0.03)
    assert line.intercept_ns == pytest.approx(-1.5 * MS, abs=0.3 * MS)
    assert line.frames < 380  # the late ones were rejected


def test_span_line_declines_without_a_usable_relation() -> None:
    size = np.full(50, 4000.0)
    assert fit_stream_line(size, np.full(50, 15.0 * MS), min_frames=20) is None  # one size
    few = np.linspace(3000, 7000, 10)
    assert fit_stream_line(few, few * 4000, min_frames=20) is None  # too few frames
    many = np.linspace(3000, 7000, 100)
    assert fit_stream_line(many, 30 * MS - many * 1000, min_frames=20) is None  # shrinking
    nan = np.full(100, math.nan)
    assert fit_stream_line(many, nan, min_frames=20) is None  # an old file: no spans


def test_engine_uses_the_stream_line_when_image_motion_is_absent() -> None:
    # 60 s of 100 Hz range samples and 10 Hz frames on a perfect clock; no image motion (NaN),
    # so the image fit declines: each frame's latency comes from its size via the span line
    cfg = SyncConfig()
    engine = SyncEngine(LOG_BLOCKS, cfg)
    host0 = 1_700_000_000 * 10**9
    names = {spec.name: spec.variables for spec in LOG_BLOCKS}
    tick_ns = cfg.nominal_tick_ns
    rng = np.random.default_rng(1)
    states: dict[int, tuple[str, int, dict[str, float]]] = {}
    frames: dict[int, tuple[int, int, int, int]] = {}
    events: list[tuple[int, int, int]] = []  # (host, kind, key into states / frames)
    for k in range(6000):
        t = 10 * MS * k + 20 * MS
        for spec in LOG_BLOCKS:
            values = dict.fromkeys(names[spec.name], 1.0)
            states[len(states)] = (spec.name, t // tick_ns, values)
            events.append((host0 + t, 0, len(states) - 1))
    truth = {}
    for j in range(600):
        t_exp = 100 * MS * j + 50 * MS
        size = int(rng.uniform(3000, 7000))
        chunks = -(-(size - cfg.stream_overhead_bytes) // 785)
        latch = t_exp + 12 * MS + chunks * 3_200_000
        first = latch - (chunks - 1) * 3_200_000
        tick = latch // tick_ns
        truth[j] = t_exp
        frames[j] = (j, tick, host0 + first + 400_000, size)
        events.append((host0 + latch + 400_000, 1, j))
    for host, kind, key in sorted(events, key=lambda e: (e[0], e[1])):
        if kind == 0:
            name, s_tick, values = states[key]
            engine.push_state(name, s_tick, host, values)
        else:
            seq, f_tick, first, size = frames[key]
            engine.push_frame(
                seq, f_tick, host, math.nan, True, first_byte_ns=first, size_bytes=size
            )
    matches = engine.finish()
    summary = engine.summary()
    assert summary.latency.source is LatencySource.STREAM
    assert 20 * MS < summary.latency.latency_ns < 45 * MS
    errors = [abs(m.t_exposure_ns - truth[m.frame_seq]) for m in matches if m.matched]
    assert len(errors) > 500
    assert float(np.median(errors)) < 4 * MS  # the prior (40 ms) would be off by ~10 ms
