"""Pure. The front VL53L1x: 20 Hz updates (``k · 50 ms``) sampled-and-held by the 100 Hz log;
0–4 m, σ = 4 mm + 0.6 %, the driver's status codes; each update's noise seeded by ``(seed, k)``."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from schemas.wire import (
    RANGE_MAX_MM,
    RANGE_STATUS_OUT_OF_RANGE,
    RANGE_STATUS_SIGMA_FAIL,
    RANGE_STATUS_SIGNAL_FAIL,
    RANGE_STATUS_VALID,
)

TOF_PERIOD_NS = 50_000_000


@dataclass(frozen=True, slots=True)
class TofReading:
    """One VL53L1x measurement."""

    update_ns: int  # when the sensor produced it
    range_mm: int  # what range.front logs (u16)
    status: int  # mRange.rangeStatusFront
    true_mm: int  # the geometric distance at update_ns (ground truth)


def measure(true_m: float, rng: np.random.Generator) -> tuple[int, int]:
    """(range_mm, status) for a true distance: ``measure(1.0, rng)`` ≈ (1000 ± 10, 0)."""
    true_mm = true_m * 1000.0
    if true_mm > RANGE_MAX_MM:
        return RANGE_MAX_MM, RANGE_STATUS_OUT_OF_RANGE
    sigma = 4.0 + 0.006 * true_mm
    u = rng.random()
    status = RANGE_STATUS_VALID
    if true_mm > 3000.0 and u < (true_mm - 3000.0) / 1000.0 * 0.3:
        status = RANGE_STATUS_SIGNAL_FAIL
    elif u > 0.99:
        status = RANGE_STATUS_SIGMA_FAIL
        sigma *= 6.0
    value = true_mm + rng.normal(0.0, sigma)
    return min(RANGE_MAX_MM, max(0, round(value))), status


class Tof:
    """Sample-and-hold front ranger over a true-distance function ``truth(t_ns) -> metres``."""

    def __init__(self, truth: Callable[[int], float], seed: int) -> None:
        self._truth = truth
        self._seed = seed
        self._cache: dict[int, TofReading] = {}

    def reading_at(self, t_ns: int) -> TofReading:
        """The last update at or before ``t_ns`` (update 0 before the first period)."""
        k = max(0, t_ns // TOF_PERIOD_NS)
        cached = self._cache.get(k)
        if cached is None:
            update_ns = k * TOF_PERIOD_NS
            true_m = self._truth(update_ns)
            rng = np.random.default_rng((self._seed, k))
            value, status = measure(true_m, rng)
            cached = TofReading(update_ns, value, status, round(true_m * 1000.0))
            if len(self._cache) > 4096:  # only recent updates are ever asked for again
                self._cache.clear()
            self._cache[k] = cached
        return cached
