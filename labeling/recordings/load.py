"""Adapter. Our MCAP acquisitions as per-acquisition frame tables (``/sync/match`` joined with
``/camera/frame``; JPEGs by :func:`iter_jpegs` / :class:`JpegReader`); unusable files refused."""

from __future__ import annotations

import json
import struct
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import IO, Any

import msgspec
import numpy as np
import pandas as pd
from mcap.exceptions import McapError
from mcap.reader import McapReader, make_reader
from mcap.summary import Summary
from numpy.typing import NDArray

from formats.mcap_chunks import iter_channel_messages
from labeling.errors import DatasetError
from labeling.recordings.states import (
    JSON_DECODER,
    FieldTypeError,
    block_table_arrow,
    merge_blocks,
    state_table,
)
from schemas import topics
from schemas.acquisition import Characteristics
from schemas.errors import ConfigError
from schemas.json_time import with_ns_times
from schemas.overrides import OVERRIDES_SUFFIX, Overrides, parse_overrides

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
    try:
        found = sorted(p for p in path.iterdir() if p.suffix == MCAP_SUFFIX)
    except OSError as err:
        raise DatasetError(f"cannot list {str(path)!r}: {err.strerror or err}") from err
    for entry in found:  # a recording that cannot be read is never skipped without a word
        if not entry.is_file():
            raise DatasetError(
                f"{str(entry)!r} is not a readable file (a directory, a broken link or a link "
                "loop); move it out of the sessions folder or fix it"
            )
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


def open_reader(stream: IO[bytes], path: Path) -> tuple[McapReader, Summary]:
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
        reader, summary = open_reader(stream, path)
        check_channels(summary, path)
        metadata = _metadata(reader, path)
        wanted = [topics.CAMERA_FRAME, topics.SYNC_MATCH]
        if with_states:
            wanted += _block_topics(summary)
        raw = _read_raw_topics(stream, summary, wanted, path)
    table_topics = [topics.CAMERA_FRAME, topics.SYNC_MATCH]
    docs = decode_topics({t: raw[t] for t in table_topics if t in raw}, path)
    try:
        camera = {int(doc["seq"]): doc for doc in docs.get(topics.CAMERA_FRAME, [])}
        matches = {int(doc["frame_seq"]): doc for doc in docs.get(topics.SYNC_MATCH, [])}
        frames = frame_table(camera, matches)
    except FieldTypeError as err:
        raise DatasetError(
            f"{str(path)!r}: {err}; pass a recording written by `dronet-collect record`"
        ) from err
    except (KeyError, TypeError, ValueError) as err:
        raise _damaged(path, err) from err
    states = states_from_messages(raw, _block_topics(summary), path) if with_states else None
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


def channel_ids(summary: Summary, wanted: list[str]) -> dict[int, str]:
    return {c.id: c.topic for c in summary.channels.values() if c.topic in wanted}


def _read_raw_topics(
    stream: IO[bytes], summary: Summary, wanted: list[str], path: Path
) -> dict[str, list[bytes]]:
    """The raw payloads of the ``wanted`` topics' messages, per topic in file order."""
    ids = channel_ids(summary, wanted)
    raw: dict[int, list[bytes]] = {channel_id: [] for channel_id in ids}
    try:
        for channel_id, _seq, _t, data in iter_channel_messages(stream, summary.chunk_indexes, ids):
            raw[channel_id].append(data)
    except (McapError, struct.error, ValueError, EOFError, OSError) as err:
        raise _damaged(path, err) from err
    return {ids[channel_id]: datas for channel_id, datas in raw.items()}


def decode_topics(raw: Mapping[str, list[bytes]], path: Path) -> dict[str, list[dict[str, Any]]]:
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
    return decode_topics(_read_raw_topics(stream, summary, wanted, path), path)


def _decode_json_array(blob: bytes) -> Any:
    try:
        return JSON_DECODER.decode(blob)
    except msgspec.DecodeError:  # msgspec refuses NaN/Infinity, which Python's json writes
        return json.loads(blob)


def frame_table(
    camera: dict[int, dict[str, Any]], matches: dict[int, dict[str, Any]]
) -> pd.DataFrame:
    """One row per frame that has both a /camera/frame and a /sync/match message."""
    seqs = sorted(set(camera) & set(matches))
    cams = [camera[seq] for seq in seqs]
    found = [matches[seq] for seq in seqs]
    for seq, cam in zip(seqs, cams, strict=True):
        if not isinstance(cam.get("status"), str):
            raise FieldTypeError(f"frame {seq}'s status is {cam.get('status')!r}, not a string")

    def ints(docs: list[dict[str, Any]], key: str) -> NDArray[np.int64]:
        return np.array([int(doc[key]) for doc in docs], dtype=np.int64).reshape(len(docs))

    columns: dict[str, Any] = {
        "frame_seq": np.array(seqs, dtype=np.int64).reshape(len(seqs)),
        "tick": np.array([int(c.get("tick", -1)) for c in cams], dtype=np.int64),  # CPX: none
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
        overrides = parse_overrides(sidecar.read_bytes().decode("utf-8"), source=str(sidecar))
    except UnicodeDecodeError as err:
        raise DatasetError(
            f"bad overrides file {str(sidecar)!r}: not UTF-8 text (byte {err.start}); fix or "
            "delete the file"
        ) from err
    except OSError as err:
        raise DatasetError(f"cannot read {str(sidecar)!r}: {err.strerror or err}") from err
    except ConfigError as err:
        raise DatasetError(f"{err}; fix or delete the file") from err
    if overrides.acquisition_id != acquisition_id_of(recording):
        raise DatasetError(
            f"overrides file {str(sidecar)!r} is for acquisition "
            f"{overrides.acquisition_id!r}, not {acquisition_id_of(recording)!r}; fix or delete it"
        )
    return overrides


def load_state_log(path: Path) -> pd.DataFrame:
    """The STM32 log blocks as one table: the ``range`` block's rows (the label inputs, 100 Hz)
    with each other block's nearest sample (by host receive time) merged in.

    Columns: ``tick``, ``epoch``, ``host_receive_ns`` and the variables by full name
    (``range.front``, ``ctrltarget.yaw``, ``stateEstimate.x``...). Empty when there is no block.
    """
    with path.open("rb") as stream:
        _, summary = open_reader(stream, path)
        block_topics = _block_topics(summary)
        raw = _read_raw_topics(stream, summary, block_topics, path)
    return states_from_messages(raw, block_topics, path)


def states_from_messages(
    raw: Mapping[str, list[bytes]], block_topics: list[str], path: Path
) -> pd.DataFrame:
    """:func:`load_state_log`'s table from the blocks' raw messages: parsed by Arrow's JSON
    reader straight into columns when every block is regular (the recorder's output), else
    (or when Arrow refuses a message) decoded message by message, to the same table."""
    tables: dict[str, dict[str, NDArray[Any]]] = {}
    for topic in block_topics:
        if raw.get(topic):
            table = block_table_arrow(raw[topic])
            if table is None:
                break
            tables[topic] = table
    else:
        return merge_blocks({t: pd.DataFrame(columns) for t, columns in tables.items()})
    docs = decode_topics({t: raw[t] for t in block_topics if t in raw}, path)
    try:
        return state_table(docs, block_topics)
    except FieldTypeError as err:
        raise DatasetError(
            f"{str(path)!r}: {err}; pass a recording written by `dronet-collect record`"
        ) from err
    except (KeyError, TypeError, ValueError) as err:
        raise _damaged(path, err) from err
