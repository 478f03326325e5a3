"""Pure. The GPIO tick clock shared by the GAP8 and the STM32: edge ``k`` at ``e_{k-1} +
15 ms · (1 + drift_ppm·1e-6) + jitter_k`` (jitter ≥ 0), ``t = 0`` at the reset pulse; an STM32
reboot is a new epoch counted from a later edge."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from firmware_stubs.world.world import IntArray
from schemas.wire import TICK_PERIOD_NS

BLOCK_EDGES = 8192


@dataclass(frozen=True, slots=True)
class ClockConfig:
    """How the GAP8's toggle timer runs."""

    drift_ppm: float = 80.0  # GAP8 oscillator error (+ = slow ticks)
    rearm_jitter_mean_ns: int = 40_000  # handler latency added to every re-arm
    start_tick: int = 0  # both counters start here after the reset pulse
    stm32_offset: int = 0  # STM32 - GAP8 (its first RX1 sample read the floating pin wrong)
    stm32_lost_ticks_ns: int = -1  # from here the STM32 counter is 2 behind (missed edge pair)

    @property
    def mean_period_ns(self) -> float:
        """Expected ns per tick: ``ClockConfig().mean_period_ns == 15_041_200.0``."""
        return TICK_PERIOD_NS * (1.0 + self.drift_ppm * 1e-6) + self.rearm_jitter_mean_ns


@dataclass(frozen=True, slots=True)
class Stm32Boot:
    """One STM32 boot: from ``reboot_ns`` its counter reads 0 until its reset pulse at
    ``sync_ns``, then counts the GAP8 edges after ``first_edge``."""

    reboot_ns: int
    sync_ns: int
    first_edge: int


class TickClock:
    """Edge times, generated lazily in blocks from a seeded RNG (deterministic per seed)."""

    def __init__(self, config: ClockConfig, rng: np.random.Generator) -> None:
        self.config = config
        self._rng = rng
        self._edges: IntArray = np.zeros(1, dtype=np.int64)
        self._boots: list[Stm32Boot] = [Stm32Boot(0, 0, 0)]

    def _extend_to(self, t_ns: int) -> None:
        while self._edges[-1] <= t_ns:
            base = TICK_PERIOD_NS * (1.0 + self.config.drift_ppm * 1e-6)
            jitter = self._rng.exponential(max(self.config.rearm_jitter_mean_ns, 1), BLOCK_EDGES)
            if self.config.rearm_jitter_mean_ns <= 0:
                jitter[:] = 0.0
            steps = np.round(base + jitter).astype(np.int64)
            self._edges = np.concatenate([self._edges, self._edges[-1] + np.cumsum(steps)])

    def edges_until(self, t_ns: int) -> int:
        """Number of edges in (0, t_ns] (0 before the reset pulse)."""
        if t_ns <= 0:
            return 0
        self._extend_to(t_ns)
        return int(np.searchsorted(self._edges, t_ns, side="right")) - 1

    def edge_time_ns(self, edge: int) -> int:
        """When edge number ``edge`` (1-based; 0 = the reset pulse) happens."""
        while len(self._edges) <= edge:
            self._extend_to(int(self._edges[-1]))
        return int(self._edges[edge])

    def gap8_tick_at(self, t_ns: int) -> int:
        """The GAP8's 64-bit ``time_ticks`` at ``t_ns``."""
        return self.config.start_tick + self.edges_until(t_ns)

    def stm32_reboot(self, reboot_ns: int, sync_ns: int) -> None:
        """The STM32 rebooted at ``reboot_ns``; its new reset pulse ended at ``sync_ns``."""
        self._boots.append(Stm32Boot(reboot_ns, sync_ns, self.edges_until(sync_ns)))
        self._boots.sort(key=lambda b: b.reboot_ns)

    def stm32_epoch_at(self, t_ns: int) -> int:
        """Which STM32 boot is running at ``t_ns`` (0 = the first)."""
        return max(i for i, boot in enumerate(self._boots) if boot.reboot_ns <= t_ns or i == 0)

    def stm32_tick_at(self, t_ns: int) -> int:
        """The STM32's 32-bit ``gap_ticks`` at ``t_ns`` (logs carry its low 24 bits).

        The first boot's counter follows the GAP8's; after a reboot it reads 0 until the new
        reset pulse (as the firmware's logs do before ``tick_sync_done``), then restarts from 0.
        """
        boot = self._boots[self.stm32_epoch_at(t_ns)]
        lost = 2 if 0 <= self.config.stm32_lost_ticks_ns <= t_ns else 0
        if boot.reboot_ns == 0:
            base = self.config.start_tick + self.config.stm32_offset
            return max(0, base + self.edges_until(t_ns) - lost) & 0xFFFF_FFFF
        if t_ns < boot.sync_ns:
            return 0
        return max(0, self.edges_until(t_ns) - boot.first_edge - lost) & 0xFFFF_FFFF
