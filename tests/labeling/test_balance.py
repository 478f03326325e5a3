"""Balancing: the zero-yaw share hits its target; a fraction is removed exactly; seeded."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from labeling.build.balance import balance_zero_yaw, zero_yaw_removal_count
from labeling.build.config import BalanceConfig


@settings(max_examples=200, deadline=None)
@given(
    n_nonzero=st.integers(50, 3000),  # >= 50 frames remain, so a share has 2-point resolution
    n_zero=st.integers(0, 6000),
    target=st.floats(0.0, 0.9),
    seed=st.integers(0, 2**32 - 1),
)
def test_zero_share_after_matches_the_target(
    n_nonzero: int, n_zero: int, target: float, seed: int
) -> None:
    rng = np.random.default_rng(seed)
    yaw = rng.permutation(np.r_[rng.uniform(0.01, 1, n_nonzero), np.zeros(n_zero)]).astype(
        np.float64
    )
    keep, report = balance_zero_yaw(
        yaw, BalanceConfig(target_zero_share=target), rng=np.random.default_rng(seed)
    )
    share_after = float(np.mean(yaw[keep] == 0.0)) if keep.any() else 0.0
    assert share_after == report.zero_share_after
    if report.zero_share_before >= target:
        assert abs(share_after - target) <= 0.02
    else:
        assert report.n_removed == 0
    assert np.all(keep[yaw != 0.0]), "only zero-yaw frames are removed"


def test_remove_fraction() -> None:
    assert zero_yaw_removal_count(1000, 600, BalanceConfig(remove_fraction=0.85)) == 510
    assert zero_yaw_removal_count(1000, 600, BalanceConfig(target_zero_share=0.3)) == 429
    assert zero_yaw_removal_count(1000, 100, BalanceConfig(target_zero_share=0.3)) == 0


def test_same_seed_same_frames_removed() -> None:
    yaw = np.where(np.arange(500) % 3 == 0, 0.0, 0.5)
    a, _ = balance_zero_yaw(yaw, BalanceConfig(), rng=np.random.default_rng(4))
    b, _ = balance_zero_yaw(yaw, BalanceConfig(), rng=np.random.default_rng(4))
    c, _ = balance_zero_yaw(yaw, BalanceConfig(), rng=np.random.default_rng(5))
    assert np.array_equal(a, b)
    assert not np.array_equal(a, c)
