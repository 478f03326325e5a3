"""Adapter. ``dronet-collect build``: phase 1 per acquisition (frame table, labels), balance and
split, phase 2 per acquisition (JPEGs streamed to Parquet), then manifest and card; atomic."""

from __future__ import annotations

import contextlib
import hashlib
import math
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq
from numpy.typing import NDArray

from formats.hashing import sha256_file
from formats.jpeg import decode_gray, encode_jpeg, jpeg_dimensions
from labeling.build.augment import augment_image, augment_yaw_rate, centre_crop, draw_params
from labeling.build.config import BuildConfig
from labeling.build.labels import label_bins, label_frames
from labeling.build.outcome import LabelledAcquisition, WrittenAcquisition
from labeling.build.plan import STREAM_AUGMENT, stream_rng
from labeling.build.split import SPLITS
from labeling.dataset_schema import (
    DATA_DIR,
    FRAME_SCHEMA,
    IMAGE_BYTES_COLUMN,
    PARTITION_KEY,
    PIXELS_COLUMN,
    STATES_DIR,
    STATES_SUFFIX,
    frame_schema,
)
from labeling.errors import DatasetError
from labeling.recordings.jpegs import iter_jpegs
from labeling.recordings.load import load_acquisition
from schemas.acquisition import Characteristics
from schemas.topics import META_SYNC

MAX_JPEG_SIDE_PX = 4096  # the GAP8 sends 324 x 244; the dataset's width/height are int16

# Rows per Parquet row group (one record batch, written at once): a whole acquisition of the
# paper's size (~220 frames) is one row group per split. Each write costs per column (32 columns,
# zstd), so 64-row groups took twice the time. A batch is also flushed at BATCH_BYTES of images
# (and pixels), which bounds the memory of a worker, whatever the frame count.
BATCH_ROWS = 1024
BATCH_BYTES = 16 << 20
# zstd for every column but the JPEGs (already compressed: zstd would cost a third of the
# Parquet writing for ~9 % of their bytes, and the trainer's reads would pay it again), and no
# dictionary for them (every image is unique; the writer would hash them all to find out)
# (the decoded pixels likewise: stored raw, a trainer maps them without a copy)
_RAW_COLUMNS = frozenset({IMAGE_BYTES_COLUMN, PIXELS_COLUMN})  # Parquet column paths


def _compression(column: str) -> str:
    return "none" if column in _RAW_COLUMNS else "zstd"


def _column_paths(schema: pa.Schema) -> list[str]:
    """The Parquet leaf column paths (``image.bytes``, ``image.path``, then the others)."""
    return [
        f"{field.name}.{child.name}" if pa.types.is_struct(field.type) else field.name
        for field in schema
        for child in (field.type if pa.types.is_struct(field.type) else [field])
    ]


def label_acquisition(path: Path, config: BuildConfig, root: Path) -> LabelledAcquisition:
    """Phase 1: frame table and labels of one recording; its state log is written to
    ``root/states/`` here (it never travels between processes)."""
    acq = load_acquisition(path, with_states=True)
    check_sync_bound(path, acq.metadata.get(META_SYNC, {}), config.sync.max_uncertainty_ms)
    frames, report = label_frames(acq.frames, config.collision, config.yaw, acq.overrides)
    frames.insert(0, "acquisition_id", acq.acquisition_id)
    states = acq.states if acq.states is not None else pd.DataFrame()
    relative = f"{STATES_DIR}/{acq.acquisition_id}{STATES_SUFFIX}"
    try:
        (root / STATES_DIR).mkdir(parents=True, exist_ok=True)
        states.to_feather(root / relative)
        files = {relative: sha256_file(root / relative)}
    except OSError as err:
        raise DatasetError(
            f"cannot write the state log of {acq.acquisition_id!r} into the dataset: {err}; "
            "check the output directory's disk space and permissions"
        ) from err
    return LabelledAcquisition(
        acquisition_id=acq.acquisition_id,
        path=path,
        sha256=sha256_file(path),
        size_bytes=path.stat().st_size,
        characteristics=acq.characteristics,
        emulated=acq.emulated,
        frames=frames,
        report=report,
        files=files,
        sync=acq.metadata.get(META_SYNC, {}).get("method", "gpio_tick")
        if META_SYNC in acq.metadata
        else "none",
    )


def check_sync_bound(path: Path, sync: Mapping[str, str], bound_ms: float | None) -> None:
    """Refuse a recording whose stated sync uncertainty (p99) exceeds ``bound_ms``."""
    if bound_ms is None:
        return
    method = sync.get("method", "gpio_tick")
    try:
        stated = float(sync.get("uncertainty_p99_ms", "nan"))
    except ValueError:
        stated = math.nan
    if not stated <= bound_ms:
        raise DatasetError(
            f"{str(path)!r}: its sync ({method}) states an uncertainty p99 of {stated:g} ms, "
            f"above sync.max_uncertainty_ms = {bound_ms:g}; leave it out, or raise the bound"
        )


def _acquisition_rng(seed: int, acquisition_id: str) -> np.random.Generator:
    word = int.from_bytes(hashlib.sha256(acquisition_id.encode()).digest()[:4], "big")
    return stream_rng(seed, STREAM_AUGMENT, word)


# Columns an output row takes from its frame's row of the planned table, cast to the schema.
_FRAME_FIELDS = (
    "frame_seq",
    "tick",
    "epoch",
    "t_exposure_ns",
    "host_receive_ns",
    "collision",
    "range_mm",
    "range_status",
    "range_valid",
    "yaw_rate_dps",
    "collision_overridden",
    "residual_ns",
    "x_m",
    "y_m",
    "z_m",
    "yaw_deg",
)


def _frame_arrays(planned: pd.DataFrame, schema: pa.Schema) -> dict[str, pa.Array]:
    """The planned rows' per-frame columns as Arrow arrays of the schema's types (NaN and
    pandas NA -> null in the nullable columns, as ``None`` in a row dict would be)."""
    arrays: dict[str, pa.Array] = {}
    for name in _FRAME_FIELDS:
        field = schema.field(name)
        arrays[name] = pa.array(planned[name], type=field.type, from_pandas=field.nullable)
    return arrays


def _characteristics(chars: Characteristics) -> dict[str, Any]:
    return {
        "scenario": str(chars.scenario),
        "path": str(chars.path),
        "obstacles": str(chars.obstacles),
        "behaviour": str(chars.behaviour),
        "light": str(chars.light),
        "height_m": float(chars.height_m),
        "place_id": chars.place_id,
        "date": chars.date,
    }


class _Rows:
    """Output rows of one split, column-wise, waiting for their record batch."""

    def __init__(self, pixels: bool) -> None:
        self.source: list[int] = []  # position of the row's frame in the planned table
        self.copy_index: list[int] = []
        self.image: list[bytes] = []
        self.width: list[int] = []
        self.height: list[int] = []
        self.yaw_rate: list[float] = []
        self.augmentation: list[str | None] = []
        self.source_frame_seq: list[int | None] = []
        self.pixels: list[bytes] | None = [] if pixels else None
        self.n_bytes = 0  # of the images and pixels held

    def __len__(self) -> int:
        return len(self.source)


class _PartWriters:
    """One Parquet file per split for one acquisition, opened on first use, written in batches
    of up to BATCH_ROWS rows / BATCH_BYTES (one row group each), built column-wise from the
    planned table."""

    def __init__(
        self,
        root: Path,
        acquisition_id: str,
        frames: dict[str, pa.Array],
        constants: dict[str, Any],
        schema: pa.Schema = FRAME_SCHEMA,
    ) -> None:
        self.root = root
        self.acquisition_id = acquisition_id
        self.schema = schema
        self.frames = frames
        self.constants = {"acquisition_id": acquisition_id, **constants}
        self.pixels = PIXELS_COLUMN in schema.names
        self.writers: dict[str, pq.ParquetWriter] = {}
        self.paths: dict[str, Path] = {}
        self.buffers: dict[str, _Rows] = {s: _Rows(self.pixels) for s in SPLITS}

    def rows(self, split: str) -> _Rows:
        """The split's pending rows; append to every list, then call :meth:`added`."""
        return self.buffers[split]

    def added(self, split: str) -> None:
        rows = self.buffers[split]
        if len(rows) >= BATCH_ROWS or rows.n_bytes >= BATCH_BYTES:
            self._flush(split)

    def _batch(self, rows: _Rows) -> pa.RecordBatch:
        n = len(rows)
        take = pa.array(rows.source, type=pa.int64())
        own: dict[str, Any] = {
            "copy_index": rows.copy_index,
            "image": rows.image,
            "width": rows.width,
            "height": rows.height,
            "yaw_rate": rows.yaw_rate,
            "augmentation": rows.augmentation,
            "source_frame_seq": rows.source_frame_seq,
            PIXELS_COLUMN: rows.pixels,
        }
        columns: list[pa.Array] = []
        for field in self.schema:
            name = field.name
            if name in self.frames:
                columns.append(self.frames[name].take(take).cast(field.type))
            elif name == "image":  # the Hugging Face Image storage: {bytes, path: null}
                jpegs = pa.array(own[name], type=pa.binary())
                paths = pa.nulls(n, type=pa.string())
                columns.append(pa.StructArray.from_arrays([jpegs, paths], fields=list(field.type)))
            elif name in self.constants:
                columns.append(pa.array([self.constants[name]] * n, type=field.type))
            else:
                columns.append(pa.array(own[name], type=field.type))
        return pa.RecordBatch.from_arrays(columns, schema=self.schema)

    def _flush(self, split: str) -> None:
        rows = self.buffers[split]
        if not len(rows):
            return
        if split not in self.writers:
            directory = self.root / DATA_DIR / f"{PARTITION_KEY}={split}"
            directory.mkdir(parents=True, exist_ok=True)
            self.paths[split] = directory / f"{self.acquisition_id}.parquet"
            self.writers[split] = pq.ParquetWriter(
                self.paths[split],
                self.schema,
                compression={c: _compression(c) for c in _column_paths(self.schema)},
                use_dictionary=[c for c in _column_paths(self.schema) if c not in _RAW_COLUMNS],
            )
        self.writers[split].write_batch(self._batch(rows))
        self.buffers[split] = _Rows(self.pixels)

    def close(self) -> None:
        for split in SPLITS:
            self._flush(split)
        for writer in self.writers.values():
            writer.close()


def _centre_pixels(gray: NDArray[np.uint8] | None, side: int) -> bytes | None:
    """The network input of an original: PULP-Dronet's CenterCrop(side), row-major bytes."""
    if gray is None or min(gray.shape) < side:
        return None
    return np.ascontiguousarray(centre_crop(gray, side)).tobytes()


def write_acquisition(
    labelled: LabelledAcquisition, planned: pd.DataFrame, root: Path, config: BuildConfig
) -> WrittenAcquisition:
    """Phase 2: stream one recording's JPEGs into Parquet rows (+ copies for train frames)."""
    cv2.setNumThreads(1)
    rng = _acquisition_rng(config.seed, labelled.acquisition_id)
    planned = planned.reset_index(drop=True)
    side = config.augment.crop_size_px if config.output.pixels else None
    schema = frame_schema(side)
    seqs = planned["frame_seq"].to_numpy(dtype=np.int64).tolist()
    position = {seq: i for i, seq in enumerate(seqs)}
    receive_ns = planned["host_receive_ns"].to_numpy(dtype=np.int64).tolist()
    log_times = dict(zip(seqs, receive_ns, strict=True))
    split_codes = planned["split_code"].to_numpy(dtype=np.int64).tolist()
    yaw_rates = planned["yaw_rate"].to_numpy(dtype=np.float64).tolist()
    collisions = planned["collision"].to_numpy(dtype=np.int64).tolist()
    parts = _PartWriters(
        root,
        labelled.acquisition_id,
        _frame_arrays(planned, schema),
        _characteristics(labelled.characteristics),
        schema,
    )
    labels: list[tuple[str, float, int, bool]] = []
    seen: set[int] = set()
    aug = config.augment
    copies = aug.copies_per_frame if aug.enabled else 0
    try:
        for seq, jpeg in iter_jpegs(labelled.path, log_times):
            if seq in seen:
                continue
            i = position[seq]
            split = SPLITS[split_codes[i]]
            try:
                size = jpeg_dimensions(jpeg)
            except ValueError:
                continue
            if max(size) > MAX_JPEG_SIDE_PX:
                raise DatasetError(
                    f"frame {seq!r} of {str(labelled.path)!r} declares a {size[0]}x{size[1]} "
                    f"JPEG (more than {MAX_JPEG_SIDE_PX} px a side): the recording is damaged; "
                    "re-record it or remove it from the sessions"
                )
            augmenting = split == "train" and copies > 0
            gray: NDArray[np.uint8] | None = None
            if augmenting or side is not None:
                with contextlib.suppress(ValueError):
                    gray = decode_gray(jpeg)
            pixels: bytes | None = None
            if side is not None:
                pixels = _centre_pixels(gray, side)
                if pixels is None:
                    continue  # undecodable, or smaller than the network input: no row
            seen.add(seq)
            yaw_rate, collision = yaw_rates[i], collisions[i]
            rows = parts.rows(split)
            rows.source.append(i)
            rows.copy_index.append(0)
            rows.image.append(jpeg)
            rows.width.append(size[0])
            rows.height.append(size[1])
            rows.yaw_rate.append(yaw_rate)
            rows.augmentation.append(None)
            rows.source_frame_seq.append(None)
            rows.n_bytes += len(jpeg)
            if rows.pixels is not None and pixels is not None:
                rows.pixels.append(pixels)
                rows.n_bytes += len(pixels)
            parts.added(split)
            labels.append((split, yaw_rate, collision, False))
            if not augmenting or gray is None:
                continue
            for copy in range(1, copies + 1):
                params = draw_params(aug, gray.shape[1], gray.shape[0], rng=rng)
                copy_image = augment_image(gray, params)
                copy_yaw = augment_yaw_rate(yaw_rate, params)
                rows = parts.rows(split)
                rows.source.append(i)
                rows.copy_index.append(copy)
                rows.image.append(encode_jpeg(copy_image, aug.jpeg_quality))
                rows.n_bytes += len(rows.image[-1]) + (copy_image.size if side else 0)
                rows.width.append(params.crop_size_px)
                rows.height.append(params.crop_size_px)
                rows.yaw_rate.append(copy_yaw)
                rows.augmentation.append(params.to_json())
                rows.source_frame_seq.append(seq)
                if rows.pixels is not None:
                    rows.pixels.append(copy_image.tobytes())
                parts.added(split)
                labels.append((split, copy_yaw, collision, True))
    finally:
        parts.close()
    rows_table = pd.DataFrame(labels, columns=["split", "yaw_rate", "collision", "augmented"])
    rows_table = rows_table.astype(
        {"split": str, "yaw_rate": np.float64, "collision": np.int8, "augmented": bool}
    )
    rows_table["label_bin"] = label_bins(
        rows_table["yaw_rate"].to_numpy(dtype=np.float64),
        rows_table["collision"].to_numpy(dtype=np.int8),
    )
    rows_table.insert(0, "acquisition_id", labelled.acquisition_id)
    files = {path.relative_to(root).as_posix(): sha256_file(path) for path in parts.paths.values()}
    return WrittenAcquisition(labelled.acquisition_id, rows_table, len(position) - len(seen), files)
