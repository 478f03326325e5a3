"""Adapter. A built dataset as a trainer reads it: :class:`TrainingBatch` of (n, side, side) uint8
inputs and labels, viewed from the ``pixels`` column or decoded from JPEGs on N threads."""

from __future__ import annotations

from collections.abc import Iterator
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
from numpy.typing import NDArray

from labeling.build.augment import centre_crop
from labeling.build.split import SPLITS
from labeling.dataset_schema import (
    DATA_DIR,
    PARTITION_KEY,
    PIXELS_COLUMN,
    PIXELS_SIDE_KEY,
    jpeg_column,
)
from labeling.errors import DatasetError

DEFAULT_SIDE_PX = 200  # PULP-Dronet's input
LABEL_COLUMNS = ("yaw_rate", "collision")


@dataclass(frozen=True, slots=True)
class TrainingBatch:
    images: NDArray[np.uint8]  # (n, side, side)
    yaw_rate: NDArray[np.float64]  # [-1, 1], left positive
    collision: NDArray[np.int8]  # 0/1


def dataset_files(dataset: Path, split: str | None = None) -> list[Path]:
    """The Parquet files of a dataset (one split or all), sorted by split then acquisition."""
    if split is not None and split not in SPLITS:
        raise DatasetError(f"no split {split!r}; choose one of {list(SPLITS)!r}")
    splits = [split] if split is not None else list(SPLITS)
    files = [
        path
        for name in splits
        for path in sorted((dataset / DATA_DIR / f"{PARTITION_KEY}={name}").glob("*.parquet"))
    ]
    if not files:
        raise DatasetError(
            f"{str(dataset)!r} holds no {DATA_DIR}/{PARTITION_KEY}=*/*.parquet files; pass a "
            "directory made by `dronet-collect build`"
        )
    return files


def iter_training_batches(
    dataset: Path,
    *,
    split: str | None = None,
    threads: int = 1,
    batch_rows: int = 256,
    use_pixels: bool = True,
) -> Iterator[TrainingBatch]:
    """Network inputs and labels of every row of ``dataset`` (or of one ``split``).

    ``use_pixels=False`` decodes the JPEGs even when the dataset stores pixels.
    """
    pool = ThreadPoolExecutor(threads) if threads > 1 else None
    try:
        for path in dataset_files(dataset, split):
            yield from _file_batches(path, pool, batch_rows, use_pixels)
    finally:
        if pool is not None:
            pool.shutdown()


def _file_batches(
    path: Path, pool: ThreadPoolExecutor | None, batch_rows: int, use_pixels: bool
) -> Iterator[TrainingBatch]:
    try:
        parquet = pq.ParquetFile(path, memory_map=True)
        schema = parquet.schema_arrow
        side = int((schema.metadata or {}).get(PIXELS_SIDE_KEY.encode(), DEFAULT_SIDE_PX))
        pixels = use_pixels and PIXELS_COLUMN in schema.names
        columns = [PIXELS_COLUMN if pixels else "image", *LABEL_COLUMNS]
        for batch in parquet.iter_batches(batch_size=batch_rows, columns=columns):
            images = (
                _pixel_array(batch.column(0), side, path)
                if pixels
                else _decode_all(jpeg_column(batch.column(0)).to_pylist(), side, pool, path)
            )
            yield TrainingBatch(
                images,
                batch.column(1).to_numpy().astype(np.float64, copy=False),
                batch.column(2).to_numpy().astype(np.int8),
            )
    except (OSError, pa.ArrowException) as err:
        raise DatasetError(f"cannot read {str(path)!r}: {err}; rebuild the dataset") from err


def _pixel_array(column: pa.Array, side: int, path: Path) -> NDArray[np.uint8]:
    """The batch's pixels as one (n, side, side) array over the column's data buffer."""
    n = len(column)
    offsets = np.frombuffer(column.buffers()[1], dtype=np.int32)[column.offset :][: n + 1]
    if n and not np.all(np.diff(offsets) == side * side):
        raise DatasetError(f"{str(path)!r}: a pixels value is not {side}x{side} bytes; rebuild")
    data = column.buffers()[2]
    start = int(offsets[0]) if n else 0
    flat = np.frombuffer(data, dtype=np.uint8, count=n * side * side, offset=start)
    return flat.reshape(n, side, side)


def _decode_all(
    jpegs: list[bytes], side: int, pool: ThreadPoolExecutor | None, path: Path
) -> NDArray[np.uint8]:
    def decode(jpeg: bytes) -> NDArray[np.uint8]:
        gray = cv2.imdecode(np.frombuffer(jpeg, np.uint8), cv2.IMREAD_GRAYSCALE)
        if gray is None or min(gray.shape) < side:
            raise DatasetError(f"{str(path)!r} holds an undecodable or too small JPEG; rebuild")
        return centre_crop(np.asarray(gray, dtype=np.uint8), side)

    crops = list(pool.map(decode, jpegs)) if pool is not None else [decode(j) for j in jpegs]
    out = np.empty((len(crops), side, side), dtype=np.uint8)
    for i, crop in enumerate(crops):
        out[i] = crop
    return out
