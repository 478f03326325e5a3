"""Labels: collision from the ToF rule, yaw-rate from the command, overrides."""

from __future__ import annotations

import numpy as np
import pandas as pd

from labeling.build.config import CollisionConfig, YawConfig, YawSource
from labeling.build.labels import (
    BIN_NAMES,
    collision_labels,
    label_bins,
    label_frames,
    yaw_rate_labels,
)
from schemas.overrides import FrameEdit, Overrides

NAN = np.nan


def test_collision_needs_a_valid_reading_below_the_threshold() -> None:
    #                        near  far   at    near-invalid  out-of-range  missing
    range_mm = np.array([1999.0, 2500.0, 2000.0, 500.0, 4000.0, NAN])
    status = np.array([0.0, 0.0, 0.0, 1.0, 4.0, NAN])
    collision, valid = collision_labels(range_mm, status, CollisionConfig())
    assert collision.tolist() == [1, 0, 0, 0, 0, 0]
    assert valid.tolist() == [True, True, True, False, False, False]
    collision, _ = collision_labels(range_mm, status, CollisionConfig(3000, (0, 1)))
    assert collision.tolist() == [1, 1, 1, 1, 0, 0]


def test_yaw_rate_is_normalised_and_clipped() -> None:
    dps = np.array([0.0, 45.0, -90.0, 120.0, -300.0, 9.0])
    assert yaw_rate_labels(dps, YawConfig()).tolist() == [0.0, 0.5, -1.0, 1.0, -1.0, 0.1]
    assert yaw_rate_labels(dps, YawConfig(full_scale_dps=180.0))[1] == 0.25


def test_bins_are_sign_times_collision() -> None:
    bins = label_bins(np.array([-0.5, -0.5, 0.0, 0.0, 0.3, 0.3]), np.array([0, 1, 0, 1, 0, 1]))
    assert [BIN_NAMES[b] for b in bins] == list(BIN_NAMES)


def _frames() -> pd.DataFrame:
    return pd.DataFrame(
        {
            "frame_seq": [0, 1, 2, 3, 4],
            "matched": [True, True, False, True, True],
            "frame_status": ["ok", "ok", "ok", "truncated", "ok"],
            "range_mm": pd.array([1500, 3000, None, 800, 3100], dtype="Int64"),
            "range_status": pd.array([0, 0, None, 0, 0], dtype="Int64"),
            "yaw_rate_cmd_dps": [0.0, 45.0, NAN, 10.0, -90.0],
            "controller_yaw_rate_dps": [1.0, 40.0, NAN, 9.0, -80.0],
        }
    )


def test_label_frames_drops_what_cannot_be_labelled() -> None:
    labelled, report = label_frames(_frames(), CollisionConfig(), YawConfig())
    assert labelled["frame_seq"].tolist() == [0, 1, 4]
    assert labelled["collision"].tolist() == [1, 0, 0]
    assert labelled["yaw_rate"].tolist() == [0.0, 0.5, -1.0]
    assert (report.n_frames, report.n_unmatched, report.n_bad_status) == (5, 1, 1)


def test_yaw_source_is_configurable() -> None:
    labelled, _ = label_frames(_frames(), CollisionConfig(), YawConfig(YawSource.CONTROLLER))
    assert labelled["yaw_rate_dps"].tolist() == [1.0, 40.0, -80.0]


def test_overrides_force_collision_and_delete_frames() -> None:
    edits = Overrides("a", {1: FrameEdit(collision=1), 4: FrameEdit(deleted=True)})
    labelled, report = label_frames(_frames(), CollisionConfig(), YawConfig(), edits)
    assert labelled["frame_seq"].tolist() == [0, 1]
    assert labelled["collision"].tolist() == [1, 1]
    assert labelled["collision_overridden"].tolist() == [False, True]
    assert (report.n_forced, report.n_deleted) == (1, 1)
