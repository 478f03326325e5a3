"""The MCAP contract (DESIGN §4) as the recorder writes it, read back by the mcap readers."""

from __future__ import annotations

import io
import json
from pathlib import Path

import cv2
import numpy as np
import pytest
from foxglove_schemas_protobuf.CompressedImage_pb2 import CompressedImage
from foxglove_schemas_protobuf.FrameTransform_pb2 import FrameTransform
from foxglove_schemas_protobuf.Log_pb2 import Log
from google.protobuf.descriptor_pb2 import FileDescriptorProto, FileDescriptorSet
from mcap.exceptions import EndOfFile
from mcap.reader import NonSeekingReader, make_reader
from mcap.stream_reader import StreamReader

from collector.errors import RecordingError
from collector.mcap_sink import McapSink, PartFile
from schemas import topics
from schemas.json_time import time_ns
from schemas.wire import LOG_BLOCKS
from tests.collector.mcap_samples import FakeClock, write_recording

EXPECTED_CHANNELS = {
    topics.CAMERA_IMAGE: ("foxglove.CompressedImage", "protobuf", "protobuf"),
    topics.CAMERA_FRAME: ("dronet.CameraFrame", "jsonschema", "json"),
    topics.STM32_POSE: ("foxglove.FrameTransform", "protobuf", "protobuf"),
    topics.SYNC_MATCH: ("dronet.SyncMatch", "jsonschema", "json"),
    topics.COLLECTOR_LOG: ("foxglove.Log", "protobuf", "protobuf"),
    **{f"/stm32/{b.name}": (f"dronet.LogBlock.{b.name}", "jsonschema", "json") for b in LOG_BLOCKS},
}


@pytest.fixture(scope="module")
def recording() -> bytes:
    stream = io.BytesIO()
    write_recording(stream, seconds=2.0)
    return stream.getvalue()


def test_channels_and_schemas_are_those_of_the_contract(recording: bytes) -> None:
    summary = make_reader(io.BytesIO(recording)).get_summary()
    assert summary is not None
    found = {
        c.topic: (
            summary.schemas[c.schema_id].name,
            summary.schemas[c.schema_id].encoding,
            c.message_encoding,
        )
        for c in summary.channels.values()
    }
    assert found == EXPECTED_CHANNELS


@pytest.mark.parametrize("message_class", [CompressedImage, FrameTransform, Log])
def test_protobuf_schemas_are_foxglove_s_own_descriptors(
    recording: bytes, message_class: type
) -> None:
    summary = make_reader(io.BytesIO(recording)).get_summary()
    assert summary is not None
    name = message_class.DESCRIPTOR.full_name  # type: ignore[attr-defined]
    (schema,) = [s for s in summary.schemas.values() if s.name == name]
    files = {f.name: f for f in FileDescriptorSet.FromString(schema.data).file}
    shipped = FileDescriptorProto()
    message_class.DESCRIPTOR.file.CopyToProto(shipped)  # type: ignore[attr-defined]
    assert files[shipped.name] == shipped  # byte-for-byte the package's descriptor
    for dependency in shipped.dependency:  # every import travels with it (Foxglove needs them)
        assert dependency in files


def test_every_message_reads_back_with_crc_validation(recording: bytes) -> None:
    counts: dict[str, int] = {}
    for _schema, channel, _message in NonSeekingReader(
        io.BytesIO(recording), validate_crcs=True
    ).iter_messages():
        counts[channel.topic] = counts.get(channel.topic, 0) + 1
    assert counts[topics.CAMERA_IMAGE] == counts[topics.CAMERA_FRAME] == 20
    assert counts["/stm32/range"] == counts["/stm32/state"] == counts[topics.STM32_POSE] == 200
    assert list(StreamReader(io.BytesIO(recording), validate_crcs=True).records)  # data CRC too


def test_images_are_the_jpegs_and_decode(recording: bytes) -> None:
    reader = make_reader(io.BytesIO(recording))
    for _schema, _channel, message in reader.iter_messages(topics=[topics.CAMERA_IMAGE]):
        image = CompressedImage.FromString(message.data)
        assert (image.format, image.frame_id) == ("jpeg", "camera")
        assert image.timestamp.ToNanoseconds() == message.log_time
        decoded = cv2.imdecode(np.frombuffer(image.data, np.uint8), cv2.IMREAD_UNCHANGED)
        assert decoded is not None and decoded.shape == (32, 48)


def test_json_messages_follow_their_schemas(recording: bytes) -> None:
    reader = make_reader(io.BytesIO(recording))
    summary = reader.get_summary()
    assert summary is not None
    for schema, channel, message in reader.iter_messages():
        if channel.message_encoding != "json" or schema is None:
            continue
        spec = json.loads(schema.data)
        body = json.loads(message.data)
        assert set(spec["required"]) <= set(body), channel.topic
        assert set(body) <= set(spec["properties"]), channel.topic
    frames = [
        json.loads(m.data) for _s, _c, m in reader.iter_messages(topics=[topics.CAMERA_FRAME])
    ]
    assert [f["seq"] for f in frames] == list(range(20))
    assert {f["status"] for f in frames} == {"ok"} and {f["nina_order"] for f in frames} == {"A"}
    range_msgs = [m for _s, _c, m in reader.iter_messages(topics=["/stm32/range"])]
    first = json.loads(range_msgs[3].data)
    assert {
        k: v
        for k, v in first.items()
        if k not in ("tick", "tick_raw", "epoch", "host_receive_time")
    } == {
        "range": {"front": 1003},
        "mRange": {"rangeStatusFront": 0},
        "controller": {"yawRate": 0.5},
        "ctrltarget": {"yaw": -3.0},
        "stateEstimateZ": {"rateYaw": 7},
    }
    assert range_msgs[3].publish_time == first["tick"] * 15_000_000  # device time from ticks
    assert time_ns(first["host_receive_time"]) == range_msgs[3].log_time  # {sec, nsec}, exact


def test_metadata_records(recording: bytes) -> None:
    metadata = {m.name: m.metadata for m in make_reader(io.BytesIO(recording)).iter_metadata()}
    assert metadata["acquisition"] == {"scenario": "indoor", "light": "dark"}


def test_chunks_are_closed_by_age_so_a_crash_loses_little() -> None:
    stream = io.BytesIO()
    write_recording(stream, seconds=3.0, flush_interval_ns=500_000_000)
    summary = make_reader(io.BytesIO(stream.getvalue())).get_summary()
    assert summary is not None
    spans = [(c.message_end_time - c.message_start_time) / 1e9 for c in summary.chunk_indexes]
    assert len(spans) >= 5 and max(spans) <= 0.5 + 0.11  # the interval plus one event step


def test_images_have_chunks_of_their_own(recording: bytes) -> None:
    summary = make_reader(io.BytesIO(recording)).get_summary()
    assert summary is not None
    image_id = next(c.id for c in summary.channels.values() if c.topic == topics.CAMERA_IMAGE)
    kinds = [set(c.message_index_offsets) for c in summary.chunk_indexes]
    image_chunks = [k for k in kinds if image_id in k]
    assert image_chunks and all(k == {image_id} for k in image_chunks)
    assert len(image_chunks) < len(kinds)  # the other channels' chunks hold no image
    reader = make_reader(io.BytesIO(recording))
    frames = [m.sequence for _s, _c, m in reader.iter_messages(topics=[topics.CAMERA_FRAME])]
    images = [m.sequence for _s, _c, m in reader.iter_messages(topics=[topics.CAMERA_IMAGE])]
    assert images == frames == list(range(20))  # merged in log-time order by the reader


def test_held_back_images_are_flushed_by_size_too() -> None:
    stream = io.BytesIO()
    sink = McapSink(stream, clock_ns=FakeClock(), chunk_size_bytes=1000)
    sink.add_protobuf_channel(topics.CAMERA_IMAGE, CompressedImage)
    rng = np.random.default_rng(0)
    for i in range(10):
        sink.write(topics.CAMERA_IMAGE, rng.bytes(400), log_time_ns=i, publish_time_ns=i)
    assert len(stream.getvalue()) > 3 * 1000  # the clock never moved: size closed the chunks
    sink.finish()
    messages = list(make_reader(io.BytesIO(stream.getvalue())).iter_messages())
    assert [m.log_time for _s, _c, m in messages] == list(range(10))


def test_an_unfinished_stream_already_holds_every_flushed_chunk() -> None:
    stream = io.BytesIO()
    clock = FakeClock()
    sink = McapSink(stream, clock_ns=clock, flush_interval_ns=100)
    sink.add_json_channel("/t", "t", b"{}")
    sink.write("/t", b"{}", log_time_ns=1, publish_time_ns=1)
    assert len(stream.getvalue()) < 200  # still in the chunk builder
    clock.now_ns = 100
    sink.maybe_flush()
    assert "Message" in _record_types(stream.getvalue())


def _record_types(data: bytes) -> list[str]:
    """Record types of a file without footer, up to where it ends."""
    seen = []
    try:
        for record in StreamReader(io.BytesIO(data)).records:
            seen.append(type(record).__name__)
    except EndOfFile:
        pass
    return seen


def test_part_file_refuses_to_overwrite(tmp_path: Path) -> None:
    out = tmp_path / "a.mcap"
    out.write_bytes(b"x")
    with pytest.raises(RecordingError, match="already exists"):
        PartFile(out)
