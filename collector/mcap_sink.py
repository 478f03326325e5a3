"""Adapter. Crash-safe MCAP writing: a ``.mcap.part`` file, zstd chunks closed when full or
``flush_interval_ns`` old (images in chunks of their own), summary, fsync and rename at the end."""

from __future__ import annotations

import os
import struct
from collections.abc import Callable, Collection, Mapping
from pathlib import Path
from typing import IO, Any

import zstandard
from mcap.exceptions import McapError
from mcap.well_known import MessageEncoding, SchemaEncoding
from mcap.writer import CompressionType, IndexType, Writer
from mcap_protobuf.schema import build_file_descriptor_set

from collector import __version__
from collector.errors import RecordingError
from formats.atomic import write_atomically as write_atomically  # recover writes through it
from schemas import topics as topic_names

PART_SUFFIX = ".part"
DEFAULT_CHUNK_BYTES = 512 * 1024
DEFAULT_FLUSH_INTERVAL_NS = 500_000_000
OWN_CHUNK_TOPICS = (topic_names.CAMERA_IMAGE,)  # written in chunks of their own (see above)
LIBRARY = f"dronet-collect/{__version__}"
# What the mcap readers raise on a damaged file (CRCValidationError is a ValueError).
READ_ERRORS = (McapError, struct.error, ValueError, zstandard.ZstdError, EOFError, IndexError)
_MAGIC = b"\x89MCAP0\r\n"


def read_problem(stream: IO[bytes], err: BaseException) -> tuple[str, bool]:
    """(what a reader error means, never empty; whether ``recover`` can help: the file starts
    as an MCAP file)."""
    try:
        size = stream.seek(0, os.SEEK_END)
        stream.seek(0)
        head = stream.read(len(_MAGIC))
    except OSError:
        return str(err) or type(err).__name__, False
    if size == 0:
        return "the file is empty", False
    if head != _MAGIC:
        return "it does not start with the MCAP magic: not an MCAP file", False
    if isinstance(err, OSError | EOFError) or not str(err):
        return f"the file ends early, after {size} bytes", True
    return str(err), True


# One message as McapSink holds it back: (channel_id, log_time_ns, data, publish_time_ns, sequence)
_Message = tuple[int, int, bytes, int, int]


class McapSink:
    """Channels and messages on top of :class:`mcap.writer.Writer`, with time-bounded chunks.

    ``clock_ns`` is a monotonic clock (``time.monotonic_ns``), injected so tests can drive it.
    """

    def __init__(
        self,
        stream: IO[bytes],
        *,
        clock_ns: Callable[[], int],
        chunk_size_bytes: int = DEFAULT_CHUNK_BYTES,
        flush_interval_ns: int = DEFAULT_FLUSH_INTERVAL_NS,
        profile: str = "",
        own_chunk_topics: Collection[str] = OWN_CHUNK_TOPICS,
    ) -> None:
        self._stream = stream
        self._chunk_size_bytes = chunk_size_bytes
        self._own_chunk_topics = frozenset(own_chunk_topics)
        self._own_chunk_ids: set[int] = set()
        self._held: list[_Message] = []  # held-back messages of the own-chunk topics
        self._held_bytes = 0
        self._clock_ns = clock_ns
        self._flush_interval_ns = flush_interval_ns
        self._writer = Writer(
            stream,
            chunk_size=chunk_size_bytes,
            compression=CompressionType.ZSTD,
            index_types=IndexType.ALL,
            enable_crcs=True,
            enable_data_crcs=True,
        )
        self._writer.start(profile=profile, library=LIBRARY)
        self._channels: dict[str, int] = {}
        self._sequence: dict[int, int] = {}
        self._unflushed = 0
        self._last_flush_ns = clock_ns()
        self.message_count = 0

    # ------------------------------------------------------------------------------ channels
    def add_protobuf_channel(self, topic: str, message_class: Any) -> int:
        """A channel of a protobuf type, its schema the type's FileDescriptorSet."""
        schema_id = self._writer.register_schema(
            name=message_class.DESCRIPTOR.full_name,
            encoding=SchemaEncoding.Protobuf,
            data=build_file_descriptor_set(message_class).SerializeToString(),
        )
        return self._add_channel(topic, MessageEncoding.Protobuf, schema_id)

    def add_json_channel(self, topic: str, schema_name: str, json_schema: bytes) -> int:
        schema_id = self._writer.register_schema(
            name=schema_name, encoding=SchemaEncoding.JSONSchema, data=json_schema
        )
        return self._add_channel(topic, MessageEncoding.JSON, schema_id)

    def _add_channel(self, topic: str, encoding: str, schema_id: int) -> int:
        if topic in self._channels:
            raise ValueError(f"channel {topic!r} registered twice")
        channel_id = self._writer.register_channel(
            topic=topic, message_encoding=encoding, schema_id=schema_id
        )
        self._channels[topic] = channel_id
        self._sequence[channel_id] = 0
        if topic in self._own_chunk_topics:
            self._own_chunk_ids.add(channel_id)
        return channel_id

    def channel_id(self, topic: str) -> int:
        return self._channels[topic]

    @property
    def topics(self) -> tuple[str, ...]:
        return tuple(self._channels)

    # ------------------------------------------------------------------------------ records
    def write(
        self,
        topic: str,
        data: bytes,
        *,
        log_time_ns: int,
        publish_time_ns: int,
        sequence: int | None = None,
    ) -> None:
        """Add one message; ``sequence`` defaults to a per-channel counter (the camera topics
        pass the frame seq, see schemas.topics)."""
        channel_id = self._channels[topic]
        if sequence is None:
            sequence = self._sequence[channel_id]
            self._sequence[channel_id] = sequence + 1
        self.message_count += 1
        self._unflushed += 1
        message = (channel_id, log_time_ns, data, publish_time_ns, sequence)
        if channel_id in self._own_chunk_ids:
            self._held.append(message)
            self._held_bytes += len(data)
            if self._held_bytes >= self._chunk_size_bytes:
                self.flush()
                return
        else:
            self._add(message)
        self.maybe_flush()

    def _add(self, message: _Message) -> None:
        channel_id, log_time_ns, data, publish_time_ns, sequence = message
        self._writer.add_message(
            channel_id=channel_id,
            log_time=log_time_ns,
            data=data,
            publish_time=publish_time_ns,
            sequence=sequence,
        )

    def add_metadata(self, name: str, record: Mapping[str, str]) -> None:
        self._writer.add_metadata(name, dict(record))
        self._stream.flush()

    def maybe_flush(self) -> None:
        """Close the chunk in progress if it is older than the flush interval."""
        now_ns = self._clock_ns()
        if self._unflushed and now_ns - self._last_flush_ns >= self._flush_interval_ns:
            self.flush()

    def flush(self) -> None:
        """Close the chunk in progress, then write the held-back images as chunk(s) of their
        own, and flush the Python buffer to the OS."""
        self._writer.flush()  # type: ignore[no-untyped-call] # closes the chunk in progress
        if self._held:
            for message in self._held:
                self._add(message)
            self._held.clear()
            self._held_bytes = 0
            self._writer.flush()  # type: ignore[no-untyped-call]
        self._unflushed = 0
        self._last_flush_ns = self._clock_ns()

    def finish(self) -> None:
        self.flush()
        self._writer.finish()  # type: ignore[no-untyped-call]
        self._stream.flush()


class PartFile:
    """``DIR/<name>.mcap.part`` while recording, renamed to ``<name>.mcap`` by :meth:`commit`."""

    def __init__(self, final_path: Path) -> None:
        self.final_path = final_path
        self.part_path = final_path.with_name(final_path.name + PART_SUFFIX)
        if final_path.exists():
            raise RecordingError(
                f"{str(final_path)!r} already exists; choose another --name or --out"
            )
        try:
            final_path.parent.mkdir(parents=True, exist_ok=True)
            self.stream: IO[bytes] = self.part_path.open("xb")
        except FileExistsError as err:
            raise RecordingError(
                f"{str(self.part_path)!r} exists: another recorder writes it, or a crashed one "
                f"left it; salvage it with `dronet-collect recover` or delete it"
            ) from err
        except OSError as err:
            raise RecordingError(f"cannot create {str(self.part_path)!r}: {err}") from err

    def commit(self) -> Path:
        self.stream.flush()
        os.fsync(self.stream.fileno())
        self.stream.close()
        self.part_path.replace(self.final_path)
        _fsync_dir(self.final_path.parent)
        return self.final_path

    def discard(self) -> None:
        self.stream.close()
        self.part_path.unlink(missing_ok=True)


def _fsync_dir(directory: Path) -> None:
    fd = os.open(directory, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)
