"""Adapter. The messages of chosen channels of an indexed MCAP file: only the chunks whose index
lists a wanted channel are read, CRC-checked and walked; a damaged chunk raises ChunkError."""

from __future__ import annotations

import struct
import zlib
from collections.abc import Collection, Iterator, Sequence
from typing import IO, Protocol

import zstandard

_OP_MESSAGE = 0x05
_OP_CHUNK = 0x06
_RECORD_HEAD = struct.Struct("<BQ")  # opcode, record length
_CHUNK_HEAD = struct.Struct("<QQQII")  # start, end, uncompressed size, crc, compression length
_MESSAGE_HEAD = struct.Struct("<HIQQ")  # channel id, sequence, log time, publish time
_U64 = struct.Struct("<Q")
_U16 = struct.Struct("<H")

# one message: (channel_id, sequence, log_time_ns, data)
RawMessage = tuple[int, int, int, bytes]


class ChunkIndexLike(Protocol):
    """What this reader uses of ``mcap.records.ChunkIndex``."""

    @property
    def chunk_start_offset(self) -> int: ...
    @property
    def chunk_length(self) -> int: ...
    @property
    def message_index_offsets(self) -> dict[int, int]: ...


class ChunkError(ValueError):
    """A chunk that cannot be read: truncated, bad CRC, unknown compression."""


def iter_channel_messages(
    stream: IO[bytes], chunk_indexes: Sequence[ChunkIndexLike], channel_ids: Collection[int]
) -> Iterator[RawMessage]:
    """The messages of ``channel_ids`` in file order (chunk by chunk, each in write order).

    Only the chunks whose index lists one of the channels are read. Requires the chunk indexes
    to carry message index offsets (the recorder writes every index).
    """
    wanted = frozenset(channel_ids)
    for index in chunk_indexes:
        if wanted.isdisjoint(index.message_index_offsets):
            continue
        stream.seek(index.chunk_start_offset)
        record = stream.read(index.chunk_length)
        yield from _chunk_messages(chunk_records(record, index.chunk_start_offset), wanted)


def damaged_chunks(stream: IO[bytes], chunk_indexes: Sequence[ChunkIndexLike]) -> list[str]:
    """Why each chunk that does not read, decompress or match its CRC fails (file order)."""
    problems = []
    for index in chunk_indexes:
        stream.seek(index.chunk_start_offset)
        try:
            chunk_records(stream.read(index.chunk_length), index.chunk_start_offset)
        except ChunkError as err:
            problems.append(str(err))
    return problems


def chunk_records(record: bytes, offset: int = 0) -> bytes:
    """The decompressed, CRC-checked records of one Chunk record (opcode included)."""
    if len(record) < _RECORD_HEAD.size + _CHUNK_HEAD.size:
        raise ChunkError(f"chunk at byte {offset} is truncated")
    opcode, length = _RECORD_HEAD.unpack_from(record, 0)
    if opcode != _OP_CHUNK or _RECORD_HEAD.size + length > len(record):
        raise ChunkError(f"no whole chunk record at byte {offset} (opcode {opcode:#04x})")
    pos = _RECORD_HEAD.size
    _start, _end, size, crc, name_length = _CHUNK_HEAD.unpack_from(record, pos)
    pos += _CHUNK_HEAD.size
    compression = record[pos : pos + name_length].decode("utf-8", "replace")
    pos += name_length
    (data_length,) = _U64.unpack_from(record, pos)
    pos += _U64.size
    data = record[pos : pos + data_length]
    if len(data) != data_length:
        raise ChunkError(f"chunk at byte {offset} is truncated")
    if compression == "zstd":
        try:
            records = zstandard.ZstdDecompressor().decompress(data, max_output_size=size)
        except zstandard.ZstdError as err:
            raise ChunkError(f"chunk at byte {offset} does not decompress: {err}") from err
    elif compression == "":
        records = data
    else:
        raise ChunkError(f"chunk at byte {offset} uses compression {compression!r} (only zstd)")
    if len(records) != size or (crc != 0 and zlib.crc32(records) != crc):
        raise ChunkError(f"chunk at byte {offset} fails its CRC / size check")
    return records


def _chunk_messages(records: bytes, wanted: frozenset[int]) -> Iterator[RawMessage]:
    pos, end = 0, len(records)
    unpack_head, unpack_channel, unpack_message = (
        _RECORD_HEAD.unpack_from,
        _U16.unpack_from,
        _MESSAGE_HEAD.unpack_from,
    )
    head, message_head = _RECORD_HEAD.size, _MESSAGE_HEAD.size
    while pos < end:
        if pos + head > end:
            raise ChunkError("a record in a chunk is cut short")
        opcode, length = unpack_head(records, pos)
        body = pos + head
        pos = body + length
        if pos > end:
            raise ChunkError("a record in a chunk runs past the chunk's end")
        if opcode != _OP_MESSAGE or length < message_head:
            continue
        (channel_id,) = unpack_channel(records, body)
        if channel_id in wanted:
            _, sequence, log_time, _publish = unpack_message(records, body)
            yield channel_id, sequence, log_time, records[body + message_head : pos]
