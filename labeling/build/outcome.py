"""Pure. What a build produced: per-acquisition labels and written rows, the plan, the config."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import pandas as pd

from labeling.build.config import BuildConfig
from labeling.build.labels import LabelReport
from labeling.build.plan import PlanReport
from schemas.acquisition import Characteristics


@dataclass(frozen=True, slots=True)
class LabelledAcquisition:
    """Phase 1 result for one recording (no images)."""

    acquisition_id: str
    path: Path
    sha256: str
    size_bytes: int
    characteristics: Characteristics
    emulated: bool
    frames: pd.DataFrame  # labeling.recordings.load.FRAME_COLUMNS + labels
    report: LabelReport
    files: dict[str, str]  # dataset-relative path -> sha256 of the files written (state log)
    sync: str = "gpio_tick"  # how its frames were matched: gpio_tick | host_clock | none


@dataclass(frozen=True, slots=True)
class WrittenAcquisition:
    """Phase 2 result: the labels of every row written (for counts, histogram, baselines)."""

    acquisition_id: str
    rows: pd.DataFrame  # split, yaw_rate, collision, label_bin, augmented
    n_missing_image: int  # kept frames whose /camera/image was absent or undecodable
    files: dict[str, str]  # dataset-relative path -> sha256 of the Parquet files written


@dataclass(frozen=True, slots=True)
class BuildOutcome:
    out: Path
    acquisitions: tuple[LabelledAcquisition, ...]
    written: tuple[WrittenAcquisition, ...]
    plan: PlanReport
    config: BuildConfig
    replaced: str | None = None  # "replaced 'out' (...)" when an earlier dataset was replaced

    @property
    def rows(self) -> pd.DataFrame:
        return pd.concat([w.rows for w in self.written], ignore_index=True)

    @property
    def files(self) -> dict[str, str]:
        """sha256 of every data file, hashed by the worker that wrote it (in parallel)."""
        files: dict[str, str] = {}
        for labelled in self.acquisitions:
            files.update(labelled.files)
        for written in self.written:
            files.update(written.files)
        return files
