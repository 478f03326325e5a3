"""recover: truncated and damaged files, read until the damage, rewritten whole and verified."""

from __future__ import annotations

import functools
import io
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from mcap.reader import make_reader
from typer.testing import CliRunner

from collector.errors import RecordingError
from collector.recover import count_messages, readable_prefix, recover_file, recover_stream
from dronet_collect.cli import app
from tests.collector.mcap_samples import FakeClock, write_recording

runner = CliRunner()


def _unfinished(seconds: float = 3.0) -> tuple[bytes, FakeClock, int]:
    """A recording whose writer died: no summary; returns (bytes, clock, messages written)."""
    stream = io.BytesIO()
    clock = FakeClock()
    session = write_recording(stream, seconds, finish=False, clock=clock)
    return stream.getvalue(), clock, session.sink.message_count


@functools.cache
def _unfinished_and_complete(seconds: float) -> tuple[bytes, bytes]:
    complete = io.BytesIO()
    write_recording(complete, seconds)
    return _unfinished(seconds)[0], complete.getvalue()


def _log_times(data: bytes) -> list[int]:
    return [m.log_time for _s, _c, m in make_reader(io.BytesIO(data)).iter_messages()]


def _log_times_by_topic(data: bytes) -> dict[str, list[int]]:
    found: dict[str, list[int]] = {}
    for _s, channel, message in make_reader(io.BytesIO(data)).iter_messages():
        found.setdefault(channel.topic, []).append(message.log_time)
    return {topic: sorted(times) for topic, times in found.items()}


def test_a_complete_file_comes_back_whole() -> None:
    stream = io.BytesIO()
    write_recording(stream, 1.0)
    out = io.BytesIO()
    report = recover_stream(io.BytesIO(stream.getvalue()), out)
    assert not report.lost_anything
    assert report.messages_kept == count_messages(io.BytesIO(stream.getvalue()))
    assert sorted(_log_times(out.getvalue())) == sorted(_log_times(stream.getvalue()))
    assert report.metadata_kept == 1


def test_a_killed_recording_keeps_everything_flushed() -> None:
    data, _clock, written = _unfinished(3.0)
    out = io.BytesIO()
    report = recover_stream(io.BytesIO(data), out)
    assert report.lost_anything and "without its summary" in report.damage
    kept = _log_times(out.getvalue())
    assert len(kept) == report.messages_kept == count_messages(io.BytesIO(out.getvalue()))
    # chunks close every 0.5 s of the (fake) clock: only the chunk in progress is gone
    assert max(kept) >= 1_800_000_000_000_000_000 + 2_400_000_000
    assert 0 < written - len(kept) < 0.6 * 270  # < 0.6 s of ~270 messages/s


@settings(max_examples=40, deadline=None)
@given(cut=st.floats(0.02, 1.0))
def test_any_truncation_keeps_a_prefix_of_whole_chunks(cut: float) -> None:
    data, complete = _unfinished_and_complete(2.0)
    truncated = data[: max(8, int(len(data) * cut))]
    out = io.BytesIO()
    report = recover_stream(io.BytesIO(truncated), out)
    assert report.lost_anything
    full = _log_times_by_topic(complete)
    kept = _log_times_by_topic(out.getvalue())
    # per channel a prefix: nothing invented, nothing out of order (the images have chunks of
    # their own, written after the other channels' chunk of the same interval: collector.mcap_sink)
    for topic, times in kept.items():
        assert times == full[topic][: len(times)], topic


def test_a_damaged_chunk_in_the_middle_is_dropped_and_the_rest_kept() -> None:
    stream = io.BytesIO()
    write_recording(stream, 3.0)
    data = bytearray(stream.getvalue())
    summary = make_reader(io.BytesIO(bytes(data))).get_summary()
    assert summary is not None
    chunk = summary.chunk_indexes[2]
    middle = chunk.chunk_start_offset + chunk.chunk_length // 2
    data[middle] ^= 0xFF
    out = io.BytesIO()
    report = recover_stream(io.BytesIO(bytes(data)), out)
    assert report.chunks_lost == 1 and report.lost_anything
    assert report.chunks_kept == len(summary.chunk_indexes) - 1
    assert report.lost_log_time_ns == (chunk.message_start_time, chunk.message_end_time)


def test_not_an_mcap_file_is_a_one_line_error(tmp_path: Path) -> None:
    bad = tmp_path / "x.mcap"
    bad.write_bytes(b"hello world")
    with pytest.raises(RecordingError, match="bad magic"):
        recover_file(bad, tmp_path / "y.mcap")
    assert not (tmp_path / "y.mcap").exists()


def test_readable_prefix_stops_at_a_cut_record() -> None:
    data, _clock, _n = _unfinished(1.0)
    end, complete, why = readable_prefix(io.BytesIO(data[:-3]), len(data) - 3)
    assert not complete and end < len(data) - 3 and "cut off" in why


def test_cli_recover_exits_3_when_something_was_lost(tmp_path: Path) -> None:
    data, _clock, _n = _unfinished(2.0)
    part = tmp_path / "acq.mcap.part"
    part.write_bytes(data)
    out = tmp_path / "acq.mcap"
    result = runner.invoke(app, ["recover", str(part), "-o", str(out)])
    assert result.exit_code == 3, result.output
    assert "lost:" in result.output and out.exists()
    assert count_messages(out.open("rb")) > 0
    again = runner.invoke(app, ["recover", str(out), "-o", str(tmp_path / "again.mcap")])
    assert again.exit_code == 0, again.output
    assert "nothing lost" in again.output


def test_cli_recover_refuses_to_overwrite_its_input(tmp_path: Path) -> None:
    stream = io.BytesIO()
    write_recording(stream, 0.5)
    path = tmp_path / "a.mcap"
    path.write_bytes(stream.getvalue())
    result = runner.invoke(app, ["recover", str(path), "-o", str(path)])
    assert result.exit_code == 2
    assert result.output.count("\n") == 1 and "is the input" in result.output
    assert np.frombuffer(path.read_bytes(), np.uint8).size == len(stream.getvalue())


def _kept_by_topic(data: bytes) -> dict[str, list[tuple[int, int]]]:
    found: dict[str, list[tuple[int, int]]] = {}
    for _s, channel, message in make_reader(io.BytesIO(data)).iter_messages():
        found.setdefault(channel.topic, []).append((message.sequence, message.log_time))
    return found


@settings(max_examples=30, deadline=None)
@given(cut=st.floats(0.05, 1.0))
def test_the_loss_report_is_exactly_what_the_complete_file_has_more(cut: float) -> None:
    """Per topic: the messages of the complete recording missing from the salvaged one are the
    ones the report counts as lost, plus every one logged after its last kept message (for the
    images: after the last kept frame; an image of a kept frame is reported)."""
    data, complete = _unfinished_and_complete(2.0)
    out = io.BytesIO()
    report = recover_stream(io.BytesIO(data[: max(8, int(len(data) * cut))]), out)
    kept = _kept_by_topic(out.getvalue())
    full = _kept_by_topic(complete)
    losses = {t.topic: t for t in report.losses}
    assert set(losses) == set(kept)
    for topic, messages in kept.items():
        loss = losses[topic]
        assert loss.kept == len(messages)
        assert loss.last_kept_ns == max(t for _s, t in messages)
        missing = sorted(set(full[topic]) - set(messages))
        if topic == "/camera/image":
            frames = {s for s, _t in kept["/camera/frame"]}
            inside = [(s, t) for s, t in missing if s in frames]
        else:
            inside = [(s, t) for s, t in missing if t <= loss.last_kept_ns]
        assert [s for s, _t in inside] == list(loss.lost_seq), topic
        assert loss.lost == len(inside)
        if inside:
            assert loss.lost_first_ns is not None and loss.lost_last_ns is not None
            assert loss.lost_first_ns <= min(t for _s, t in inside)
            assert loss.lost_last_ns >= max(t for _s, t in inside)


def test_a_cut_image_chunk_reports_the_images_its_frames_say_were_written() -> None:
    """The held-back images go in a chunk after the others' chunk of the same interval: a file
    cut inside that image chunk keeps the frames' records but not their images."""
    _data, complete = _unfinished_and_complete(2.0)
    summary = make_reader(io.BytesIO(complete)).get_summary()
    assert summary is not None
    image_chunks = [
        c
        for c in summary.chunk_indexes
        if set(c.message_index_offsets) == {summary.channels[i].id for i in summary.channels
                                           if summary.channels[i].topic == "/camera/image"}
    ]  # fmt: skip
    chunk = image_chunks[len(image_chunks) // 2]
    out = io.BytesIO()
    report = recover_stream(io.BytesIO(complete[: chunk.chunk_start_offset + 40]), out)
    (images,) = [t for t in report.losses if t.topic == "/camera/image"]
    frames = dict(_kept_by_topic(out.getvalue())["/camera/frame"])
    kept_images = {s for s, _t in _kept_by_topic(out.getvalue())["/camera/image"]}
    assert images.lost > 0 and list(images.lost_seq) == sorted(set(frames) - kept_images)
    assert images.lost_first_ns == frames[images.lost_seq[0]]
    lines = "\n".join(report.summary_lines())
    assert f"/camera/image: kept {len(kept_images)}, lost {images.lost} (seq" in lines


def test_a_damaged_chunk_counts_its_messages_per_topic() -> None:
    stream = io.BytesIO()
    write_recording(stream, 3.0)
    data = bytearray(stream.getvalue())
    summary = make_reader(io.BytesIO(bytes(data))).get_summary()
    assert summary is not None
    chunk = summary.chunk_indexes[2]
    data[chunk.chunk_start_offset + chunk.chunk_length // 2] ^= 0xFF
    in_chunk: dict[str, int] = {}
    reader = make_reader(io.BytesIO(stream.getvalue()))
    for _s, channel, message in reader.iter_messages():
        if chunk.message_start_time <= message.log_time <= chunk.message_end_time:
            in_chunk[channel.topic] = in_chunk.get(channel.topic, 0) + 1
    out = io.BytesIO()
    report = recover_stream(io.BytesIO(bytes(data)), out)
    lost = {t.topic: t.lost for t in report.losses if t.lost}
    full = _kept_by_topic(stream.getvalue())
    kept = _kept_by_topic(out.getvalue())
    assert lost == {t: len(full[t]) - len(kept.get(t, [])) for t in full if t in lost}
    assert set(lost) == {t for t in full if len(full[t]) > len(kept.get(t, []))}
    assert sum(lost.values()) == sum(len(full[t]) for t in full) - report.messages_kept
