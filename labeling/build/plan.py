"""Pure. The dataset-wide steps, balance then split, over every acquisition's labelled frames,
sorted by (acquisition_id, frame_seq) first: the result never depends on worker order."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pandas as pd

from labeling.build.balance import BalanceReport, balance_zero_yaw
from labeling.build.config import BuildConfig, SplitMethod
from labeling.build.labels import BIN_NAMES
from labeling.build.split import DROPPED, SplitFractions, assign_acquisitions, assign_temporal

# Independent random streams derived from the one seed (numpy SeedSequence entropy words).
STREAM_BALANCE = 0
STREAM_SPLIT = 1
STREAM_AUGMENT = 2


@dataclass(frozen=True, slots=True)
class PlanReport:
    balance: BalanceReport
    n_guard_dropped: int  # temporal split with guard gaps only
    split_method: SplitMethod


def stream_rng(seed: int, stream: int, *extra: int) -> np.random.Generator:
    """The generator of one named stream (``stream_rng(seed, STREAM_SPLIT)``)."""
    return np.random.default_rng(np.random.SeedSequence([seed, stream, *extra]))


def plan_dataset(frames: pd.DataFrame, config: BuildConfig) -> tuple[pd.DataFrame, PlanReport]:
    """Kept frames (sorted) with a ``split_code`` column: 0 train, 1 valid, 2 test."""
    table = frames.sort_values(["acquisition_id", "frame_seq"], kind="stable").reset_index(
        drop=True
    )
    keep, balance = balance_zero_yaw(
        table["yaw_rate"].to_numpy(dtype=np.float64),
        config.balance,
        rng=stream_rng(config.seed, STREAM_BALANCE),
    )
    table = table.loc[keep].reset_index(drop=True)
    fractions = SplitFractions(*config.fractions)
    codes = np.full(len(table), DROPPED, dtype=np.int64)
    acq = table["acquisition_id"].to_numpy(dtype=str)
    ids, inverse = np.unique(acq, return_inverse=True)
    if config.split.method is SplitMethod.ACQUISITION:
        counts = np.zeros((len(ids), len(BIN_NAMES)), dtype=np.int64)
        np.add.at(counts, (inverse, table["label_bin"].to_numpy(dtype=np.int64)), 1)
        per_acq = assign_acquisitions(counts, fractions, rng=stream_rng(config.seed, STREAM_SPLIT))
        codes = per_acq[inverse]
    else:
        guard_ns = round(config.split.guard_s * 1e9)
        t_ns = table["t_exposure_ns"].to_numpy(dtype=np.int64)
        bins = table["label_bin"].to_numpy(dtype=np.int64)
        for i in range(len(ids)):
            rows = np.flatnonzero(inverse == i)
            codes[rows] = assign_temporal(t_ns[rows], bins[rows], fractions, guard_ns=guard_ns)
    table["split_code"] = codes
    n_dropped = int((codes == DROPPED).sum())
    table = table.loc[codes != DROPPED].reset_index(drop=True)
    return table, PlanReport(balance, n_dropped, config.split.method)
