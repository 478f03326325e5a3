"""Adapter. Reads our MCAP acquisitions (DESIGN §4) into per-acquisition frame tables.

A directory of ``<acquisition_id>.mcap`` files (the recorder's output) becomes a list of
:class:`Acquisition`: its characteristics, its metadata records and a frame table (one row per
``/sync/match`` message joined with its ``/camera/frame``). JPEGs are not loaded with the table;
:func:`iter_jpegs` streams them in log order and :class:`JpegReader` fetches one by ``frame_seq``
(one chunk read, through the file's chunk index).

Every way a file can be unusable is a one-line :class:`~labeling.errors.DatasetError` naming the
file and what to do: not an MCAP, truncated (``dronet-collect recover``), not ours (no camera
channels), not synchronised (``dronet-collect resync``), an empty directory.
"""

from __future__ import annotations

import io
import json
import struct
from collections.abc import Iterator, Mapping
from dataclasses import dataclass
from pathlib import Path
from types import TracebackType
from typing import IO, Any

import msgspec
import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.json as pa_json
from foxglove_schemas_protobuf.CompressedImage_pb2 import CompressedImage
from google.protobuf.message import DecodeError
from mcap.exceptions import McapError
from mcap.reader import McapReader, make_reader
from mcap.summary import Summary
from numpy.typing import NDArray

from formats.mcap_chunks import iter_channel_messages
from labeling.errors import DatasetError
from schemas import topics
from schemas.acquisition import Characteristics
from schemas.errors import ConfigError
from schemas.json_time import NS_PER_S, with_ns_times
from schemas.overrides import OVERRIDES_SUFFIX, Overrides, parse_overrides

_JSON = msgspec.json.Decoder()  # what json.loads returns, ~2x faster on the log blocks
MCAP_SUFFIX = ".mcap"
RESYNC_SUFFIX = ".resync.mcap"  # `dronet-collect resync NAME.mcap` writes NAME.resync.mcap
REQUIRED_TOPICS = (topics.CAMERA_IMAGE, topics.CAMERA_FRAME)
# the schema each of the channels build reads must name (DESIGN §4)
EXPECTED_SCHEMAS = {
    topics.CAMERA_IMAGE: topics.SCHEMA_COMPRESSED_IMAGE,
    topics.CAMERA_FRAME: topics.SCHEMA_CAMERA_FRAME,
    topics.SYNC_MATCH: topics.SCHEMA_SYNC_MATCH,
}

# Columns of Acquisition.frames, in order. Nullable integers (pandas Int64) where /sync/match
# allows null (unmatched frames).
FRAME_COLUMNS = (
    "frame_seq",  # int64, 0-based order of arrival
    "tick",  # int64, the image's trailer tick
    "epoch",  # int64
    "frame_status",  # str, /camera/frame decode status ("ok", "truncated", ...)
    "size_bytes",  # int64, JPEG bytes
    "host_receive_ns",  # int64, = log_time of the /camera/image message
    "matched",  # bool
    "t_exposure_ns",  # int64, device clock
    "t_state_ns",  # Int64
    "residual_ns",  # Int64
    "range_mm",  # Int64
    "range_status",  # Int64
    "yaw_rate_cmd_dps",  # float64 (NaN when unmatched), ctrltarget.yaw
    "controller_yaw_rate_dps",  # float64
    "x_m",
    "y_m",
    "z_m",
    "yaw_deg",
)
_NULLABLE_INT = ("t_state_ns", "residual_ns", "range_mm", "range_status")
_FLOATS = ("yaw_rate_cmd_dps", "controller_yaw_rate_dps", "x_m", "y_m", "z_m", "yaw_deg")


@dataclass(frozen=True, slots=True)
class Acquisition:
    """One recording: who/what/where, its metadata records and its frame table (no JPEGs)."""

    acquisition_id: str  # the MCAP file stem
    path: Path
    characteristics: Characteristics
    metadata: Mapping[str, Mapping[str, str]]  # record name -> str map
    frames: pd.DataFrame  # FRAME_COLUMNS, sorted by frame_seq
    overrides: Overrides | None  # the <id>.overrides.json sidecar, when present
    states: pd.DataFrame | None = None  # load_state_log's table, when asked for

    @property
    def emulated(self) -> bool:
        return topics.META_EMULATOR in self.metadata


def acquisition_id_of(recording: Path) -> str:
    """The file stem, without the ``.resync`` that ``dronet-collect resync`` adds."""
    name = recording.name
    if name.endswith(RESYNC_SUFFIX):
        return name[: -len(RESYNC_SUFFIX)]
    return recording.stem


def find_recordings(path: Path) -> list[Path]:
    """The ``*.mcap`` files of a directory (sorted), or ``[path]`` for a single file.

    When both ``NAME.mcap`` and ``NAME.resync.mcap`` are there, the resynchronised one stands
    for acquisition ``NAME`` (build told the user to make it).
    """
    if not path.exists():
        raise DatasetError(
            f"no such file or directory {str(path)!r}; pass a directory of recordings"
        )
    if path.is_file():
        return [path]
    found = sorted(p for p in path.iterdir() if p.suffix == MCAP_SUFFIX and p.is_file())
    resynced = {acquisition_id_of(p) for p in found if p.name.endswith(RESYNC_SUFFIX)}
    found = [p for p in found if p.name.endswith(RESYNC_SUFFIX) or p.stem not in resynced]
    if not found:
        raise DatasetError(
            f"no recordings (*.mcap) in {str(path)!r}; record some with `dronet-collect record`"
            " or `dronet-collect demo`"
        )
    return found


def load_recordings(path: Path) -> list[Acquisition]:
    """Every acquisition of a directory (or one file), frame tables only."""
    return [load_acquisition(p) for p in find_recordings(path)]


def _open_reader(stream: IO[bytes], path: Path) -> tuple[McapReader, Summary]:
    """A seeking reader and the file's summary; our errors for foreign or broken files."""
    try:
        reader = make_reader(stream)
    except (McapError, struct.error, ValueError, EOFError) as err:
        raise DatasetError(
            f"{str(path)!r} is not an MCAP file ({err}); pass recordings made by "
            "`dronet-collect record`"
        ) from err
    try:
        summary = reader.get_summary()
    except (McapError, struct.error, ValueError, EOFError, OSError) as err:
        raise DatasetError(
            f"recording {str(path)!r} is truncated or damaged ({err}); salvage it with "
            f"`dronet-collect recover {path}`"
        ) from err
    if summary is None:
        raise DatasetError(
            f"recording {str(path)!r} has no summary section (not finished cleanly); rebuild its "
            f"index with `dronet-collect recover {path}`"
        )
    return reader, summary


def check_channels(summary: Summary, path: Path) -> None:
    """Our camera channels and ``/sync/match`` must be present."""
    present = {channel.topic for channel in summary.channels.values()}
    missing = [topic for topic in REQUIRED_TOPICS if topic not in present]
    if missing:
        raise DatasetError(
            f"{str(path)!r} is not a dronet-collect recording: it lacks the channels "
            f"{missing!r}; pass recordings made by `dronet-collect record`"
        )
    wrong = {
        c.topic: s.name if (s := summary.schemas.get(c.schema_id)) is not None else None
        for c in summary.channels.values()
        if c.topic in EXPECTED_SCHEMAS
    }
    wrong = {t: name for t, name in wrong.items() if name != EXPECTED_SCHEMAS[t]}
    if wrong:
        raise DatasetError(
            f"{str(path)!r} has channels with unexpected schemas {wrong!r} (expected "
            f"{EXPECTED_SCHEMAS!r}); pass recordings made by `dronet-collect record`"
        )
    if topics.SYNC_MATCH not in present:
        raise DatasetError(
            f"recording {str(path)!r} has no {topics.SYNC_MATCH} channel (frames not matched to "
            f"the drone state); run `dronet-collect resync {path}` first (build then uses the "
            f"{acquisition_id_of(path)}.resync.mcap it writes)"
        )


def _metadata(reader: McapReader, path: Path) -> dict[str, dict[str, str]]:
    try:
        return {record.name: dict(record.metadata) for record in reader.iter_metadata()}
    except (McapError, struct.error, ValueError, EOFError) as err:
        raise DatasetError(f"cannot read the metadata of {str(path)!r}: {err}") from err


def _block_topics(summary: Summary) -> list[str]:
    return [
        c.topic
        for c in summary.channels.values()
        if c.topic.startswith(topics.STM32_PREFIX) and c.topic != topics.STM32_POSE
    ]


def load_acquisition(path: Path, *, with_states: bool = False) -> Acquisition:
    """Read one recording's metadata and frame table (``/camera/frame`` ⋈ ``/sync/match``);
    with ``with_states`` also its log blocks (:func:`load_state_log`) in the same pass.

    Only the chunks holding those channels are read (never the image chunks the recorder
    writes apart, see :mod:`formats.mcap_chunks`)."""
    with path.open("rb") as stream:
        reader, summary = _open_reader(stream, path)
        check_channels(summary, path)
        metadata = _metadata(reader, path)
        wanted = [topics.CAMERA_FRAME, topics.SYNC_MATCH]
        if with_states:
            wanted += _block_topics(summary)
        raw = _read_raw_topics(stream, summary, wanted, path)
    table_topics = [topics.CAMERA_FRAME, topics.SYNC_MATCH]
    docs = _decode_topics({t: raw[t] for t in table_topics if t in raw}, path)
    try:
        camera = {int(doc["seq"]): doc for doc in docs.get(topics.CAMERA_FRAME, [])}
        matches = {int(doc["frame_seq"]): doc for doc in docs.get(topics.SYNC_MATCH, [])}
        frames = _frame_table(camera, matches)
    except (KeyError, TypeError, ValueError) as err:
        raise _damaged(path, err) from err
    states = _states(raw, _block_topics(summary), path) if with_states else None
    try:
        characteristics = Characteristics.from_metadata(metadata.get(topics.META_ACQUISITION, {}))
    except ConfigError as err:
        raise DatasetError(f"recording {str(path)!r}: {err}") from err
    return Acquisition(
        acquisition_id=acquisition_id_of(path),
        path=path,
        characteristics=characteristics,
        metadata=metadata,
        frames=frames,
        overrides=load_overrides(path),
        states=states,
    )


def _damaged(path: Path, err: BaseException) -> DatasetError:
    return DatasetError(
        f"recording {str(path)!r} is damaged ({type(err).__name__}: {err}); salvage it "
        f"with `dronet-collect recover {path}`"
    )


def _channel_ids(summary: Summary, wanted: list[str]) -> dict[int, str]:
    return {c.id: c.topic for c in summary.channels.values() if c.topic in wanted}


def _read_raw_topics(
    stream: IO[bytes], summary: Summary, wanted: list[str], path: Path
) -> dict[str, list[bytes]]:
    """The raw payloads of the ``wanted`` topics' messages, per topic in file order."""
    ids = _channel_ids(summary, wanted)
    raw: dict[int, list[bytes]] = {channel_id: [] for channel_id in ids}
    try:
        for channel_id, _seq, _t, data in iter_channel_messages(stream, summary.chunk_indexes, ids):
            raw[channel_id].append(data)
    except (McapError, struct.error, ValueError, EOFError, OSError) as err:
        raise _damaged(path, err) from err
    return {ids[channel_id]: datas for channel_id, datas in raw.items()}


def _decode_topics(raw: Mapping[str, list[bytes]], path: Path) -> dict[str, list[dict[str, Any]]]:
    """JSON messages decoded, one decode per topic (the messages joined into one JSON array)."""
    decoded: dict[str, list[dict[str, Any]]] = {}
    try:
        for topic, datas in raw.items():
            docs = _decode_json_array(b"[" + b",".join(datas) + b"]")
            if not isinstance(docs, list) or len(docs) != len(datas):
                raise ValueError(f"{topic} holds a message that is not one JSON value")
            for doc in docs:  # host times: {sec, nsec} objects, or the integers of files before
                if isinstance(doc, dict):
                    with_ns_times(doc)
            decoded[topic] = docs
    except ValueError as err:
        raise _damaged(path, err) from err
    return decoded


def _read_json_topics(
    stream: IO[bytes], summary: Summary, wanted: list[str], path: Path
) -> dict[str, list[dict[str, Any]]]:
    """The JSON messages of ``wanted`` topics, decoded, per topic in file order."""
    return _decode_topics(_read_raw_topics(stream, summary, wanted, path), path)


def _decode_json_array(blob: bytes) -> Any:
    try:
        return _JSON.decode(blob)
    except msgspec.DecodeError:  # msgspec refuses NaN/Infinity, which Python's json writes
        return json.loads(blob)


def _frame_table(
    camera: dict[int, dict[str, Any]], matches: dict[int, dict[str, Any]]
) -> pd.DataFrame:
    """One row per frame that has both a /camera/frame and a /sync/match message."""
    seqs = sorted(set(camera) & set(matches))
    cams = [camera[seq] for seq in seqs]
    found = [matches[seq] for seq in seqs]

    def ints(docs: list[dict[str, Any]], key: str) -> NDArray[np.int64]:
        return np.array([int(doc[key]) for doc in docs], dtype=np.int64).reshape(len(docs))

    columns: dict[str, Any] = {
        "frame_seq": np.array(seqs, dtype=np.int64).reshape(len(seqs)),
        "tick": ints(cams, "tick"),
        "epoch": ints(cams, "epoch"),
        "frame_status": pd.Series([str(c["status"]) for c in cams], dtype=object).astype(str),
        "size_bytes": ints(cams, "size_bytes"),
        "host_receive_ns": ints(cams, "host_receive_ns"),
        "matched": np.array([bool(m["matched"]) for m in found], dtype=bool).reshape(len(seqs)),
        "t_exposure_ns": ints(found, "t_exposure_ns"),
    }
    for name in _NULLABLE_INT:
        columns[name] = pd.array([m.get(name) for m in found], dtype="Int64")
    for name in _FLOATS:
        values = [m.get(name) for m in found]
        columns[name] = np.array(
            [np.nan if v is None else float(v) for v in values], dtype=np.float64
        ).reshape(len(values))
    return pd.DataFrame(columns, columns=list(FRAME_COLUMNS))


def overrides_path(recording: Path) -> Path:
    """``<dir>/<id>.overrides.json`` beside ``<dir>/<id>.mcap`` (or ``<id>.resync.mcap``)."""
    return recording.with_name(acquisition_id_of(recording) + OVERRIDES_SUFFIX)


def load_overrides(recording: Path) -> Overrides | None:
    """The label-override sidecar of a recording, or None when there is none."""
    sidecar = overrides_path(recording)
    if not sidecar.is_file():
        return None
    try:
        overrides = parse_overrides(sidecar.read_text(), source=str(sidecar))
    except ConfigError as err:
        raise DatasetError(f"{err}; fix or delete the file") from err
    if overrides.acquisition_id != acquisition_id_of(recording):
        raise DatasetError(
            f"overrides file {str(sidecar)!r} is for acquisition "
            f"{overrides.acquisition_id!r}, not {acquisition_id_of(recording)!r}; fix or delete it"
        )
    return overrides


def _jpeg(data: bytes, path: Path) -> bytes:
    try:
        image = CompressedImage.FromString(data)
    except DecodeError as err:
        raise DatasetError(f"bad {topics.CAMERA_IMAGE} message in {str(path)!r}: {err}") from err
    return bytes(image.data)


def iter_jpegs(path: Path, host_receive_ns: Mapping[int, int]) -> Iterator[tuple[int, bytes]]:
    """Stream ``(frame_seq, jpeg)`` for the frames asked for, one at a time, in file order (the
    recorder writes in arrival order; chunks are not re-sorted by log_time, which is slow).

    ``host_receive_ns`` maps frame_seq -> log_time (the frame table's column). An image is
    paired with its frame by the MCAP message ``sequence``, which the recorder sets to the frame
    seq (log_times can repeat: two frames may arrive in one ``recv``); an image not asked for is
    skipped without decoding its protobuf. Only chunks holding images are read.
    """
    with path.open("rb") as stream:
        _, summary = _open_reader(stream, path)
        ids = _channel_ids(summary, [topics.CAMERA_IMAGE])
        try:
            for _, sequence, _, data in iter_channel_messages(stream, summary.chunk_indexes, ids):
                if sequence in host_receive_ns:
                    yield sequence, _jpeg(data, path)
        except (McapError, struct.error, ValueError, EOFError, OSError) as err:
            raise DatasetError(
                f"recording {str(path)!r} is damaged ({err}); salvage it with "
                f"`dronet-collect recover {path}`"
            ) from err


class JpegReader:
    """Random access to one recording's JPEGs by frame_seq (keeps the file open).

    >>> with JpegReader(acq.path, acq.frames) as jpegs:
    ...     data = jpegs.get(12)
    """

    def __init__(self, path: Path, frames: pd.DataFrame) -> None:
        self.path = path
        self._log_time = dict(
            zip(frames["frame_seq"].tolist(), frames["host_receive_ns"].tolist(), strict=True)
        )
        self._stream = path.open("rb")
        self._reader, _ = _open_reader(self._stream, path)

    def get(self, frame_seq: int) -> bytes:
        """The JPEG of one frame, as received."""
        t = self._log_time.get(frame_seq)
        if t is None:
            raise DatasetError(f"no frame {frame_seq!r} in {str(self.path)!r}")
        try:
            for _, _, message in self._reader.iter_messages(
                topics=[topics.CAMERA_IMAGE], starting_at=t, ending_before=t + 1
            ):
                if message.sequence == frame_seq:  # several frames can share one log_time
                    return _jpeg(message.data, self.path)
        except (McapError, struct.error, ValueError, EOFError) as err:
            raise DatasetError(f"recording {str(self.path)!r} is damaged ({err})") from err
        raise DatasetError(
            f"frame {frame_seq!r} has no {topics.CAMERA_IMAGE} message in {str(self.path)!r}"
        )

    def close(self) -> None:
        self._stream.close()

    def __enter__(self) -> JpegReader:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()


def load_state_log(path: Path) -> pd.DataFrame:
    """The STM32 log blocks as one table: the ``range`` block's rows (the label inputs, 100 Hz)
    with each other block's nearest sample (by host receive time) merged in.

    Columns: ``tick``, ``epoch``, ``host_receive_ns`` and the variables by full name
    (``range.front``, ``ctrltarget.yaw``, ``stateEstimate.x``...). Empty when there is no block.
    """
    with path.open("rb") as stream:
        _, summary = _open_reader(stream, path)
        block_topics = _block_topics(summary)
        raw = _read_raw_topics(stream, summary, block_topics, path)
    return _states(raw, block_topics, path)


def _states(raw: Mapping[str, list[bytes]], block_topics: list[str], path: Path) -> pd.DataFrame:
    """:func:`load_state_log`'s table from the blocks' raw messages: parsed by Arrow's JSON
    reader straight into columns when every block is regular (the recorder's output), else
    (or when Arrow refuses a message) decoded message by message, to the same table."""
    tables: dict[str, dict[str, NDArray[Any]]] = {}
    for topic in block_topics:
        if raw.get(topic):
            table = _block_table_arrow(raw[topic])
            if table is None:
                break
            tables[topic] = table
    else:
        return _merge_blocks({t: pd.DataFrame(columns) for t, columns in tables.items()})
    docs = _decode_topics({t: raw[t] for t in block_topics if t in raw}, path)
    try:
        return _state_table(docs, block_topics)
    except (KeyError, TypeError, ValueError) as err:
        raise _damaged(path, err) from err


_ROW_KEYS = ("tick", "epoch", "host_receive_ns")


def _block_columns(docs: list[dict[str, Any]]) -> dict[str, list[Any]]:
    """One block's messages as columns (every message of a block has the block's variables)."""
    columns: dict[str, list[Any]] = {k: [int(doc[k]) for doc in docs] for k in _ROW_KEYS}
    for group, values in docs[0].items():
        if isinstance(values, dict):
            for name in values:
                columns[f"{group}.{name}"] = [doc[group][name] for doc in docs]
    return columns


def _arrow_type(value: Any) -> pa.DataType | None:
    if isinstance(value, bool):
        return pa.bool_()
    if isinstance(value, int):
        return pa.int64()
    if isinstance(value, float):
        return pa.float64()
    return None


def _block_table_arrow(datas: list[bytes]) -> dict[str, NDArray[Any]] | None:
    """One block's messages as :func:`_block_columns`' columns, parsed by Arrow against the
    schema of the first message (int -> int64, float -> float64, bool): None when a message
    does not fit it (another type, a missing or extra field, NaN, a newline in a message), and
    the caller decodes message by message instead, so the table is the same either way."""
    try:
        first = _JSON.decode(datas[0])
    except msgspec.DecodeError:
        return None
    if not isinstance(first, dict):
        return None
    fields: list[pa.Field] = []
    names: list[str] = []
    for key, value in first.items():
        if key == _TIME_KEY:  # {sec, nsec}: host_receive_ns is computed from it below
            if not isinstance(value, dict) or not all(type(value.get(k)) is int for k in _SEC_NSEC):
                return None
            fields.append(pa.field(key, pa.struct([(k, pa.int64()) for k in _SEC_NSEC])))
        elif isinstance(value, dict):
            children = [(name, _arrow_type(v)) for name, v in value.items()]
            if not children or any(t is None for _, t in children):
                return None
            fields.append(pa.field(key, pa.struct([(n, t) for n, t in children if t])))
            names += [f"{key}.{name}" for name, _ in children]
        else:
            kind = _arrow_type(value)
            if kind is None:
                return None
            fields.append(pa.field(key, kind))
    timed = _TIME_KEY in first
    if timed == (_KEY in first) or not all(
        type(first.get(key)) is int for key in _ROW_KEYS if not (timed and key == _KEY)
    ):
        return None  # the row keys are ints (int() of anything else: the slow path decides)
    blob = b"\n".join(datas)
    if blob.count(b"\n") != len(datas) - 1:
        return None
    try:
        table = pa_json.read_json(
            io.BytesIO(blob),
            read_options=pa_json.ReadOptions(use_threads=False, block_size=len(blob) + 1),
            parse_options=pa_json.ParseOptions(
                explicit_schema=pa.schema(fields), unexpected_field_behavior="error"
            ),
        ).flatten()
    except (pa.ArrowException, ValueError, TypeError, OverflowError):  # the slow path decides
        return None
    if table.num_rows != len(datas) or any(c.null_count for c in table.columns):
        return None
    columns = {
        name: table.column(name).to_numpy() for name in _ROW_KEYS if name != _KEY or not timed
    }
    if timed:
        sec, nsec = (table.column(f"{_TIME_KEY}.{k}").to_numpy() for k in _SEC_NSEC)
        if (nsec < 0).any() or (nsec >= NS_PER_S).any() or (sec < 0).any():
            return None  # what with_ns_times refuses: the slow path names the message
        columns[_KEY] = sec * NS_PER_S + nsec
    return {name: columns[name] for name in _ROW_KEYS} | {
        name: table.column(name).to_numpy() for name in names
    }


def _state_table(docs: Mapping[str, list[dict[str, Any]]], block_topics: list[str]) -> pd.DataFrame:
    blocks = {t: pd.DataFrame(_block_columns(docs[t])) for t in block_topics if docs.get(t)}
    return _merge_blocks(blocks)


def _merge_blocks(blocks: Mapping[str, pd.DataFrame]) -> pd.DataFrame:
    """The base block's rows (``range``) with each other block's nearest sample merged in."""
    if not blocks:
        return pd.DataFrame(columns=list(_ROW_KEYS))
    columns = {t: {c: table[c].to_numpy() for c in table.columns} for t, table in blocks.items()}
    merged = _merge_nearest(_base_and_others(columns))
    if merged is not None:
        return merged
    base_topic = _base_topic(blocks)
    table = blocks[base_topic].sort_values(_KEY, kind="stable")
    for topic in sorted(set(blocks) - {base_topic}):
        other = blocks[topic].sort_values(_KEY, kind="stable")
        other = other.drop(columns=["tick", "epoch"])
        table = pd.merge_asof(table, other, on=_KEY, direction="nearest")
    return table.reset_index(drop=True)


_KEY = "host_receive_ns"
_TIME_KEY = "host_receive_time"  # what the messages hold since times became {sec, nsec}
_SEC_NSEC = ("sec", "nsec")
_Columns = dict[str, NDArray[Any]]


def _base_topic(blocks: Mapping[str, object]) -> str:
    base_topic = topics.log_block_topic("range")
    return base_topic if base_topic in blocks else sorted(blocks)[0]


def _base_and_others(blocks: Mapping[str, _Columns]) -> list[_Columns]:
    """The base block first, then the others by topic: the order of the merged columns."""
    base_topic = _base_topic(blocks)
    return [blocks[base_topic], *(blocks[t] for t in sorted(set(blocks) - {base_topic}))]


def _merge_nearest(blocks: list[_Columns]) -> pd.DataFrame | None:
    """What :func:`_merge_blocks` does with pandas (each table sorted on the receive time, then
    ``pd.merge_asof(base, other, on=host_receive_ns, direction="nearest")`` per other block,
    without their tick and epoch), on numpy columns and built into one table: each base row
    takes the other block's nearest row, the earlier one on a tie (the last of equal keys
    before, the first of equal keys after: merge_asof's choice, property-tested against it).
    None (the caller merges with pandas) when a name repeats (merge_asof adds suffixes), a block
    is empty or a key is not an integer."""
    base, others = blocks[0], blocks[1:]
    if any(_KEY not in b or b[_KEY].dtype.kind != "i" or not len(b[_KEY]) for b in blocks):
        return None
    order = np.argsort(base[_KEY], kind="stable")
    keys = base[_KEY][order]
    columns: dict[str, NDArray[Any]] = {c: values[order] for c, values in base.items()}
    for other in others:
        added = [c for c in other if c not in (_KEY, "tick", "epoch")]
        if set(added) & set(columns):
            return None
        other_order = np.argsort(other[_KEY], kind="stable")
        other_keys = other[_KEY][other_order]
        last = len(other_keys) - 1
        before = np.searchsorted(other_keys, keys, side="right") - 1  # last key <= the row's
        after = np.searchsorted(other_keys, keys, side="left")  # first key >= the row's
        has_before, has_after = before >= 0, after <= last
        gap_before = keys - other_keys[np.maximum(before, 0)]
        gap_after = other_keys[np.minimum(after, last)] - keys
        take_after = ~has_before | (has_after & (gap_after < gap_before))
        rows = other_order[np.where(take_after, after, before)]
        for column in added:
            columns[column] = other[column][rows]
    return pd.DataFrame(columns)
