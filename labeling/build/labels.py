"""Pure. Labels from the matched state: collision = valid front range < ``threshold_mm``; yaw_rate =
command / ``full_scale_dps`` clipped to [-1, 1], left positive (45 deg/s -> 0.5)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pandas as pd
from numpy.typing import NDArray

from labeling.build.config import CollisionConfig, YawConfig, YawSource
from schemas.overrides import Overrides

# The sync columns each yaw source reads (labeling.recordings.load.FRAME_COLUMNS).
YAW_SOURCE_COLUMNS = {
    YawSource.COMMAND: "yaw_rate_cmd_dps",
    YawSource.CONTROLLER: "controller_yaw_rate_dps",
}

# Label bins as pulp-dronet's dataset_partitioning.py: sign(yaw_rate) x collision.
BIN_NAMES = (
    "right/free",
    "right/collision",
    "straight/free",
    "straight/collision",
    "left/free",
    "left/collision",
)


@dataclass(frozen=True, slots=True)
class LabelReport:
    n_frames: int  # frames in the recording
    n_unmatched: int  # dropped: /sync/match found no state within its gap
    n_bad_status: int  # dropped: /camera/frame status is not "ok"
    n_invalid_range: int  # kept, collision 0, range_valid False
    n_deleted: int  # dropped by the overrides sidecar
    n_forced: int  # collision label set by the overrides sidecar
    unused_edits: tuple[int, ...] = ()  # frame_seqs the sidecar edits that the recording lacks


def collision_labels(
    range_mm: NDArray[np.float64], range_status: NDArray[np.float64], rule: CollisionConfig
) -> tuple[NDArray[np.int8], NDArray[np.bool_]]:
    """(collision 0/1, range_valid) from range (mm) and status; NaN means missing."""
    valid = np.isin(range_status, np.asarray(rule.valid_statuses, dtype=np.float64))
    valid &= ~np.isnan(range_mm)
    collision = valid & (np.nan_to_num(range_mm, nan=np.inf) < rule.threshold_mm)
    return collision.astype(np.int8), valid


def yaw_rate_labels(yaw_rate_dps: NDArray[np.float64], rule: YawConfig) -> NDArray[np.float64]:
    """Normalised, clipped yaw-rate: ``clip(dps / full_scale_dps, -1, 1)``."""
    return np.clip(yaw_rate_dps / rule.full_scale_dps, -1.0, 1.0)


def label_bins(yaw_rate: NDArray[np.float64], collision: NDArray[np.int8]) -> NDArray[np.int64]:
    """Index into BIN_NAMES: ``(sign(yaw_rate) + 1) * 2 + collision``."""
    return ((np.sign(yaw_rate).astype(np.int64) + 1) * 2 + collision.astype(np.int64)).astype(
        np.int64
    )


def label_frames(
    frames: pd.DataFrame,
    collision: CollisionConfig,
    yaw: YawConfig,
    overrides: Overrides | None = None,
) -> tuple[pd.DataFrame, LabelReport]:
    """Add ``range_valid``, ``collision``, ``yaw_rate_dps``, ``yaw_rate``, ``label_bin``,
    ``collision_overridden``; drop what cannot be labelled and what the overrides delete."""
    n_frames = len(frames)
    unmatched = ~frames["matched"].to_numpy(dtype=bool)
    bad_status = (frames["frame_status"].to_numpy(dtype=str) != "ok") & ~unmatched
    kept = frames.loc[~unmatched & ~bad_status].copy()
    range_mm = kept["range_mm"].to_numpy(dtype=np.float64, na_value=np.nan)
    status = kept["range_status"].to_numpy(dtype=np.float64, na_value=np.nan)
    kept["collision"], kept["range_valid"] = collision_labels(range_mm, status, collision)
    dps = kept[YAW_SOURCE_COLUMNS[yaw.source]].to_numpy(dtype=np.float64)
    kept["yaw_rate_dps"] = dps
    kept = kept.loc[~np.isnan(dps)].copy()  # a matched frame without the yaw variable
    kept["yaw_rate"] = yaw_rate_labels(kept["yaw_rate_dps"].to_numpy(dtype=np.float64), yaw)
    kept["collision_overridden"] = False
    n_deleted = n_forced = 0
    unused: tuple[int, ...] = ()
    if overrides is not None and overrides.frames:
        present = set(frames["frame_seq"].to_numpy().tolist())
        unused = tuple(sorted(s for s in overrides.frames if s not in present))
        seqs = kept["frame_seq"].to_numpy()
        deleted = {s for s, e in overrides.frames.items() if e.deleted}
        forced = {s: e.collision for s, e in overrides.frames.items() if e.collision is not None}
        is_forced = np.isin(seqs, list(forced))
        kept.loc[is_forced, "collision"] = np.array(
            [forced[int(s)] for s in seqs[is_forced]], dtype=np.int8
        )
        kept.loc[is_forced, "collision_overridden"] = True
        n_forced = int(is_forced.sum())
        is_deleted = np.isin(seqs, list(deleted))
        n_deleted = int(is_deleted.sum())
        kept = kept.loc[~is_deleted].copy()
    kept["collision"] = kept["collision"].astype(np.int8)
    kept["label_bin"] = label_bins(
        kept["yaw_rate"].to_numpy(dtype=np.float64), kept["collision"].to_numpy(dtype=np.int8)
    )
    report = LabelReport(
        n_frames=n_frames,
        n_unmatched=int(unmatched.sum()),
        n_bad_status=int(bad_status.sum()),
        n_invalid_range=int((~kept["range_valid"].to_numpy(dtype=bool)).sum()),
        n_deleted=n_deleted,
        n_forced=n_forced,
        unused_edits=unused,
    )
    return kept.reset_index(drop=True), report
