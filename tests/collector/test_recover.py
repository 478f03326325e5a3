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
