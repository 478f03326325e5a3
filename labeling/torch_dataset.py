"""Adapter. One split as a ``torch.utils.data.Dataset``, item for item PULP-Dronet's
``DronetDatasetV3`` + ``CenterCrop(200)`` + ``ToTensor``: 1×side×side float32 in [0, 1] and the
float32 target ``[yaw_rate, collision]``; rows in file order."""

from __future__ import annotations

import bisect
import os
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import torch
from numpy.typing import NDArray
from torch.utils.data import Dataset

from formats.jpeg import decode_gray
from labeling.build.augment import centre_crop
from labeling.dataset_schema import PIXELS_COLUMN, PIXELS_SIDE_KEY, jpeg_column
from labeling.errors import DatasetError
from labeling.reader import DEFAULT_SIDE_PX, dataset_files

Transform = Callable[[torch.Tensor], torch.Tensor]
KEY_COLUMNS = ("acquisition_id", "frame_seq", "copy_index")


class DronetParquetDataset(Dataset[tuple[torch.Tensor, torch.Tensor]]):
    """``dataset[i]`` = ``(image, target)``: image (1, side, side) float32 in [0, 1] (the
    ``transform``, when given, is applied to it), target ``[yaw_rate, collision]`` float32.

    ``split`` is ``train``, ``valid`` or ``test``. The ``pixels`` column is read when the
    dataset has it (``use_pixels=False`` decodes the JPEGs instead: the same tensors); without
    it each JPEG is decoded and centre-cropped to ``side`` (200, PULP-Dronet's input).
    """

    def __init__(
        self,
        dataset: Path | str,
        split: str = "train",
        transform: Transform | None = None,
        *,
        use_pixels: bool = True,
        side: int = DEFAULT_SIDE_PX,
    ) -> None:
        self.root = Path(dataset)
        self.split = split
        self.transform = transform
        self.files = dataset_files(self.root, split)
        keys: list[tuple[str, int, int]] = []
        targets: list[NDArray[np.float32]] = []
        self._starts: list[int] = []
        self._pixels: list[bool] = []
        self._side = side
        for path in self.files:
            try:
                parquet = pq.ParquetFile(path)
                schema = parquet.schema_arrow
                table = parquet.read(columns=[*KEY_COLUMNS, "yaw_rate", "collision"])
            except (OSError, pa.ArrowException) as err:
                raise DatasetError(
                    f"cannot read {str(path)!r}: {err}; rebuild the dataset"
                ) from err
            stored = int((schema.metadata or {}).get(PIXELS_SIDE_KEY.encode(), 0))
            self._pixels.append(use_pixels and PIXELS_COLUMN in schema.names and stored == side)
            self._starts.append(len(keys))
            keys += zip(*(table.column(c).to_pylist() for c in KEY_COLUMNS), strict=True)
            targets.append(
                np.stack(
                    [
                        table.column("yaw_rate").to_numpy().astype(np.float32),
                        table.column("collision").to_numpy().astype(np.float32),
                    ],
                    axis=1,
                ).reshape(-1, 2)
            )
        self.keys = keys
        self.targets = torch.from_numpy(np.concatenate(targets) if targets else np.empty((0, 2)))
        self._columns: dict[int, pa.Array] = {}  # file index -> its image column, this process
        self._pid = os.getpid()

    def __getstate__(self) -> dict[str, object]:  # a spawned worker reads the files itself
        return {**self.__dict__, "_columns": {}}

    def __len__(self) -> int:
        return len(self.keys)

    def key(self, index: int) -> tuple[str, int, int]:
        """``(acquisition_id, frame_seq, copy_index)`` of row ``index``."""
        return self.keys[index]

    def _column(self, file_index: int) -> pa.Array:
        if os.getpid() != self._pid:  # a forked worker: the parent's arrays are not its own
            self._columns, self._pid = {}, os.getpid()
        column = self._columns.get(file_index)
        if column is None:
            name = PIXELS_COLUMN if self._pixels[file_index] else "image"
            path = self.files[file_index]
            try:
                column = jpeg_column(pq.read_table(path, columns=[name]).column(0))
            except (OSError, pa.ArrowException) as err:
                raise DatasetError(
                    f"cannot read {str(path)!r}: {err}; rebuild the dataset"
                ) from err
            self._columns[file_index] = column
        return column

    def pixels(self, index: int) -> NDArray[np.uint8]:
        """Row ``index``'s network input, (side, side) uint8."""
        if not -len(self) <= index < len(self):
            raise IndexError(index)
        index %= len(self)
        file_index = bisect.bisect_right(self._starts, index) - 1
        value = self._column(file_index)[index - self._starts[file_index]].as_buffer()
        side = self._side
        if self._pixels[file_index]:
            return np.frombuffer(value, dtype=np.uint8).reshape(side, side)
        try:
            gray = decode_gray(value.to_pybytes())
        except ValueError as err:
            raise DatasetError(
                f"{str(self.files[file_index])!r} row {index - self._starts[file_index]}: {err}"
            ) from err
        if min(gray.shape) < side:
            raise DatasetError(
                f"{str(self.files[file_index])!r}: a {gray.shape[1]}x{gray.shape[0]} image is "
                f"smaller than the {side}x{side} input"
            )
        return centre_crop(gray, side)

    def __getitem__(self, index: int) -> tuple[torch.Tensor, torch.Tensor]:
        image = torch.from_numpy(self.pixels(index).copy()).unsqueeze(0).float().div_(255.0)
        if self.transform is not None:
            image = self.transform(image)
        return image, self.targets[index % len(self)]
