"""Adapter. The camera images of a recording, in order or by frame sequence number."""

from __future__ import annotations

import struct
from collections.abc import Iterator, Mapping
from pathlib import Path
from types import TracebackType

import pandas as pd
from foxglove_schemas_protobuf.CompressedImage_pb2 import CompressedImage
from google.protobuf.message import DecodeError
from mcap.exceptions import McapError

from formats.mcap_chunks import iter_channel_messages
from labeling.errors import DatasetError
from labeling.recordings.load import channel_ids, open_reader
from schemas import topics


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
        _, summary = open_reader(stream, path)
        ids = channel_ids(summary, [topics.CAMERA_IMAGE])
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
        self._reader, _ = open_reader(self._stream, path)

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
