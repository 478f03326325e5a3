"""Adapter. ``recover``: a truncated or damaged MCAP salvaged into a complete one (records up to the
last complete one, bad chunks dropped and counted), re-read with CRCs and counted."""

from __future__ import annotations

import io
import struct
from collections import Counter
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import IO, Any

from mcap.reader import make_reader
from mcap.records import (
    Attachment,
    Channel,
    Chunk,
    Footer,
    Header,
    Message,
    MessageIndex,
    Metadata,
    Schema,
)
from mcap.stream_reader import StreamReader, breakup_chunk
from mcap.writer import CompressionType, IndexType, Writer

from collector.errors import RecordingError, SyncError
from collector.losses import LossLedger, TopicLoss
from collector.mcap_sink import READ_ERRORS, write_atomically
from collector.sync import SyncConfig
from collector.sync.cli import resync_file
from formats.outputs import overlap
from schemas.topics import META_OUTPUT, SYNC_MATCH

MAGIC = b"\x89MCAP0\r\n"
_FRAME = struct.Struct("<BQ")


@dataclass(frozen=True, slots=True)
class RecoveryReport:
    """What ``recover`` kept and what it could not."""

    source_bytes: int
    readable_bytes: int  # bytes of complete records from the start (incl. magic)
    complete: bool  # the source had its footer: nothing was lost
    messages_kept: int
    messages_by_topic: dict[str, int] = field(default_factory=dict)
    metadata_kept: int = 0
    attachments_kept: int = 0
    chunks_kept: int = 0
    chunks_lost: int = 0  # complete chunk records that failed to decompress or their CRC
    lost_log_time_ns: tuple[int, int] | None = None  # log-time span of the lost chunks
    last_log_time_ns: int | None = None  # newest message kept
    damage: str = ""  # what stopped the reading, "" when the file was complete
    losses: tuple[TopicLoss, ...] = ()  # per topic, judged on the file's own records
    first_log_time_ns: int | None = None  # oldest message kept (times are printed from it)
    sync: str = ""  # what was done about /sync/match

    @property
    def lost_anything(self) -> bool:
        return not self.complete or self.chunks_lost > 0

    def summary_lines(self) -> list[str]:
        lines = [
            (
                f"kept {self.messages_kept} messages, {self.metadata_kept} metadata, "
                f"{self.attachments_kept} attachments from {self.chunks_kept} chunks"
            ),
        ]
        origin = self.first_log_time_ns or 0
        if self.losses:
            lines.append(f"per topic (times in s from the first message, log time {origin} ns):")
            lines += [f"  {t.line(not self.complete, origin)}" for t in self.losses]
        else:
            lines += [f"  {topic}: {n}" for topic, n in sorted(self.messages_by_topic.items())]
        if self.sync:
            lines.append(self.sync)
        if not self.lost_anything:
            lines.append("nothing lost: the source was a complete MCAP file")
            return lines
        tail = self.source_bytes - self.readable_bytes
        lines.append(f"lost: {self.damage}")
        if tail:
            lines.append(f"  {tail} unreadable bytes at the end (an unfinished chunk)")
        if self.chunks_lost:
            lines.append(f"  {self.chunks_lost} damaged chunks dropped")
        return lines


def readable_prefix(stream: IO[bytes], size: int) -> tuple[int, bool, str]:
    """``(end of the last complete record, saw the footer, why the walk stopped)``."""
    stream.seek(0)
    if stream.read(len(MAGIC)) != MAGIC:
        raise RecordingError("not an MCAP file (bad magic); nothing to recover")
    pos = len(MAGIC)
    while True:
        head = stream.read(_FRAME.size)
        if len(head) < _FRAME.size:
            why = "" if len(head) == 0 else "the file ends inside a record header"
            return pos, False, why or "the file ends without its summary and footer"
        opcode, length = _FRAME.unpack(head)
        if opcode == 0x00 or opcode > 0x0F or pos + _FRAME.size + length > size:
            return pos, False, f"record at byte {pos} is cut off or damaged (opcode {opcode:#x})"
        stream.seek(length, io.SEEK_CUR)
        pos += _FRAME.size + length
        if opcode == 0x02:  # footer
            return pos, True, ""


class _Limited(io.RawIOBase):
    """A read-only view of the first ``limit`` bytes of a stream."""

    def __init__(self, stream: IO[bytes], limit: int) -> None:
        self._stream = stream
        self._left = limit
        stream.seek(0)

    def readable(self) -> bool:
        return True

    def readinto(self, buffer: Any) -> int:
        n = min(len(buffer), self._left)
        data = self._stream.read(n)
        buffer[: len(data)] = data
        self._left -= len(data)
        return len(data)


class _Rewriter:
    """Copies records into a new file, renumbering schemas and channels."""

    def __init__(self, out: IO[bytes], profile: str, library: str) -> None:
        self.writer = Writer(
            out, compression=CompressionType.ZSTD, index_types=IndexType.ALL, enable_crcs=True
        )
        self.writer.start(profile=profile, library=library)
        self.schemas: dict[int, int] = {}
        self.channels: dict[int, tuple[int, str]] = {}
        self.pending_channels: dict[int, Channel] = {}
        self.by_topic: Counter[str] = Counter()
        self.messages = 0
        self.metadata = 0
        self.attachments = 0
        self.last_log_time_ns: int | None = None
        self.first_log_time_ns: int | None = None
        self.ledger = LossLedger()

    def add(self, record: Any) -> None:
        if isinstance(record, Schema) and record.id not in self.schemas:
            self.schemas[record.id] = self.writer.register_schema(
                record.name, record.encoding, record.data
            )
        elif isinstance(record, Channel) and record.id not in self.channels:
            schema_id = self.schemas.get(record.schema_id, 0) if record.schema_id else 0
            new_id = self.writer.register_channel(
                record.topic, record.message_encoding, schema_id, dict(record.metadata)
            )
            self.channels[record.id] = (new_id, record.topic)
        elif isinstance(record, Message) and record.channel_id in self.channels:
            new_id, topic = self.channels[record.channel_id]
            self.writer.add_message(
                new_id, record.log_time, record.data, record.publish_time, record.sequence
            )
            self.messages += 1
            self.by_topic[topic] += 1
            self.ledger.kept(topic, record.sequence, record.log_time, record.data)
            last, first = self.last_log_time_ns, self.first_log_time_ns
            self.last_log_time_ns = record.log_time if last is None else max(last, record.log_time)
            self.first_log_time_ns = (
                record.log_time if first is None else min(first, record.log_time)
            )
        elif isinstance(record, Metadata) and record.name != META_OUTPUT:
            self.writer.add_metadata(record.name, dict(record.metadata))
            self.metadata += 1
        elif isinstance(record, Attachment):
            self.writer.add_attachment(
                record.create_time, record.log_time, record.name, record.media_type, record.data
            )
            self.attachments += 1


def recover_stream(source: IO[bytes], out: IO[bytes]) -> RecoveryReport:
    """Rewrite every readable record of ``source`` (seekable) into ``out``."""
    size = source.seek(0, io.SEEK_END)
    end, complete, why = readable_prefix(source, size)
    reader = StreamReader(_Limited(source, end), emit_chunks=True, record_size_limit=None)
    records = reader.records
    rewriter: _Rewriter | None = None
    kept = lost = 0
    lost_span: tuple[int, int] | None = None
    after_lost_chunk = False  # the message indexes that follow a dropped chunk describe it
    while True:
        try:
            record = next(records)
        except StopIteration:
            break
        except READ_ERRORS as err:
            if complete:  # the framing was whole, yet a record does not parse
                complete, why = False, f"unreadable record: {err}"
            break
        if isinstance(record, Header):
            rewriter = _Rewriter(out, record.profile, record.library)
            continue
        if rewriter is None:
            raise RecordingError("the MCAP file has no header record; nothing to recover")
        if isinstance(record, MessageIndex):
            if after_lost_chunk and record.channel_id in rewriter.channels:
                topic = rewriter.channels[record.channel_id][1]
                rewriter.ledger.lost_index(topic, [t for t, _offset in record.records])
            continue
        if isinstance(record, Chunk):
            try:
                inner = breakup_chunk(record, validate_crc=True)
            except READ_ERRORS:
                lost += 1
                after_lost_chunk = True
                start, stop = record.message_start_time, record.message_end_time
                lost_span = (start, stop) if lost_span is None else (lost_span[0], stop)
                continue
            after_lost_chunk = False
            kept += 1
            for inner_record in inner:
                rewriter.add(inner_record)
        elif isinstance(record, Footer):
            break
        else:
            rewriter.add(record)
    if rewriter is None:
        raise RecordingError("the MCAP file ends before its header record; nothing to recover")
    rewriter.writer.add_metadata(META_OUTPUT, {"command": "recover"})
    rewriter.writer.finish()  # type: ignore[no-untyped-call]
    if lost and not why:
        why = f"{lost} chunks failed their CRC or did not decompress"
    return RecoveryReport(
        source_bytes=size,
        readable_bytes=end,
        complete=complete,
        messages_kept=rewriter.messages,
        messages_by_topic=dict(rewriter.by_topic),
        metadata_kept=rewriter.metadata,
        attachments_kept=rewriter.attachments,
        chunks_kept=kept,
        chunks_lost=lost,
        lost_log_time_ns=lost_span,
        last_log_time_ns=rewriter.last_log_time_ns,
        damage=why,
        losses=tuple(rewriter.ledger.report()),
        first_log_time_ns=rewriter.first_log_time_ns,
    )


def count_messages(stream: IO[bytes]) -> int:
    """Messages of a complete MCAP file, read with CRC validation."""
    stream.seek(0)
    return sum(1 for _ in make_reader(stream, validate_crcs=True).iter_messages())


def recover_file(source: Path, target: Path) -> RecoveryReport:
    """Recover ``source`` into ``target`` (written atomically), verify ``target``, then match
    its frames again (as ``resync``), so its ``/sync/match`` covers every kept frame."""
    if overlap(target, source) is not None:
        raise RecordingError(f"output {str(target)!r} is the input; write to another file")
    reports: list[RecoveryReport] = []

    def write(out: IO[bytes]) -> None:
        with source.open("rb") as stream:
            try:
                reports.append(recover_stream(stream, out))
            except RecordingError as err:  # the line names the file
                raise RecordingError(f"{str(source)!r}: {err}") from err

    try:
        write_atomically(target, write)
    except OSError as err:
        raise RecordingError(f"cannot recover {str(source)!r} into {str(target)!r}: {err}") from err
    (report,) = reports
    _verify(target, report.messages_kept)
    return _resync(target, report)


def _verify(target: Path, expected: int) -> None:
    try:
        with target.open("rb") as stream:
            verified = count_messages(stream)
    except READ_ERRORS as err:
        raise RecordingError(
            f"the recovered file {str(target)!r} does not read back: {err}"
        ) from err
    if verified != expected:
        raise RecordingError(
            f"the recovered file {str(target)!r} holds {verified} messages, expected {expected}"
        )


def _resync(target: Path, report: RecoveryReport) -> RecoveryReport:
    """``target`` with ``/sync/match`` recomputed (the report says so), or as it is and why."""
    try:
        matches, _metadata = resync_file(target, target, SyncConfig(), command="recover")
    except (SyncError, RecordingError) as err:
        return replace(report, sync=f"{SYNC_MATCH}: not recomputed ({err})")
    held = report.messages_by_topic.get(SYNC_MATCH, 0)
    by_topic = {**report.messages_by_topic, SYNC_MATCH: len(matches)}
    kept = report.messages_kept - held + len(matches)
    _verify(target, kept)
    matched = sum(m.matched for m in matches)
    return replace(
        report,
        messages_kept=kept,
        messages_by_topic=by_topic,
        losses=tuple(t for t in report.losses if t.topic != SYNC_MATCH),
        sync=(
            f"{SYNC_MATCH}: recomputed for all {len(matches)} kept frames ({matched} matched), "
            f"as `resync` does; the file held {held}"
        ),
    )
