"""Adapter. ``dronet-collect build``: recordings -> a labelled, balanced, augmented, split dataset.

A map over acquisitions (worker processes) then dataset-wide steps::

    phase 1, per acquisition:  load frame table (labeling.load) -> label + overrides (labels)
    dataset-wide:              balance, split (plan)                      -- small tables only
    phase 2, per acquisition:  stream JPEGs -> Parquet rows (+ augmented copies for train)
    finally:                   manifest.json, data card, histogram; rename into place

JPEGs are streamed one at a time and written in record batches, so memory is bounded by a
batch per worker, never the dataset. The output appears atomically (labeling.atomic).
"""

from __future__ import annotations

import contextlib
import hashlib
import importlib
import multiprocessing
import threading
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import Future, ProcessPoolExecutor, as_completed
from dataclasses import dataclass
from pathlib import Path
from typing import Any, TypeVar

import cv2
import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq
from numpy.typing import NDArray
from rich.console import Console
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

from labeling.atomic import atomic_directory
from labeling.augment import augment_image, augment_yaw_rate, centre_crop, draw_params
from labeling.config import BuildConfig
from labeling.dataset_schema import (
    DATA_DIR,
    FRAME_SCHEMA,
    PARTITION_KEY,
    PIXELS_COLUMN,
    STATES_DIR,
    STATES_SUFFIX,
    frame_schema,
)
from labeling.errors import DatasetError
from labeling.jpeg import decode_gray, encode_jpeg, jpeg_dimensions
from labeling.labels import LabelReport, label_bins, label_frames
from labeling.load import find_recordings, iter_jpegs, load_acquisition
from labeling.plan import STREAM_AUGMENT, PlanReport, plan_dataset, stream_rng
from labeling.split import SPLITS
from schemas.acquisition import Characteristics

MAX_JPEG_SIDE_PX = 4096  # the GAP8 sends 324 x 244; the dataset's width/height are int16

BATCH_ROWS = 64  # rows per Parquet record batch: ~64 x 3 kB JPEGs in memory per worker
# zstd for every column but the JPEGs (already compressed: zstd would cost a third of the
# Parquet writing for ~9 % of their bytes, and the trainer's reads would pay it again), and no
# dictionary for them (every image is unique; the writer would hash them all to find out)
# (the decoded pixels likewise: stored raw, a trainer maps them without a copy)
_RAW_COLUMNS = frozenset({"image", PIXELS_COLUMN})


def _compression(column: str) -> str:
    return "none" if column in _RAW_COLUMNS else "zstd"


_R = TypeVar("_R")


@dataclass(frozen=True, slots=True)
class LabelledAcquisition:
    """Phase 1 result for one recording (no images)."""

    acquisition_id: str
    path: Path
    sha256: str
    size_bytes: int
    characteristics: Characteristics
    emulated: bool
    frames: pd.DataFrame  # labeling.load.FRAME_COLUMNS + labels
    report: LabelReport


@dataclass(frozen=True, slots=True)
class WrittenAcquisition:
    """Phase 2 result: the labels of every row written (for counts, histogram, baselines)."""

    acquisition_id: str
    rows: pd.DataFrame  # split, yaw_rate, collision, label_bin, augmented
    n_missing_image: int  # kept frames whose /camera/image was absent or undecodable


@dataclass(frozen=True, slots=True)
class BuildOutcome:
    out: Path
    acquisitions: tuple[LabelledAcquisition, ...]
    written: tuple[WrittenAcquisition, ...]
    plan: PlanReport
    config: BuildConfig

    @property
    def rows(self) -> pd.DataFrame:
        return pd.concat([w.rows for w in self.written], ignore_index=True)


def sha256_file(path: Path) -> str:
    digest = hashlib.sha256()
    with path.open("rb") as stream:
        for block in iter(lambda: stream.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def label_acquisition(path: Path, config: BuildConfig, root: Path) -> LabelledAcquisition:
    """Phase 1: frame table and labels of one recording; its state log is written to
    ``root/states/`` here (it never travels between processes)."""
    acq = load_acquisition(path, with_states=True)
    frames, report = label_frames(acq.frames, config.collision, config.yaw, acq.overrides)
    frames.insert(0, "acquisition_id", acq.acquisition_id)
    states = acq.states if acq.states is not None else pd.DataFrame()
    try:
        (root / STATES_DIR).mkdir(parents=True, exist_ok=True)
        states.to_feather(root / STATES_DIR / f"{acq.acquisition_id}{STATES_SUFFIX}")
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
    )


def _acquisition_rng(seed: int, acquisition_id: str) -> np.random.Generator:
    word = int.from_bytes(hashlib.sha256(acquisition_id.encode()).digest()[:4], "big")
    return stream_rng(seed, STREAM_AUGMENT, word)


def _row(
    frame: dict[str, Any], chars: Characteristics, image: bytes, size: tuple[int, int]
) -> dict[str, Any]:
    def nullable_int(value: Any) -> int | None:
        return None if pd.isna(value) else int(value)

    def nullable_float(value: Any) -> float | None:
        return None if pd.isna(value) else float(value)

    return {
        "acquisition_id": frame["acquisition_id"],
        "frame_seq": int(frame["frame_seq"]),
        "copy_index": 0,
        "tick": int(frame["tick"]),
        "epoch": int(frame["epoch"]),
        "t_exposure_ns": int(frame["t_exposure_ns"]),
        "host_receive_ns": int(frame["host_receive_ns"]),
        "image": image,
        "width": size[0],
        "height": size[1],
        "yaw_rate": float(frame["yaw_rate"]),
        "collision": int(frame["collision"]),
        "range_mm": nullable_int(frame["range_mm"]),
        "range_status": nullable_int(frame["range_status"]),
        "range_valid": bool(frame["range_valid"]),
        "yaw_rate_dps": float(frame["yaw_rate_dps"]),
        "collision_overridden": bool(frame["collision_overridden"]),
        "residual_ns": nullable_int(frame["residual_ns"]),
        "x_m": nullable_float(frame["x_m"]),
        "y_m": nullable_float(frame["y_m"]),
        "z_m": nullable_float(frame["z_m"]),
        "yaw_deg": nullable_float(frame["yaw_deg"]),
        "augmentation": None,
        "source_frame_seq": None,
        "scenario": str(chars.scenario),
        "path": str(chars.path),
        "obstacles": str(chars.obstacles),
        "behaviour": str(chars.behaviour),
        "light": str(chars.light),
        "height_m": float(chars.height_m),
        "place_id": chars.place_id,
        "date": chars.date,
    }


class _PartWriters:
    """One Parquet file per split for one acquisition, opened on first use, written in batches."""

    def __init__(self, root: Path, acquisition_id: str, schema: pa.Schema = FRAME_SCHEMA) -> None:
        self.root = root
        self.acquisition_id = acquisition_id
        self.schema = schema
        self.writers: dict[str, pq.ParquetWriter] = {}
        self.buffers: dict[str, list[dict[str, Any]]] = {s: [] for s in SPLITS}

    def add(self, split: str, row: dict[str, Any]) -> None:
        self.buffers[split].append(row)
        if len(self.buffers[split]) >= BATCH_ROWS:
            self._flush(split)

    def _flush(self, split: str) -> None:
        rows = self.buffers[split]
        if not rows:
            return
        if split not in self.writers:
            directory = self.root / DATA_DIR / f"{PARTITION_KEY}={split}"
            directory.mkdir(parents=True, exist_ok=True)
            self.writers[split] = pq.ParquetWriter(
                directory / f"{self.acquisition_id}.parquet",
                self.schema,
                compression={f.name: _compression(f.name) for f in self.schema},
                use_dictionary=[f.name for f in self.schema if f.name not in _RAW_COLUMNS],
            )
        self.writers[split].write_batch(pa.RecordBatch.from_pylist(rows, schema=self.schema))
        self.buffers[split] = []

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
    records: list[dict[str, Any]] = [
        {str(k): v for k, v in r.items()} for r in planned.to_dict("records")
    ]
    by_seq = {int(f["frame_seq"]): f for f in records}
    log_times = {seq: int(f["host_receive_ns"]) for seq, f in by_seq.items()}
    side = config.augment.crop_size_px if config.output.pixels else None
    parts = _PartWriters(root, labelled.acquisition_id, frame_schema(side))
    labels: list[tuple[str, float, int, bool]] = []
    seen: set[int] = set()
    aug = config.augment
    try:
        for seq, jpeg in iter_jpegs(labelled.path, log_times):
            if seq in seen:
                continue
            frame = by_seq[seq]
            split = SPLITS[int(frame["split_code"])]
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
            augmenting = split == "train" and aug.enabled and aug.copies_per_frame > 0
            gray: NDArray[np.uint8] | None = None
            if augmenting or side is not None:
                with contextlib.suppress(ValueError):
                    gray = decode_gray(jpeg)
            row = _row(frame, labelled.characteristics, jpeg, size)
            if side is not None:
                pixels = _centre_pixels(gray, side)
                if pixels is None:
                    continue  # undecodable, or smaller than the network input: no row
                row["pixels"] = pixels
            seen.add(seq)
            parts.add(split, row)
            labels.append((split, float(frame["yaw_rate"]), int(frame["collision"]), False))
            if not augmenting or gray is None:
                continue
            for copy in range(1, aug.copies_per_frame + 1):
                params = draw_params(aug, gray.shape[1], gray.shape[0], rng=rng)
                copy_image = augment_image(gray, params)
                row = _row(frame, labelled.characteristics, b"", (params.crop_size_px,) * 2)
                row |= {
                    "copy_index": copy,
                    "image": encode_jpeg(copy_image, aug.jpeg_quality),
                    "yaw_rate": augment_yaw_rate(float(frame["yaw_rate"]), params),
                    "augmentation": params.to_json(),
                    "source_frame_seq": seq,
                }
                if side is not None:
                    row["pixels"] = copy_image.tobytes()
                parts.add(split, row)
                labels.append((split, row["yaw_rate"], int(frame["collision"]), True))
    finally:
        parts.close()
    rows = pd.DataFrame(labels, columns=["split", "yaw_rate", "collision", "augmented"])
    rows = rows.astype(
        {"split": str, "yaw_rate": np.float64, "collision": np.int8, "augmented": bool}
    )
    rows["label_bin"] = label_bins(
        rows["yaw_rate"].to_numpy(dtype=np.float64), rows["collision"].to_numpy(dtype=np.int8)
    )
    rows.insert(0, "acquisition_id", labelled.acquisition_id)
    return WrittenAcquisition(labelled.acquisition_id, rows, len(by_seq) - len(seen))


def _map(
    func: Callable[..., _R],
    tasks: Sequence[tuple[Any, ...]],
    *,
    pool: ProcessPoolExecutor | None,
    progress: Progress | None,
    description: str,
    weights: Sequence[int] | None = None,
) -> list[_R]:
    """``[func(*t) for t in tasks]`` over worker processes, results in task order."""
    weights = list(weights) if weights is not None else [1] * len(tasks)
    task_id = progress.add_task(description, total=sum(weights)) if progress else None
    results: list[_R | None] = [None] * len(tasks)
    if pool is None or len(tasks) <= 1:
        for i, task in enumerate(tasks):
            results[i] = func(*task)
            if progress is not None and task_id is not None:
                progress.advance(task_id, weights[i])
    else:
        futures: dict[Future[_R], int] = {pool.submit(func, *t): i for i, t in enumerate(tasks)}
        try:
            for future in as_completed(futures):
                i = futures[future]
                results[i] = future.result()
                if progress is not None and task_id is not None:
                    progress.advance(task_id, weights[i])
        except BaseException:
            for future in futures:
                future.cancel()
            raise
    return [r for r in results if r is not None]


@contextlib.contextmanager
def _worker_pool(workers: int, n_tasks: int) -> Iterator[ProcessPoolExecutor | None]:
    """Worker processes from a forkserver that has imported this module once: workers start
    in milliseconds and inherit no threads (rich's refresher, Arrow's pools) from the parent."""
    if workers <= 1 or n_tasks <= 1:
        yield None
        return
    context = multiprocessing.get_context("forkserver")
    context.set_forkserver_preload(["labeling.build"])
    with ProcessPoolExecutor(max_workers=min(workers, n_tasks), mp_context=context) as pool:
        yield pool


def make_progress(enabled: bool) -> Progress:
    """Bars on stderr, only on a terminal (a pipe or a log gets the summary alone)."""
    console = Console(stderr=True)
    return Progress(
        TextColumn("[bold]{task.description}"),
        BarColumn(),
        MofNCompleteColumn(),
        TimeElapsedColumn(),
        console=console,
        disable=not (enabled and console.is_terminal),
        transient=False,
    )


def build_dataset(
    sessions: Path,
    out: Path,
    config: BuildConfig,
    *,
    workers: int = 2,
    overwrite: bool = False,
    show_progress: bool = True,
    card_template: Path | None = None,
) -> BuildOutcome:
    """Build ``out`` from the recordings in ``sessions``; nothing is left at ``out`` on failure."""
    paths = find_recordings(sessions)
    if workers > 1 and len(paths) > 1:  # the parent waits for its workers meanwhile
        card_import = threading.Thread(
            target=importlib.import_module, args=("labeling.card",), daemon=True
        )
        card_import.start()  # matplotlib: ~1 s to import, never in the workers
    with (
        atomic_directory(out, overwrite=overwrite) as tmp,
        _worker_pool(workers, len(paths)) as pool,
        make_progress(show_progress) as progress,
    ):
        labelled = _map(
            label_acquisition,
            [(p, config, tmp) for p in paths],
            pool=pool,
            progress=progress,
            description="label",
        )
        all_frames = pd.concat([a.frames for a in labelled], ignore_index=True)
        if all_frames.empty:
            raise DatasetError(
                f"no labelled frames in {str(sessions)!r} (every frame unmatched or undecodable);"
                " check the recordings with `dronet-collect inspect`"
            )
        planned, plan = plan_dataset(all_frames, config)
        groups = dict(iter(planned.groupby("acquisition_id", sort=True)))
        tasks = [
            (a, groups.get(a.acquisition_id, planned.iloc[0:0]), tmp, config) for a in labelled
        ]
        try:
            written = _map(
                write_acquisition,
                tasks,
                pool=pool,
                progress=progress,
                description="write",
                weights=[len(t[1]) + 1 for t in tasks],
            )
        except OSError as err:
            raise DatasetError(f"cannot write the dataset into {str(out)!r}: {err}") from err
        outcome = BuildOutcome(out, tuple(labelled), tuple(written), plan, config)
        from labeling.card import write_card_and_manifest  # waits for the import above, if any

        write_card_and_manifest(outcome, tmp, card_template=card_template)
    return outcome
