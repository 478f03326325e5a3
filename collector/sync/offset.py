"""Pure. The GAP8 − STM32 counter offset of an STM32 epoch from both streams' host-time phases
(round of the difference of trimmed means), accepted only when unambiguous."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

F64 = NDArray[np.float64]

TRIM = 0.1  # the location is the mean without the lowest and highest 10 % (late reads)


@dataclass(frozen=True, slots=True)
class OffsetRule:
    """When an estimated offset is believed; phases in ticks (1 tick ≈ 15 ms)."""

    frames: int = 64  # frames on each side the estimate is made from
    min_frames: int = 16  # fewer on either side: no estimate
    max_residual_ticks: float = 0.25  # |estimate − nearest integer| must stay below (3.75 ms)
    z: float = 3.0  # ...and residual + z·standard error below half a tick


@dataclass(frozen=True, slots=True)
class PhaseStats:
    """Robust location and spread of a set of frame phases (ticks)."""

    location: float  # 10 % trimmed mean
    sigma: float  # standard deviation of the winsorized phases
    se: float  # standard error of the location: sigma / ((1 − 2·TRIM)·sqrt(n))
    n: int


def phase_stats(phases: F64) -> PhaseStats:
    """Trimmed mean and its standard error. Uniform phases (one tick) give sigma ≈ 0.29 and,
    over 64 frames, se ≈ 0.045 tick (0.7 ms): a median would give 0.06."""
    p = np.sort(np.asarray(phases, dtype=np.float64))
    p = p[np.isfinite(p)]
    if p.size == 0:
        return PhaseStats(math.nan, math.inf, math.inf, 0)
    k = int(TRIM * p.size)
    location = float(np.mean(p[k : p.size - k]))
    winsorized = np.clip(p, p[k], p[p.size - 1 - k])
    sigma = float(np.std(winsorized))
    se = sigma / ((1.0 - 2.0 * TRIM) * math.sqrt(p.size))
    return PhaseStats(location, sigma, se, int(p.size))


@dataclass(frozen=True, slots=True)
class OffsetDecision:
    """``offset`` = GAP8 tick − STM32 tick, or None with ``reason`` saying why not."""

    offset: int | None
    estimate: float  # ticks (NaN: not estimated)
    se: float  # standard error of the estimate, ticks
    reference: PhaseStats
    post: PhaseStats
    reason: str = ""

    def describe(self) -> str:
        """One line for the ``sync`` metadata record."""
        sides = f"{self.reference.n}/{self.post.n} frames"
        if self.offset is not None:
            return f"{self.offset} ticks (estimate {self.estimate:.3f} ± {self.se:.3f}, {sides})"
        if not math.isfinite(self.estimate):
            return f"refused: {self.reason}"
        return f"refused: {self.reason} (estimate {self.estimate:.3f} ± {self.se:.3f}, {sides})"


def decide_offset(reference: PhaseStats, post: PhaseStats, rule: OffsetRule) -> OffsetDecision:
    """The offset when the phases pin it to one integer, else None and why.

    ``reference``: phases of frames whose offset is known (taken off their ticks); ``post``:
    phases of the new epoch's frames against their raw GAP8 ticks. Accepted when both sides
    have ``min_frames``, the estimate lies within ``max_residual_ticks`` of an integer and that
    distance plus ``z`` standard errors stays under half a tick (no other integer is plausible).
    """
    if reference.n < rule.min_frames:
        reason = f"too few reference frames ({reference.n} < {rule.min_frames})"
        return OffsetDecision(None, math.nan, math.inf, reference, post, reason)
    if post.n < rule.min_frames:
        reason = f"too few frames after the reboot ({post.n} < {rule.min_frames})"
        return OffsetDecision(None, math.nan, math.inf, reference, post, reason)
    estimate = reference.location - post.location
    se = math.hypot(reference.se, post.se)
    nearest = round(estimate)
    residual = abs(estimate - nearest)
    if residual > rule.max_residual_ticks:
        reason = f"{residual:.2f} ticks from the nearest integer"
        return OffsetDecision(None, estimate, se, reference, post, reason)
    if not residual + rule.z * se < 0.5:
        reason = f"ambiguous: {rule.z:g} standard errors reach another integer"
        return OffsetDecision(None, estimate, se, reference, post, reason)
    return OffsetDecision(int(nearest), estimate, se, reference, post)
