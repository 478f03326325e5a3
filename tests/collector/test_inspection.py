"""inspect: our recordings and foreign MCAP files, text and JSON."""

from __future__ import annotations

import io
import json
from pathlib import Path

from mcap.writer import Writer
from typer.testing import CliRunner

from collector.inspect import inspect_stream
from dronet_collect.cli import app
from schemas import topics
from tests.collector.mcap_samples import write_recording

runner = CliRunner()


def test_our_recording_has_rates_counts_and_metadata() -> None:
    stream = io.BytesIO()
    write_recording(stream, 2.0)
    result = inspect_stream(stream, "mem.mcap")
    by_topic = {s.topic: s for s in result.topics}
    assert by_topic[topics.CAMERA_IMAGE].messages == 20
    assert abs(by_topic[topics.CAMERA_IMAGE].rate_hz - 10.0) < 0.01
    assert abs(by_topic["/stm32/range"].rate_hz - 100.0) < 0.1
    assert by_topic[topics.SYNC_MATCH].messages == 0  # registered, no matcher in this test
    assert by_topic[topics.CAMERA_IMAGE].gaps == 0
    assert result.metadata["acquisition"]["light"] == "dark"
    assert result.anomalies == {}
    assert 1.9 < result.duration_s < 2.01


def _foreign_file(times_ns: list[int]) -> bytes:
    stream = io.BytesIO()
    writer = Writer(stream, use_chunking=False)
    writer.start(profile="ros2", library="someone-else")
    schema = writer.register_schema("std_msgs/String", "ros2msg", b"string data")
    channel = writer.register_channel("/chatter", "cdr", schema)
    for t in times_ns:
        writer.add_message(channel, t, b"\x00\x01", t)
    writer.finish()  # type: ignore[no-untyped-call]
    return stream.getvalue()


def test_a_foreign_file_with_a_gap() -> None:
    times = [i * 100_000_000 for i in range(10)] + [
        3_000_000_000 + i * 100_000_000 for i in range(10)
    ]
    result = inspect_stream(io.BytesIO(_foreign_file(times)), "ros.mcap")
    (chatter,) = result.topics
    assert (chatter.topic, chatter.schema, chatter.message_encoding) == (
        "/chatter",
        "std_msgs/String",
        "cdr",
    )
    assert chatter.messages == 20 and chatter.gaps == 1
    assert chatter.longest_gap_ms is not None and abs(chatter.longest_gap_ms - 2100) < 1
    assert result.profile == "ros2"


def test_cli_inspect_json_and_text(tmp_path: Path) -> None:
    path = tmp_path / "a.mcap"
    stream = io.BytesIO()
    write_recording(stream, 1.0)
    path.write_bytes(stream.getvalue())
    result = runner.invoke(app, ["inspect", str(path), "--json"])
    assert result.exit_code == 0, result.output
    doc = json.loads(result.output)
    assert {t["topic"] for t in doc["topics"]} >= {topics.CAMERA_IMAGE, "/stm32/state"}
    text = runner.invoke(app, ["inspect", str(path)])
    assert text.exit_code == 0 and "/camera/image" in text.output and "light = dark" in text.output


def test_cli_inspect_of_a_broken_file_is_one_line_and_suggests_recover(tmp_path: Path) -> None:
    stream = io.BytesIO()
    write_recording(stream, 1.0, finish=False)
    path = tmp_path / "a.mcap.part"
    path.write_bytes(stream.getvalue())
    result = runner.invoke(app, ["inspect", str(path)])
    assert result.exit_code == 2
    assert result.output.count("\n") == 1 and "dronet-collect recover" in result.output


def test_a_crash_in_the_flight_block_is_an_anomaly() -> None:
    from collector.camera.frame import DecoderCounters
    from collector.mcap_sink import McapSink
    from collector.radio import RadioSample
    from collector.session import RecordConfig, RecordingSession
    from tests.collector.mcap_samples import T0_NS, FakeClock, events

    stream = io.BytesIO()
    clock = FakeClock()
    config = RecordConfig("udp://127.0.0.1:1", "tcp://127.0.0.1:1", Path(), name="crash")
    sink = McapSink(stream, clock_ns=clock)
    session = RecordingSession(sink, config, None, DecoderCounters)
    flying, crashed, locked = 0x021A, 0x02A8, 0x0260  # supervisor.info as the firmware sets it
    infos = [flying] * 10 + [crashed] * 5 + [flying] * 3 + [crashed] * 2 + [locked]
    flight = [
        (
            T0_NS + 3 + k * 50_000_000,
            # one STM32 counter for every block: the tick at that time (15 ms a tick)
            RadioSample("flight", k * 50 // 15, {"supervisor.info": info, "ctrltarget.vx": 0.0}, 0),
        )
        for k, info in enumerate(infos)
    ]
    for t_ns, event in sorted([*events(1.0), *flight], key=lambda pair: pair[0]):
        clock.now_ns = t_ns - T0_NS
        if isinstance(event, RadioSample) and event.block == "flight":
            event = RadioSample(event.block, event.tick_raw, event.values, t_ns)
        session.handle(event)  # type: ignore[arg-type]
    sink.finish()
    result = inspect_stream(stream, "crash.mcap")
    assert result.anomalies == {"drone: crashed": 2, "drone: locked": 1}


def test_the_frame_cut_when_the_camera_stopped_is_the_stream_end_in_the_stop_summary() -> None:
    """A frame cut mid-flight (a TCP drop) is an anomaly; the one in flight when the camera
    stopped for good is the end of the stream, in the recorder's summary as in ``inspect``."""
    import dataclasses

    from collector.camera.frame import DecodedFrame, DecoderCounters, FrameStatus
    from collector.mcap_sink import McapSink
    from collector.session import RecordConfig, RecordingSession, RecordResult
    from tests.collector.mcap_samples import T0_NS, FakeClock, events

    stream = io.BytesIO()
    clock = FakeClock()
    config = RecordConfig("udp://127.0.0.1:1", "tcp://127.0.0.1:1", Path(), name="cut")
    session = RecordingSession(McapSink(stream, clock_ns=clock), config, None, DecoderCounters)
    timeline = list(events(1.0))
    last_ns = timeline[-1][0]

    def cut(seq: int, t_ns: int) -> DecodedFrame:
        template = next(e for _t, e in timeline if isinstance(e, DecodedFrame))
        return dataclasses.replace(
            template, seq=seq, tick=-1, status=FrameStatus.TRUNCATED, jpeg=b"", host_receive_ns=t_ns
        )

    timeline.insert(5, (timeline[4][0], cut(100, timeline[4][0])))  # mid-flight: an anomaly
    timeline.append((last_ns + 1, cut(101, last_ns + 1)))  # the camera stopped inside it
    for t_ns, event in timeline:
        clock.now_ns = t_ns - T0_NS
        session.handle(event)  # type: ignore[arg-type]
    session.sink.finish()
    found = inspect_stream(stream, "cut.mcap")
    assert found.anomalies["camera frame: truncated"] == 1
    assert found.stream_end == {"camera frame: truncated": 1, "collector log: anomaly": 1}
    result = RecordResult(
        Path("cut.mcap"), 1.0, session.frames, session.images, session.samples, 0,
        DecoderCounters(truncated=2), 0, 0, cut_at_end=session.cut_at_end,
    )  # fmt: skip
    line = result.summary_line()
    assert "anomalies 1 (truncated 1," in line, line
    assert "stream end: 1 frame cut as the camera stopped" in line, line
    clean = dataclasses.replace(result, camera=DecoderCounters(truncated=1), cut_at_end=1)
    assert "anomalies 0 (truncated 0," in clean.summary_line()
