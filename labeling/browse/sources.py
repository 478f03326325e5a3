"""Adapter. The browser's sequences behind one :class:`SequenceSource` seam (a recordings folder
or a built dataset's original rows) and its edits: the overrides sidecar, replaced atomically."""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Protocol

import cv2
import numpy as np
import pyarrow as pa
import pyarrow.compute as pc
import pyarrow.dataset as pads
from numpy.typing import NDArray

from labeling.browse.state import SequenceInfo, SequenceTrack
from labeling.browse.state import timeline as bs_timeline
from labeling.build.config import BuildConfig, CollisionConfig
from labeling.build.labels import YAW_SOURCE_COLUMNS, collision_labels, yaw_rate_labels
from labeling.build.pipeline import make_progress
from labeling.dataset_schema import CHARACTERISTIC_COLUMNS, MANIFEST_FILE, jpeg_column
from labeling.errors import BrowseError, DatasetError
from labeling.manifest import check_files, read_manifest
from labeling.recordings.jpegs import iter_jpegs
from labeling.recordings.load import Acquisition, find_recordings, load_acquisition, overrides_path
from schemas.acquisition import Characteristics
from schemas.errors import ConfigError
from schemas.overrides import OVERRIDES_SUFFIX
from schemas.wire import IMAGE_HEIGHT, IMAGE_WIDTH

MCAP_SUFFIX = ".mcap"
_POSE = ("x_m", "y_m", "z_m", "yaw_deg")


class SequenceSource(Protocol):
    """What the browser reads and writes; one implementation per kind of PATH."""

    def sequences(self) -> tuple[SequenceInfo, ...]: ...

    def track(self, acquisition_id: str) -> SequenceTrack: ...

    def jpeg(self, acquisition_id: str, index: int) -> bytes:
        """The JPEG of frame ``index`` of the track, bytes as recorded."""
        ...

    def overrides_path(self, acquisition_id: str) -> Path | None:
        """Where the sidecar lives, None when edits cannot be saved (read-only)."""
        ...


# ---------------------------------------------------------------------------- overrides


# ---------------------------------------------------------------------------- recordings


class RecordingsSource:
    """A directory of our MCAP acquisitions, read with :mod:`labeling.recordings.load`.

    Frame tables are read for every file up front (the list needs counts and metadata); the
    JPEGs of the open sequence are streamed into memory once when it opens, so stepping never
    touches the file (a 5-minute acquisition is ~3000 frames, ~6 MB).
    """

    def __init__(
        self, directory: Path, config: BuildConfig | None = None, *, show_progress: bool = False
    ) -> None:
        try:
            paths = find_recordings(directory)
            with make_progress(show_progress) as progress:
                task = progress.add_task("read recordings", total=len(paths))
                acquisitions = []
                for path in paths:
                    acquisitions.append(load_acquisition(path))
                    progress.advance(task)
        except DatasetError as err:
            raise BrowseError(str(err)) from err
        self._acquisitions = {a.acquisition_id: a for a in acquisitions}
        self._config = config or BuildConfig()
        self._loaded: dict[str, _Loaded] = {}

    def sequences(self) -> tuple[SequenceInfo, ...]:
        return tuple(
            SequenceInfo(a.acquisition_id, a.characteristics, int(a.frames.shape[0]))
            for a in self._acquisitions.values()
        )

    def track(self, acquisition_id: str) -> SequenceTrack:
        return self._load(acquisition_id).track

    def jpeg(self, acquisition_id: str, index: int) -> bytes:
        return self._load(acquisition_id).images[index]

    def overrides_path(self, acquisition_id: str) -> Path | None:
        return overrides_path(self._acquisitions[acquisition_id].path)

    def _load(self, acquisition_id: str) -> _Loaded:
        loaded = self._loaded.get(acquisition_id)
        if loaded is None:
            self._loaded.clear()
            acquisition = self._acquisitions[acquisition_id]
            loaded = self._loaded[acquisition_id] = self._read(acquisition, self._config)
        return loaded

    @staticmethod
    def _read(acquisition: Acquisition, config: BuildConfig) -> _Loaded:
        # Arrival order (= frame_seq): the order the frames were recorded in, across epochs.
        frames = acquisition.frames.sort_values(["host_receive_ns", "frame_seq"], kind="stable")
        seqs = frames["frame_seq"].to_numpy(dtype=np.int64)
        images = _jpegs_in_order(acquisition.path, seqs, frames["host_receive_ns"].to_numpy())
        range_status: NDArray[np.int64] = np.asarray(
            frames["range_status"].astype("Int64").fillna(-1).to_numpy(np.int64), dtype=np.int64
        )
        range_mm: NDArray[np.float64] = np.asarray(
            frames["range_mm"].astype("Float64").to_numpy(np.float64, na_value=np.nan),
            dtype=np.float64,
        )
        yaw_dps = frames[YAW_SOURCE_COLUMNS[config.yaw.source]].to_numpy(np.float64)
        # The build's own rule (labeling.build.labels), so the page shows what the next build makes;
        # a frame without a matched reading has no label (-1) rather than a made-up 0.
        collision, _valid = collision_labels(
            range_mm, range_status.astype(np.float64), config.collision
        )
        collision[range_status < 0] = -1
        track = SequenceTrack(
            acquisition_id=acquisition.acquisition_id,
            frame_seq=seqs,
            t_exposure_ns=frames["t_exposure_ns"].to_numpy(np.int64),
            timeline_ns=bs_timeline(frames["host_receive_ns"].to_numpy(np.int64)),
            range_mm=range_mm,
            range_status=range_status,
            yaw_rate=yaw_rate_labels(yaw_dps, config.yaw),
            yaw_rate_dps=yaw_dps,
            collision=collision,
            x_m=frames["x_m"].to_numpy(np.float64),
            y_m=frames["y_m"].to_numpy(np.float64),
            z_m=frames["z_m"].to_numpy(np.float64),
            yaw_deg=frames["yaw_deg"].to_numpy(np.float64),
            threshold_mm=float(config.collision.threshold_mm),
        )
        return _Loaded(track, images)


def _jpegs_in_order(
    path: Path, seqs: NDArray[np.int64], host_receive_ns: NDArray[np.int64]
) -> tuple[bytes, ...]:
    """The JPEG of every frame, in the given (arrival) order; a frame without an image (a
    damaged one) shows a placeholder."""
    wanted = dict(zip(seqs.tolist(), host_receive_ns.tolist(), strict=True))
    try:
        by_seq = dict(iter_jpegs(path, wanted))
    except DatasetError as err:
        raise BrowseError(str(err)) from err
    return tuple(by_seq.get(seq, MISSING_IMAGE_JPEG) for seq in seqs.tolist())


def _placeholder_jpeg() -> bytes:
    image = np.full((IMAGE_HEIGHT, IMAGE_WIDTH), 90, dtype=np.uint8)
    cv2.putText(image, "no image recorded", (40, 128), cv2.FONT_HERSHEY_SIMPLEX, 0.8, 255, 2)
    ok, data = cv2.imencode(".jpg", image)
    assert ok  # encoding a fixed uint8 array cannot fail
    return bytes(data.tobytes())


MISSING_IMAGE_JPEG = _placeholder_jpeg()


# ---------------------------------------------------------------------------- dataset


@dataclass(frozen=True, slots=True)
class _Loaded:
    track: SequenceTrack
    images: tuple[bytes, ...]


class DatasetSource:
    """A built dataset: ``<root>/split=<s>/*.parquet`` (any hive layout under ``root``).

    Edits go beside the source recordings, ``sessions_dir/<acq>.overrides.json``: the directory
    given, else the one the dataset's ``manifest.json`` names if it exists; else read-only.
    """

    def __init__(self, root: Path, sessions_dir: Path | None = None) -> None:
        self._root = root
        try:
            # Only the Parquet files: a dataset also holds manifest.json, the card, images.
            self._dataset = pads.dataset(
                [str(p) for p in sorted(root.rglob("*.parquet"))],
                format="parquet",
                partitioning="hive",
                partition_base_dir=str(root),
            )
            meta_columns = [
                c
                for c in (
                    "acquisition_id",
                    "frame_seq",
                    "augmentation",
                    "split",
                    *CHARACTERISTIC_COLUMNS,
                )
                if c in self._dataset.schema.names
            ]
            table = self._dataset.to_table(columns=meta_columns)
        except (pa.ArrowInvalid, OSError) as err:
            raise BrowseError(f"cannot read dataset {str(root)!r}: {err}") from err
        missing = {"acquisition_id", "frame_seq", "image"} - set(self._dataset.schema.names)
        if missing:
            raise BrowseError(
                f"{str(root)!r} is not a dronet dataset: columns {sorted(missing)!r} missing; "
                "build one with `dronet-collect build`"
            )
        frame = table.to_pandas()
        if "augmentation" in frame:
            frame = frame[frame["augmentation"].isna()]
        infos = []
        for acquisition_id, rows in frame.groupby("acquisition_id", sort=True):
            first = rows.iloc[0]
            record = {c: str(first[c]) for c in CHARACTERISTIC_COLUMNS if c in rows}
            splits = sorted({str(v) for v in rows["split"]}) if "split" in rows else []
            infos.append(
                SequenceInfo(
                    str(acquisition_id),
                    _characteristics(record, root),
                    int(rows.shape[0]),
                    split="/".join(splits),
                )
            )
        self._infos = tuple(infos)
        self._sessions_dir = sessions_dir if sessions_dir is not None else _manifest_dir(root)
        self._threshold_mm = _manifest_threshold_mm(root)
        self._loaded: dict[str, _Loaded] = {}

    def sequences(self) -> tuple[SequenceInfo, ...]:
        return self._infos

    def track(self, acquisition_id: str) -> SequenceTrack:
        return self._load(acquisition_id).track

    def jpeg(self, acquisition_id: str, index: int) -> bytes:
        return self._load(acquisition_id).images[index]

    def overrides_path(self, acquisition_id: str) -> Path | None:
        if self._sessions_dir is None:
            return None
        return self._sessions_dir / f"{acquisition_id}{OVERRIDES_SUFFIX}"

    def _load(self, acquisition_id: str) -> _Loaded:
        loaded = self._loaded.get(acquisition_id)
        if loaded is None:
            # One sequence in memory at a time: a dataset can be larger than RAM.
            self._loaded.clear()
            loaded = self._loaded[acquisition_id] = self._read(acquisition_id)
        return loaded

    def _read(self, acquisition_id: str) -> _Loaded:
        names = self._dataset.schema.names
        wanted = pc.field("acquisition_id") == acquisition_id
        if "augmentation" in names:
            wanted = wanted & pc.field("augmentation").is_null()
        try:
            table = self._dataset.to_table(filter=wanted)
        except (pa.ArrowInvalid, OSError) as err:
            raise BrowseError(
                f"cannot read {acquisition_id!r} from {str(self._root)!r}: {err}"
            ) from err
        order = [c for c in ("host_receive_ns", "t_exposure_ns", "frame_seq") if c in names]
        table = table.sort_by([(order[0], "ascending"), ("frame_seq", "ascending")])
        n = table.num_rows

        def floats(name: str) -> NDArray[np.float64]:
            return np.asarray(
                pc.fill_null(table.column(name).cast(pa.float64()), np.nan).to_numpy()
                if name in names
                else np.full(n, np.nan),
                dtype=np.float64,
            )

        def ints(name: str) -> NDArray[np.int64]:
            return np.asarray(
                pc.fill_null(table.column(name).cast(pa.int64()), -1).to_numpy()
                if name in names
                else np.full(n, -1),
                dtype=np.int64,
            )

        frame_seq = ints("frame_seq")
        t_ns = ints("t_exposure_ns") if "t_exposure_ns" in names else frame_seq * 100_000_000
        track = SequenceTrack(
            acquisition_id=acquisition_id,
            frame_seq=frame_seq,
            t_exposure_ns=t_ns,
            timeline_ns=bs_timeline(
                ints("host_receive_ns") if "host_receive_ns" in names else t_ns
            ),
            range_mm=floats("range_mm"),
            range_status=ints("range_status"),
            yaw_rate=floats("yaw_rate"),
            yaw_rate_dps=floats("yaw_rate_dps"),
            collision=ints("collision").astype(np.int8),
            x_m=floats("x_m"),
            y_m=floats("y_m"),
            z_m=floats("z_m"),
            yaw_deg=floats("yaw_deg"),
            threshold_mm=self._threshold_mm,
        )
        images = tuple(bytes(b) for b in jpeg_column(table.column("image")).to_pylist())
        return _Loaded(track, images)


def _characteristics(record: dict[str, str], source: Path) -> Characteristics:
    try:
        return Characteristics.from_metadata(record)
    except ConfigError as err:
        raise BrowseError(f"{err} in {str(source)!r}") from err


def _manifest_threshold_mm(root: Path) -> float:
    """The collision threshold the dataset was built with (its manifest's config), else the
    default rule's."""
    default = float(CollisionConfig().threshold_mm)
    try:
        doc = json.loads((root / MANIFEST_FILE).read_text(encoding="utf-8"))
        value = doc["config"]["collision"]["threshold_mm"]
    except (OSError, ValueError, KeyError, TypeError):
        return default
    return float(value) if isinstance(value, int | float) else default


def _manifest_dir(root: Path) -> Path | None:
    """The recordings directory a dataset was built from, when its manifest names one that
    still exists (the parent of its first input)."""
    manifest = root / MANIFEST_FILE
    if not manifest.exists():
        return None
    try:
        doc = json.loads(manifest.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    inputs = doc.get("inputs") if isinstance(doc, dict) else None
    for entry in inputs or ():
        raw = entry.get("path") if isinstance(entry, dict) else entry
        if isinstance(raw, str):
            candidate = Path(raw) if Path(raw).is_absolute() else root / raw
            if candidate.parent.is_dir():
                return candidate.parent
    return None


# ---------------------------------------------------------------------------- dispatch


def open_source(
    path: Path,
    sessions_dir: Path | None = None,
    config: BuildConfig | None = None,
    *,
    show_progress: bool = False,
) -> SequenceSource:
    """A recordings directory (``*.mcap`` in it) or a built dataset (``*.parquet`` below it).

    ``config`` gives the labelling rule shown for recordings (a dataset carries its labels)."""
    if not path.is_dir():
        raise BrowseError(
            f"{str(path)!r} is not a directory; pass a directory of recordings or a dataset"
        )
    if any(path.glob(f"*{MCAP_SUFFIX}")):
        return RecordingsSource(path, config, show_progress=show_progress)
    if (path / MANIFEST_FILE).exists() or any(path.rglob("*.parquet")):
        try:  # a dataset is served only whole: its manifest readable, every data file intact
            check_files(path, read_manifest(path))
        except DatasetError as err:
            raise BrowseError(str(err)) from err
        return DatasetSource(path, sessions_dir)
    raise BrowseError(
        f"no recordings (*.mcap) or dataset (*.parquet) in {str(path)!r}; record with "
        "`dronet-collect record` or build with `dronet-collect build`"
    )
