"""Pure. Removes part of the yaw_rate == 0 frames: a fixed ``remove_fraction`` (default 0.85) or
``round((zeros - share * total) / (1 - share))`` to reach ``target_zero_share``."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from labeling.build.config import BalanceConfig


@dataclass(frozen=True, slots=True)
class BalanceReport:
    n_before: int
    n_zero_before: int
    n_removed: int
    target: str  # what was asked, for the data card: "remove 85 %" / "zero share 30 %"

    @property
    def zero_share_before(self) -> float:
        return self.n_zero_before / self.n_before if self.n_before else 0.0

    @property
    def zero_share_after(self) -> float:
        n_after = self.n_before - self.n_removed
        return (self.n_zero_before - self.n_removed) / n_after if n_after else 0.0


def zero_yaw_removal_count(n_total: int, n_zero: int, config: BalanceConfig) -> int:
    """How many zero-yaw frames to remove (0 <= result <= n_zero)."""
    share = config.target_zero_share
    if share is None:
        return min(n_zero, round(config.remove_fraction * n_zero))
    wanted = (n_zero - share * n_total) / (1.0 - share)
    return int(np.clip(round(wanted), 0, n_zero))


def balance_zero_yaw(
    yaw_rate: NDArray[np.float64], config: BalanceConfig, *, rng: np.random.Generator
) -> tuple[NDArray[np.bool_], BalanceReport]:
    """Keep-mask over frames; the removed zero-yaw frames are a seeded uniform sample."""
    zero_idx = np.flatnonzero(yaw_rate == 0.0)
    n_remove = zero_yaw_removal_count(len(yaw_rate), len(zero_idx), config)
    keep = np.ones(len(yaw_rate), dtype=bool)
    keep[rng.choice(zero_idx, size=n_remove, replace=False)] = False
    if config.target_zero_share is None:
        target = f"remove {config.remove_fraction:.0%} of them"
    else:
        target = f"zero-yaw share {config.target_zero_share:.0%}"
    report = BalanceReport(len(yaw_rate), len(zero_idx), n_remove, target)
    return keep, report
