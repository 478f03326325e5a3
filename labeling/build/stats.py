"""Pure. Dataset statistics for the card and the manifest: counts per split and label bin, the
yaw-rate histogram, the trivial predictors' scores (yaw 0: RMSE; collision 0 / 1: accuracy)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pandas as pd
from numpy.typing import NDArray

from labeling.build.labels import BIN_NAMES
from labeling.build.split import SPLITS

HISTOGRAM_BINS = 21  # [-1, 1] in steps of ~0.095, 0 in the middle bin


@dataclass(frozen=True, slots=True)
class Baselines:
    n_frames: int
    rmse_always_zero_yaw: float
    accuracy_always_no_collision: float
    accuracy_always_collision: float


def baselines(yaw_rate: NDArray[np.float64], collision: NDArray[np.int8]) -> Baselines:
    """Scores of the three trivial predictors on the given labels (NaN when empty)."""
    if len(yaw_rate) == 0:
        return Baselines(0, float("nan"), float("nan"), float("nan"))
    y = np.asarray(yaw_rate, dtype=np.float64)
    c = np.asarray(collision)
    return Baselines(
        n_frames=len(y),
        rmse_always_zero_yaw=float(np.sqrt(np.mean(y**2))),
        accuracy_always_no_collision=float(np.mean(c == 0)),
        accuracy_always_collision=float(np.mean(c == 1)),
    )


def split_bin_counts(labels: pd.DataFrame) -> pd.DataFrame:
    """Frames per split (rows, in SPLITS order) and label bin (columns, BIN_NAMES), plus
    ``originals``, ``augmented`` and ``total`` columns. ``labels`` has split, label_bin,
    augmented."""
    rows = []
    for split in SPLITS:
        part = labels.loc[labels["split"] == split]
        counts = np.bincount(part["label_bin"].to_numpy(dtype=np.int64), minlength=len(BIN_NAMES))
        n_aug = int(part["augmented"].sum())
        rows.append([*counts.tolist(), len(part) - n_aug, n_aug, len(part)])
    return pd.DataFrame(
        rows, index=list(SPLITS), columns=[*BIN_NAMES, "originals", "augmented", "total"]
    )


def yaw_histogram(yaw_rate: NDArray[np.float64]) -> tuple[NDArray[np.int64], NDArray[np.float64]]:
    """(counts, edges) over [-1, 1] in HISTOGRAM_BINS bins."""
    counts, edges = np.histogram(yaw_rate, bins=HISTOGRAM_BINS, range=(-1.0, 1.0))
    return counts.astype(np.int64), edges
