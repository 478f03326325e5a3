"""Adapter. What an MCAP file holds (``dronet-collect inspect``), ours or not: every message read
once in file order; only our frame statuses, log levels and supervisor info are decoded."""

from __future__ import annotations

import json
from collections import Counter
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import IO, Any

import numpy as np
from foxglove_schemas_protobuf.Log_pb2 import Log
from google.protobuf.message import DecodeError
from mcap.reader import make_reader

from collector.errors import RecordingError
from collector.mcap_sink import READ_ERRORS, read_problem
from formats.mcap_chunks import damaged_chunks
from schemas.topics import (
    CAMERA_FRAME,
    COLLECTOR_LOG,
    META_SYNC,
    SCHEMA_LOG,
    STM32_PREFIX,
    SYNC_MATCH,
)

GAP_FACTOR = 5  # an interval this many median intervals or more is a gap...
GAP_MIN_NS = 50_000_000  # ...and at least 50 ms
_WARNING = 3  # foxglove.Log.Level.WARNING
# supervisor.info bits (protocols.md §4.3): each time one comes on is an anomaly
SUPERVISOR_ANOMALIES = {0x0080: "drone: crashed", 0x0040: "drone: locked"}


@dataclass(frozen=True, slots=True)
class TopicStats:
    topic: str
    schema: str
    message_encoding: str
    messages: int
    first_log_time_ns: int | None
    last_log_time_ns: int | None
    rate_hz: float  # messages / span, 0 for fewer than 2 messages
    median_interval_ms: float | None
    gaps: int  # intervals >= GAP_FACTOR × median and >= 50 ms
    longest_gap_ms: float | None


@dataclass(frozen=True, slots=True)
class Inspection:
    path: str
    size_bytes: int
    profile: str
    library: str
    duration_s: float
    messages: int
    chunks: int | None  # from the summary; None when the file has none
    has_summary: bool
    topics: list[TopicStats]
    metadata: dict[str, dict[str, str]]
    anomalies: dict[str, int] = field(default_factory=dict)  # frame statuses, log warnings
    # the same kinds, once a link's data had ended for good: the frame in flight when the camera
    # stream ended, the link-loss lines after its last message (the end, not a stream anomaly)
    stream_end: dict[str, int] = field(default_factory=dict)
    sync: str = "none"  # how /sync/match was made: gpio_tick | host_clock | none

    def to_json(self) -> str:
        return json.dumps(asdict(self), indent=1)


def _topic_stats(topic: str, schema: str, encoding: str, times: list[int]) -> TopicStats:
    if not times:
        return TopicStats(topic, schema, encoding, 0, None, None, 0.0, None, 0, None)
    t = np.sort(np.asarray(times, dtype=np.int64))
    span_ns = int(t[-1] - t[0])
    rate = (len(t) - 1) / (span_ns / 1e9) if span_ns > 0 else 0.0
    if len(t) < 3:
        return TopicStats(
            topic, schema, encoding, len(t), int(t[0]), int(t[-1]), rate, None, 0, None
        )
    dt = np.diff(t)
    median = float(np.median(dt))
    big = dt[dt >= max(GAP_FACTOR * median, GAP_MIN_NS)]
    longest = float(big.max()) / 1e6 if len(big) else None
    return TopicStats(
        topic,
        schema,
        encoding,
        len(t),
        int(t[0]),
        int(t[-1]),
        rate,
        median / 1e6,
        len(big),
        longest,
    )


def inspect_stream(stream: IO[bytes], path: str) -> Inspection:
    size = stream.seek(0, 2)
    stream.seek(0)
    try:
        reader = make_reader(stream)
        header = reader.get_header()
        summary = reader.get_summary()
        damaged = damaged_chunks(stream, list(summary.chunk_indexes)) if summary else []
        times: dict[int, list[int]] = {}
        channels: dict[int, tuple[str, str, str]] = {}
        anomalies: Counter[str] = Counter()
        supervisor_info = [0]  # the last supervisor.info seen
        found: list[tuple[str, str, int]] = []  # (kind, link, log time)
        ends = _LinkEnds()
        for schema, channel, message in reader.iter_messages(log_time_order=False):
            if channel.id not in channels:
                name = schema.name if schema is not None else ""
                channels[channel.id] = (channel.topic, name, channel.message_encoding)
            times.setdefault(channel.id, []).append(message.log_time)
            anomaly = _anomaly(channel.topic, channel.message_encoding, schema, message.data)
            if anomaly is not None:
                found.append((*anomaly, message.log_time))
            ends.see(channel.topic, anomaly, message.log_time)
            if channel.topic.startswith(STM32_PREFIX) and b'"supervisor"' in message.data:
                _supervisor_anomaly(message.data, supervisor_info, anomalies)
        if damaged:  # their messages are read and counted below, but may be wrong
            anomalies[DAMAGED_CHUNK] = len(damaged)
        stream_end: Counter[str] = Counter()
        for kind, link, log_time in found:
            (stream_end if ends.after(link, log_time) else anomalies)[kind] += 1
        metadata = {m.name: dict(m.metadata) for m in reader.iter_metadata()}
    except READ_ERRORS as err:
        reason, salvageable = read_problem(stream, err)
        hint = (
            f"; if it is a crashed recording, salvage it with `dronet-collect recover {path} -o "
            "OUT.mcap`"
            if salvageable
            else ""
        )
        raise RecordingError(f"cannot read {path!r} as MCAP: {reason}{hint}") from err
    if summary is not None:  # channels with no messages still show
        for channel in summary.channels.values():
            if channel.id not in channels:
                schema = summary.schemas.get(channel.schema_id)
                name = schema.name if schema is not None else ""
                channels[channel.id] = (channel.topic, name, channel.message_encoding)
    topics = [
        _topic_stats(topic, schema_name, encoding, times.get(cid, []))
        for cid, (topic, schema_name, encoding) in sorted(channels.items(), key=lambda c: c[1][0])
    ]
    firsts = [s.first_log_time_ns for s in topics if s.first_log_time_ns is not None]
    lasts = [s.last_log_time_ns for s in topics if s.last_log_time_ns is not None]
    duration = (max(lasts) - min(firsts)) / 1e9 if firsts else 0.0
    return Inspection(
        path=path,
        size_bytes=size,
        profile=header.profile,
        library=header.library,
        duration_s=duration,
        messages=sum(s.messages for s in topics),
        chunks=summary.statistics.chunk_count if summary and summary.statistics else None,
        has_summary=summary is not None,
        topics=topics,
        metadata=metadata,
        anomalies=dict(sorted(anomalies.items())),
        stream_end=dict(sorted(stream_end.items())),
        sync=sync_method(metadata),
    )


def sync_method(metadata: dict[str, dict[str, str]]) -> str:
    """``gpio_tick`` or ``host_clock`` (recordings made before say no method: the GPIO tick),
    ``none`` without a ``sync`` record."""
    record = metadata.get(META_SYNC)
    if record is None:
        return "none"
    return record.get("method", "gpio_tick")


class _LinkEnds:
    """The log time of each link's last data message (the camera's: its last frame that is not
    ``truncated``; the radio's: its last ``/stm32/`` message)."""

    def __init__(self) -> None:
        self.last: dict[str, int] = {}

    def see(self, topic: str, kind: tuple[str, str] | None, log_time: int) -> None:
        link = "radio" if topic.startswith(STM32_PREFIX) else ""
        if topic == CAMERA_FRAME and kind != (_TRUNCATED, "camera"):
            link = "camera"
        if link:
            self.last[link] = max(self.last.get(link, log_time), log_time)

    def after(self, link: str, log_time: int) -> bool:
        return bool(link) and log_time > self.last.get(link, -1)


_TRUNCATED = "camera frame: truncated"
DAMAGED_CHUNK = "mcap: chunk fails its CRC or does not decompress"
_LINK_LINES = {  # /collector/log warnings about a link, by how they begin
    "disconnect: camera": "camera",
    "reconnect: camera": "camera",
    "disconnect: radio": "radio",
    "reconnect: radio": "radio",
}


def _anomaly(topic: str, encoding: str, schema: Any, data: bytes) -> tuple[str, str] | None:
    """(kind, the link it concerns or "") of an anomalous message, None for the others."""
    if topic == CAMERA_FRAME and encoding == "json":
        try:
            status = json.loads(data).get("status", "ok")
        except (ValueError, AttributeError):
            return "camera frame: unparsable", ""
        if status == "truncated":
            return _TRUNCATED, "camera"
        return None if status == "ok" else (f"camera frame: {status}", "")
    if encoding == "json" and (topic.startswith(STM32_PREFIX) or topic == SYNC_MATCH):
        try:
            doc = json.loads(data)
        except ValueError:
            doc = None
        if not isinstance(doc, dict):
            return f"{topic}: undecodable JSON message", ""
        return None
    if topic == COLLECTOR_LOG and schema is not None and schema.name == SCHEMA_LOG:
        try:
            log = Log.FromString(data)
        except DecodeError:
            return "collector log: unparsable", ""
        if log.level < _WARNING:
            return None
        kind = log.message.split(":", 1)[0]
        link = next((v for k, v in _LINK_LINES.items() if log.message.startswith(k)), "")
        if log.message.startswith("anomaly: frame ") and " truncated " in log.message:
            link = "camera"  # the recorder's line for a truncated frame, at its log time
        return f"collector log: {kind}", link
    return None


def _supervisor_anomaly(data: bytes, last: list[int], anomalies: Counter[str]) -> None:
    try:
        info = int(json.loads(data)["supervisor"]["info"])
    except (ValueError, KeyError, TypeError):
        anomalies["stm32 log: unparsable supervisor.info"] += 1
        return
    for bit, kind in SUPERVISOR_ANOMALIES.items():
        if info & bit and not last[0] & bit:
            anomalies[kind] += 1
    last[0] = info


def inspect_file(path: Path) -> Inspection:
    try:
        with path.open("rb") as stream:
            return inspect_stream(stream, str(path))
    except OSError as err:
        raise RecordingError(f"cannot open {str(path)!r}: {err}") from err


def format_inspection(result: Inspection) -> list[str]:
    """Human-readable lines."""
    lines = [
        f"{result.path}: {result.size_bytes / 1e6:.2f} MB, {result.duration_s:.2f} s, "
        f"{result.messages} messages"
        + (f" in {result.chunks} chunks" if result.chunks is not None else "")
        + ("" if result.has_summary else " (no summary: unfinished or damaged file)"),
        f"library: {result.library or '-'}  profile: {result.profile or '-'}",
        "topics:",
    ]
    for s in result.topics:
        gaps = f", {s.gaps} gaps (longest {s.longest_gap_ms:.0f} ms)" if s.gaps else ""
        lines.append(
            f"  {s.topic}  [{s.schema or '-'}, {s.message_encoding}]  {s.messages} msgs, "
            f"{s.rate_hz:.1f} Hz{gaps}"
        )
    lines.append("anomalies:" + ("" if result.anomalies else " none"))
    lines += [f"  {kind}: {n}" for kind, n in result.anomalies.items()]
    if result.stream_end:
        lines.append("after a link's last data (the end of its stream, not anomalies):")
        lines += [f"  {kind}: {n}" for kind, n in result.stream_end.items()]
    sync = result.metadata.get(META_SYNC, {})
    bound = sync.get("uncertainty_p99_ms")
    lines.append(f"sync: {result.sync}" + (f" (uncertainty p99 {bound} ms)" if bound else ""))
    lines.append("metadata:" + ("" if result.metadata else " none"))
    for name, record in result.metadata.items():
        lines.append(f"  {name}:")
        lines += [f"    {key} = {value}" for key, value in record.items()]
    return lines
