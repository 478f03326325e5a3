"""One epoch rule for every topic: the recorder's ``/stm32/*`` and ``/sync/match`` agree."""

from __future__ import annotations

import dataclasses
import io
import json
from pathlib import Path

import numpy as np
from mcap.reader import make_reader

from collector.camera.frame import DecoderCounters
from collector.mcap_sink import McapSink
from collector.radio import RadioSample
from collector.session import RecordConfig, RecordingSession
from collector.sync.online import recorder_matcher
from schemas import topics
from tests.collector.mcap_samples import FakeClock, decoded_frames
from tests.collector.test_sync_sim import SimConfig, simulate

MS = 1_000_000


def _record(late_ticks: int) -> bytes:
    """A simulated flight (an STM32 reboot, duplicates, reordering, one range packet
    ``late_ticks`` late) through the recorder's session and its online matcher."""
    rec = simulate(
        SimConfig(duration_s=24, reboot_at_s=5.0, duplicates=0.01, reorder=0.02),
        np.random.default_rng(7),
    )
    events: list[tuple[int, int, object]] = []
    for table in rec.states:
        hosts = table.host_ns.tolist()
        if table.spec.name == "range":  # one packet held back: it arrives late_ticks later
            hosts[len(hosts) // 8] += late_ticks * 15 * MS
        for r, host_ns in enumerate(hosts):
            values = {name: float(col[r]) for name, col in table.values.items()}
            sample = RadioSample(table.spec.name, int(table.tick_raw[r]), values, host_ns)
            events.append((host_ns, 0, sample))
    jpegs = decoded_frames(rec.frames.seq.size, seed=3)
    for j, frame in enumerate(jpegs):
        tick, at = int(rec.frames.tick[j]), int(rec.frames.host_ns[j])
        events.append((at, 1, dataclasses.replace(frame, tick=tick, host_receive_ns=at)))
    events.sort(key=lambda e: (e[0], e[1]))
    stream, clock = io.BytesIO(), FakeClock()
    config = RecordConfig("udp://127.0.0.1:1", "tcp://127.0.0.1:1", Path(), "t")
    sink = McapSink(stream, clock_ns=clock, chunk_size_bytes=8 * 1024 * 1024)
    session = RecordingSession(sink, config, recorder_matcher(config.blocks, {}), DecoderCounters)
    for at, _kind, event in events:
        clock.now_ns = at
        session.handle(event)  # type: ignore[arg-type]
    session.write_matches(session.matcher.finish() if session.matcher else [])
    sink.finish()
    return stream.getvalue()


def test_every_match_names_a_sample_the_file_holds_with_that_epoch_and_tick() -> None:
    """A range packet 40 ticks late is past the reorder window (32): a new epoch for the
    matcher and, by the same rule, for ``/stm32/*`` (the recorder's own unwrapper once had a
    64-tick window: the file then named one sample with two epochs)."""
    data = _record(late_ticks=40)
    samples: dict[tuple[int, int], list[float]] = {}
    matches = []
    for _s, channel, message in make_reader(io.BytesIO(data)).iter_messages():
        body = json.loads(message.data) if channel.message_encoding == "json" else None
        if channel.topic == "/stm32/range" and body is not None:
            samples.setdefault((body["epoch"], body["tick"]), []).append(body["range"]["front"])
        elif channel.topic == topics.SYNC_MATCH and body is not None:
            matches.append(body)
    epochs = {e for e, _t in samples}
    assert len(epochs) >= 3  # the reboot and the late packet
    matched = [m for m in matches if m["matched"]]
    assert {m["state_epoch"] for m in matched} >= {0, max(epochs)}
    for m in matched:
        ranges = samples.get((m["state_epoch"], m["state_tick"]))
        assert ranges is not None, m  # the sample it names is in the file with that epoch
        assert m["range_mm"] in [round(r) for r in ranges], m
