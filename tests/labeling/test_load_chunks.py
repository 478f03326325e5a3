"""The fast channel reader against mcap's own reader, on both chunk layouts; damage is an error."""

from __future__ import annotations

import io
from pathlib import Path
from typing import Any

import pytest
from mcap.reader import make_reader

from formats.mcap_chunks import ChunkError, iter_channel_messages
from labeling.errors import DatasetError
from labeling.recordings.jpegs import iter_jpegs
from labeling.recordings.load import load_acquisition, load_state_log
from schemas import topics
from tests.collector.mcap_samples import write_recording
from tests.fixtures.mcap_factory import write_acquisition


class CountingStream(io.BytesIO):
    """Remembers the offsets it was asked to read from."""

    def __init__(self, data: bytes) -> None:
        super().__init__(data)
        self.reads: list[int] = []

    def read(self, size: int | None = -1, /) -> bytes:
        self.reads.append(self.tell())
        return super().read(size)


def _recorder_file() -> bytes:
    stream = io.BytesIO()
    write_recording(stream, seconds=2.0)  # the recorder's own writer: images in own chunks
    return stream.getvalue()


def _factory_file(tmp_path: Path) -> bytes:
    return write_acquisition(tmp_path, n_frames=40, seed=5).path.read_bytes()  # mixed chunks


def _by_mcap(data: bytes, wanted: set[str]) -> list[tuple[str, int, int, bytes]]:
    reader = make_reader(io.BytesIO(data))
    return [
        (c.topic, m.sequence, m.log_time, bytes(m.data))
        for _s, c, m in reader.iter_messages(topics=sorted(wanted), log_time_order=False)
    ]


def _by_ours(data: bytes, wanted: set[str]) -> list[tuple[str, int, int, bytes]]:
    summary = make_reader(io.BytesIO(data)).get_summary()
    assert summary is not None
    ids = {c.id: c.topic for c in summary.channels.values() if c.topic in wanted}
    return [
        (ids[channel], seq, t, payload)
        for channel, seq, t, payload in iter_channel_messages(
            io.BytesIO(data), summary.chunk_indexes, ids
        )
    ]


@pytest.mark.parametrize("layout", ["recorder", "factory"])
@pytest.mark.parametrize(
    "wanted",
    [
        {topics.CAMERA_IMAGE},
        {topics.CAMERA_FRAME, topics.SYNC_MATCH},
        {"/stm32/range", "/stm32/state", "/stm32/attitude"},
    ],
)
def test_same_messages_as_mcap_s_reader(tmp_path: Path, layout: str, wanted: set[str]) -> None:
    data = _recorder_file() if layout == "recorder" else _factory_file(tmp_path)
    expected = _by_mcap(data, wanted)
    if layout == "recorder" and topics.SYNC_MATCH in wanted:
        wanted = wanted - {topics.SYNC_MATCH}  # the sample recording has no matcher
        expected = _by_mcap(data, wanted)
    assert expected  # the case under test has messages
    assert _by_ours(data, wanted) == expected  # same messages, same file order, same bytes


def test_state_reads_skip_the_image_chunks() -> None:
    data = _recorder_file()
    summary = make_reader(io.BytesIO(data)).get_summary()
    assert summary is not None
    image_id = next(c.id for c in summary.channels.values() if c.topic == topics.CAMERA_IMAGE)
    state_id = next(c.id for c in summary.channels.values() if c.topic == "/stm32/state")
    image_offsets = {
        c.chunk_start_offset for c in summary.chunk_indexes if image_id in c.message_index_offsets
    }
    stream = CountingStream(data)
    assert list(iter_channel_messages(stream, summary.chunk_indexes, {state_id}))
    assert stream.reads and image_offsets.isdisjoint(stream.reads)
    stream = CountingStream(data)
    assert list(iter_channel_messages(stream, summary.chunk_indexes, {image_id}))
    assert set(stream.reads) == image_offsets  # and the images only their own chunks


def test_a_damaged_chunk_is_an_error(tmp_path: Path) -> None:
    data = bytearray(_factory_file(tmp_path))
    summary = make_reader(io.BytesIO(bytes(data))).get_summary()
    assert summary is not None
    chunk = summary.chunk_indexes[0]
    data[chunk.chunk_start_offset + chunk.chunk_length - 10] ^= 0xFF  # inside the zstd frame
    ids = {c.id for c in summary.channels.values()}
    with pytest.raises(ChunkError):
        list(iter_channel_messages(io.BytesIO(bytes(data)), summary.chunk_indexes, ids))
    with pytest.raises(ChunkError, match="truncated"):
        list(iter_channel_messages(io.BytesIO(bytes(data[:100])), summary.chunk_indexes, ids))


def test_loader_reports_a_damaged_chunk_in_one_line(tmp_path: Path) -> None:
    path = write_acquisition(tmp_path, n_frames=20).path
    data = bytearray(path.read_bytes())
    summary = make_reader(io.BytesIO(bytes(data))).get_summary()
    assert summary is not None
    for chunk in summary.chunk_indexes:
        data[chunk.chunk_start_offset + chunk.chunk_length - 10] ^= 0xFF
    path.write_bytes(bytes(data))
    calls: list[Any] = [
        lambda: load_acquisition(path, with_states=True),
        lambda: load_state_log(path),
        lambda: list(iter_jpegs(path, {0: 0})),
    ]
    for call in calls:
        with pytest.raises(DatasetError, match=r"damaged.*dronet-collect recover") as info:
            call()
        assert "\n" not in str(info.value)
