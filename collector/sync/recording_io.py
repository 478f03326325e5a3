"""Adapter. Recordings in and out of the sync stage: ``read_recording`` (MCAP → tables) and
``write_resynced`` (a copy with ``/sync/match`` and the ``sync`` record new, atomically)."""

from __future__ import annotations

import errno
import json
import math
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import IO, Any

import numpy as np
from foxglove_schemas_protobuf.CompressedImage_pb2 import CompressedImage
from google.protobuf.message import DecodeError
from mcap.reader import make_reader
from mcap.records import Channel, Message, Metadata, Schema
from mcap.stream_reader import StreamReader
from mcap.writer import CompressionType, IndexType, Writer
from numpy.typing import NDArray

from collector.errors import RecordingError, SyncError
from collector.mcap_sink import READ_ERRORS, read_problem
from collector.sync import FrameTable, StateTable, SyncConfig
from collector.sync.image_motion import ImageMotion
from collector.sync.match import SyncMatch
from formats.atomic import write_atomically
from formats.mcap_chunks import damaged_chunks
from schemas import topics
from schemas.json_schemas import SYNC_MATCH_FILE, load_schema
from schemas.json_time import with_ns_times
from schemas.wire import LOG_BLOCKS, LogBlockSpec

F64 = NDArray[np.float64]


@dataclass(frozen=True, slots=True)
class Recording:
    frames: FrameTable
    states: tuple[StateTable, ...]
    metadata: dict[str, dict[str, str]]

    def duration_ns(self) -> int:
        """Device ns from the first to the last message of the frames and log blocks."""
        hosts = [t.host_ns for t in self.states if t.host_ns.size]
        if self.frames.host_ns.size:
            hosts.append(self.frames.host_ns)
        if not hosts:
            return 0
        span = max(int(h.max()) for h in hosts) - min(int(h.min()) for h in hosts)
        return round(span * self.time_scale())

    def time_scale(self) -> float:
        """The emulator's ``--time-scale`` (device ns per host ns); 1 for a real drone."""
        raw = self.metadata.get(topics.META_EMULATOR, {}).get("time_scale", "1")
        try:
            scale = float(raw)
        except ValueError:
            return 1.0
        return scale if scale > 0 else 1.0


def blocks_of(metadata: Mapping[str, Mapping[str, str]]) -> tuple[LogBlockSpec, ...]:
    """The LogConfigs a recording was made with (``collector`` metadata), else the defaults."""
    raw = metadata.get(topics.META_COLLECTOR, {}).get("log_config")
    if not raw:
        return LOG_BLOCKS
    try:
        return tuple(
            LogBlockSpec(b["name"], int(b["period_ms"]), tuple(b["variables"]))
            for b in json.loads(raw)
        )
    except (ValueError, KeyError, TypeError):
        return LOG_BLOCKS


def read_recording(
    path: Path, progress: Callable[[int], None] | None = None, *, image_motion: bool = True
) -> Recording:
    """Frames, log blocks and metadata of one recording (raises RecordingError on a bad file).

    ``image_motion=False`` skips decoding the JPEGs (no latency estimate: what a recorder
    that does not hand its matcher the images computes).
    """
    try:
        with path.open("rb") as stream:
            return _read_checked(stream, progress, image_motion, path)
    except OSError as err:
        raise RecordingError(f"cannot read {str(path)!r}: {err}") from err


def _read_checked(
    stream: IO[bytes], progress: Callable[[int], None] | None, image_motion: bool, path: Path
) -> Recording:
    """:func:`_read` of a file whose chunks all pass their CRC; one line on any damage."""
    try:
        summary = make_reader(stream).get_summary()
        damaged = damaged_chunks(stream, list(summary.chunk_indexes)) if summary else []
        if damaged:
            total = len(summary.chunk_indexes) if summary else 0
            raise RecordingError(
                f"{str(path)!r}: {len(damaged)} of {total} chunks are damaged ({damaged[0]}); "
                f"`dronet-collect recover {path} -o OUT.mcap` keeps the intact ones, then "
                "resync OUT.mcap"
            )
        stream.seek(0)
        return _read(stream, progress, image_motion, path)
    except (*READ_ERRORS, OSError) as err:
        if isinstance(err, OSError) and err.errno != errno.EINVAL:
            raise  # a real I/O error (EINVAL: a seek before the start of a too short file)
        reason, salvageable = read_problem(stream, err)
        hint = f"; if the recording crashed, run `dronet-collect recover {path}` first"
        raise RecordingError(
            f"cannot read {str(path)!r} as MCAP ({reason}){hint if salvageable else ''}"
        ) from err


def _not_json(constant: str) -> Any:
    raise ValueError(f"{constant} is not JSON")


def _strict_json(data: bytes, topic: str, sequence: int, path: Path) -> dict[str, Any]:
    """One JSON message; NaN/Infinity (not JSON: the recorder writes null) or a non-object
    is bad input."""
    try:
        doc = json.loads(data, parse_constant=_not_json)
    except ValueError as err:
        raise RecordingError(
            f"{str(path)!r}: message {sequence} on {topic!r} is not valid JSON ({err}); "
            "pass a recording written by `dronet-collect record`"
        ) from err
    if not isinstance(doc, dict):
        raise RecordingError(
            f"{str(path)!r}: message {sequence} on {topic!r} is not a JSON object; "
            "pass a recording written by `dronet-collect record`"
        )
    try:
        return dict(with_ns_times(doc))  # host times: {sec, nsec}, or the integers of files before
    except ValueError as err:
        raise RecordingError(
            f"{str(path)!r}: message {sequence} on {topic!r}: {err}; "
            "pass a recording written by `dronet-collect record`"
        ) from err


def _check_schema(
    schema: Schema | None, topic: str, expected: Mapping[str, str], path: Path
) -> None:
    name = None if schema is None else schema.name
    if name != expected[topic]:
        raise RecordingError(
            f"{str(path)!r}: channel {topic!r} has schema {name!r}, expected "
            f"{expected[topic]!r}; pass a recording written by `dronet-collect record`"
        )


def _read(
    stream: IO[bytes], progress: Callable[[int], None] | None, image_motion: bool, path: Path
) -> Recording:
    reader = make_reader(stream)
    metadata = {m.name: dict(m.metadata) for m in reader.iter_metadata()}
    blocks = blocks_of(metadata)
    by_topic = {topics.log_block_topic(b.name): b for b in blocks}
    # the schema each channel resync reads must name (DESIGN §4), as build checks its own
    expected = {
        topics.CAMERA_FRAME: topics.SCHEMA_CAMERA_FRAME,
        topics.CAMERA_IMAGE: topics.SCHEMA_COMPRESSED_IMAGE,
        **{topics.log_block_topic(b.name): topics.log_block_schema(b.name) for b in blocks},
    }
    checked: set[int] = set()
    frames: list[dict[str, Any]] = []
    images: dict[int, bytes] = {}
    rows: dict[str, list[dict[str, Any]]] = {b.name: [] for b in blocks}
    wanted = [topics.CAMERA_FRAME, *by_topic] + ([topics.CAMERA_IMAGE] if image_motion else [])
    count = 0
    for schema, channel, message in reader.iter_messages(topics=wanted, log_time_order=True):
        count += 1
        if progress is not None and count % 1000 == 0:
            progress(1000)
        if channel.id not in checked:
            _check_schema(schema, channel.topic, expected, path)
            checked.add(channel.id)
        if channel.topic == topics.CAMERA_FRAME:
            frames.append(_strict_json(message.data, channel.topic, message.sequence, path))
        elif channel.topic == topics.CAMERA_IMAGE:
            try:
                # by sequence (= the frame's seq): frames read in one burst share a log time
                images[message.sequence] = CompressedImage.FromString(message.data).data
            except DecodeError:
                continue
        else:
            doc = _strict_json(message.data, channel.topic, message.sequence, path)
            rows[by_topic[channel.topic].name].append(doc)
    if not frames:
        raise SyncError(f"no {topics.CAMERA_FRAME!r} messages: nothing to match")
    for f in frames:  # a field of the wrong type is not our recording, never a silent drop
        if not isinstance(f.get("status", "ok"), str):
            raise RecordingError(
                f"{str(path)!r}: frame {f.get('seq')!r} on {topics.CAMERA_FRAME!r} has status "
                f"{f.get('status')!r}, not a string; pass a recording written by "
                "`dronet-collect record`"
            )
    frames.sort(key=lambda f: int(f["seq"]))
    motion = ImageMotion()
    shifts, means = [], []
    for f in frames:
        shifts.append(motion.shift_px(images.get(int(f["seq"]), b"")))
        means.append(motion.mean_linear)
    table = FrameTable(
        seq=np.asarray([f["seq"] for f in frames], dtype=np.int64),
        tick=np.asarray([f.get("tick", -1) for f in frames], dtype=np.int64),
        host_ns=np.asarray([f["host_receive_ns"] for f in frames], dtype=np.int64),
        shift_px=np.asarray(shifts, dtype=np.float64),
        ok=np.asarray([f.get("status", "ok") == "ok" for f in frames], dtype=np.bool_),
        first_byte_ns=np.asarray(
            [f.get("host_first_byte_ns", -1) for f in frames], dtype=np.int64
        ).reshape(-1),
        size_bytes=np.asarray([f.get("size_bytes", 0) for f in frames], dtype=np.int64).reshape(-1),
        mean_linear=np.asarray(means, dtype=np.float64),
    )
    states = tuple(_state_table(spec, rows[spec.name]) for spec in blocks)
    return Recording(table, states, metadata)


def _state_table(spec: LogBlockSpec, rows: list[dict[str, Any]]) -> StateTable:
    values: dict[str, F64] = {}
    for full_name in spec.variables:
        group, _, name = full_name.partition(".")
        column = [(r.get(group) or {}).get(name) for r in rows]
        values[full_name] = np.asarray(
            [math.nan if v is None else float(v) for v in column], dtype=np.float64
        )
    return StateTable(
        spec,
        np.asarray([r["tick_raw"] for r in rows], dtype=np.int64).reshape(-1),
        np.asarray([r["host_receive_ns"] for r in rows], dtype=np.int64).reshape(-1),
        values,
    )


def config_for(recording: Recording, base: SyncConfig) -> SyncConfig:
    """``base`` with the recording's time scale (unless ``base`` already sets one)."""
    if base.time_scale != 1.0:
        return base
    from dataclasses import replace

    return replace(base, time_scale=recording.time_scale())


def match_json(match: SyncMatch) -> bytes:
    return json.dumps(match.to_json(), separators=(",", ":"), allow_nan=False).encode()


def written_by(path: Path) -> str | None:
    """The command that wrote ``path`` (its ``output`` metadata record: ``resync``,
    ``recover``), None for a recording or anything else."""
    try:
        with path.open("rb") as stream:
            for record in make_reader(stream).iter_metadata():
                if record.name == topics.META_OUTPUT:
                    return record.metadata.get("command")
    except (OSError, *READ_ERRORS):
        return None
    return None


def write_resynced(
    source: Path,
    out: Path,
    matches: Iterable[SyncMatch],
    sync_metadata: Mapping[str, str],
    *,
    command: str = "resync",
) -> int:
    """Copy ``source`` to ``out`` with a new ``/sync/match`` channel and an ``output`` record
    naming ``command``; returns messages written."""
    bodies = [(m.host_receive_ns, max(m.t_exposure_ns, 0), match_json(m)) for m in matches]
    written = 0

    def write(stream: IO[bytes]) -> None:
        nonlocal written
        with source.open("rb") as src:
            written = _copy(src, stream, bodies, sync_metadata, command)

    try:
        write_atomically(out, write)
    except READ_ERRORS as err:
        raise RecordingError(f"cannot read {str(source)!r} as MCAP: {err}") from err
    except OSError as err:  # unwritable or full output directory
        raise RecordingError(
            f"cannot write {str(out)!r} ({err.strerror or err}); choose an --out in a writable "
            "directory with free space"
        ) from err
    return written


def _copy(
    src: IO[bytes],
    dst: IO[bytes],
    bodies: list[tuple[int, int, bytes]],
    sync_metadata: Mapping[str, str],
    command: str,
) -> int:
    reader = make_reader(src)
    summary = reader.get_summary()
    header = reader.get_header()
    writer = Writer(
        dst,
        compression=CompressionType.ZSTD,
        index_types=IndexType.ALL,
        enable_crcs=True,
        enable_data_crcs=True,
    )
    writer.start(profile=header.profile, library=header.library)
    schema_ids: dict[int, int] = {}
    channel_ids: dict[int, int] = {}
    if summary is not None:
        for known in summary.schemas.values():
            schema_ids[known.id] = writer.register_schema(known.name, known.encoding, known.data)
        for channel in summary.channels.values():
            if channel.topic == topics.SYNC_MATCH:
                continue
            channel_ids[channel.id] = writer.register_channel(
                channel.topic,
                channel.message_encoding,
                schema_ids.get(channel.schema_id, 0),
                dict(channel.metadata),
            )
    match_schema = writer.register_schema(
        topics.SCHEMA_SYNC_MATCH, "jsonschema", load_schema(SYNC_MATCH_FILE)
    )
    match_channel = writer.register_channel(topics.SYNC_MATCH, "json", match_schema)
    pending = sorted(bodies)
    next_match = 0
    for schema, channel, message in reader.iter_messages(log_time_order=True):
        if channel.topic == topics.SYNC_MATCH:
            continue
        while next_match < len(pending) and pending[next_match][0] <= message.log_time:
            log_time, publish_time, data = pending[next_match]
            writer.add_message(match_channel, log_time, data, publish_time, next_match)
            next_match += 1
        if channel.id not in channel_ids:  # a file without a summary: register as we go
            if schema is not None and schema.id not in schema_ids:
                schema_ids[schema.id] = writer.register_schema(
                    schema.name, schema.encoding, schema.data
                )
            channel_ids[channel.id] = writer.register_channel(
                channel.topic,
                channel.message_encoding,
                schema_ids.get(channel.schema_id, 0),
                dict(channel.metadata),
            )
        writer.add_message(
            channel_ids[channel.id],
            message.log_time,
            message.data,
            message.publish_time,
            message.sequence,
        )
    for log_time, publish_time, data in pending[next_match:]:
        writer.add_message(match_channel, log_time, data, publish_time, next_match)
        next_match += 1
    for attachment in reader.iter_attachments():
        writer.add_attachment(
            attachment.create_time, attachment.log_time, attachment.name,
            attachment.media_type, attachment.data,
        )  # fmt: skip
    for record in reader.iter_metadata():
        if record.name not in (topics.META_SYNC, topics.META_OUTPUT):
            writer.add_metadata(record.name, dict(record.metadata))
    writer.add_metadata(topics.META_SYNC, dict(sync_metadata))
    writer.add_metadata(topics.META_OUTPUT, {"command": command})
    writer.finish()  # type: ignore[no-untyped-call]
    return len(pending)


def read_matches(path: Path) -> tuple[list[SyncMatch], dict[str, str]]:
    """The ``/sync/match`` messages (frame order) and ``sync`` metadata record of a file.

    Reads records in file order, so a truncated file yields what it holds up to the damage.
    """
    channels: set[int] = set()
    matches: list[SyncMatch] = []
    sync_metadata: dict[str, str] = {}
    try:
        with path.open("rb") as stream:
            try:
                for record in StreamReader(stream, skip_magic=False).records:
                    if isinstance(record, Channel) and record.topic == topics.SYNC_MATCH:
                        channels.add(record.id)
                    elif isinstance(record, Message) and record.channel_id in channels:
                        try:  # one bad message is counted by inspect, never ends the read
                            matches.append(SyncMatch.from_json(json.loads(record.data)))
                        except (ValueError, KeyError, TypeError, AttributeError):
                            continue
                    elif isinstance(record, Metadata) and record.name == topics.META_SYNC:
                        sync_metadata = dict(record.metadata)
            except READ_ERRORS:
                pass  # damaged tail: keep what was read (inspect reports the damage itself)
    except OSError as err:
        raise RecordingError(f"cannot read {str(path)!r}: {err}") from err
    matches.sort(key=lambda m: m.frame_seq)
    return matches, sync_metadata
