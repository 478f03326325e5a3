"""Judging a dataset's collision labels on what the emulated STM32 truly logged.

The emulated VL53L1x holds each reading 50 ms (20 Hz, as the paper's firmware), so at an
object's edge the logged range lags the geometry: a label must follow the sensor (the build only
has the sensor), not ``range_true_mm``. Used by the fault matrix and the demo test.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pandas as pd

from labeling.build.config import CollisionConfig

# labels are judged on the logged ToF values within this of the true exposure: one 15 ms tick
# (the matcher's resolution) plus the exposure estimate's error
SENSOR_WINDOW_NS = 25_000_000


@dataclass(frozen=True, slots=True)
class SensorJudgement:
    judged: int  # frames with one label over the window
    wrong: int  # ...of which the dataset has the other one
    ambiguous: int  # a ToF update (or no sample) inside the window: not judged


def judge_on_logged_tof(
    labelled: pd.DataFrame, samples: pd.DataFrame, rule: CollisionConfig
) -> SensorJudgement:
    """``labelled``: one row per dataset frame with its true ``exposure_ns`` and ``collision``;
    ``samples``: the emulator's truth ``samples.parquet``. A frame is judged on the
    ``range.front`` samples (exact values, as sent) within SENSOR_WINDOW_NS of its true
    exposure: wrong when they all give one label and the dataset the other (a match to the wrong
    sample, across a gap or an epoch, or a labelling error); ambiguous when a ToF update falls
    inside the window (the two labels are one sync quantum apart) or no sample does."""
    rows = samples[samples["range.front"].notna()].sort_values("true_ns")
    t = rows["true_ns"].to_numpy(np.int64)
    valid = rows["mRange.rangeStatusFront"].isin(rule.valid_statuses).to_numpy()
    label = (valid & (rows["range.front"].to_numpy(float) < rule.threshold_mm)).astype(int)
    wrong = ambiguous = judged = 0
    for exposure_ns, collision in zip(labelled["exposure_ns"], labelled["collision"], strict=True):
        lo = np.searchsorted(t, exposure_ns - SENSOR_WINDOW_NS, "left")
        hi = np.searchsorted(t, exposure_ns + SENSOR_WINDOW_NS, "right")
        seen = set(label[lo:hi].tolist())
        if len(seen) != 1:
            ambiguous += 1
            continue
        judged += 1
        wrong += int(collision) not in seen
    return SensorJudgement(judged, wrong, ambiguous)
