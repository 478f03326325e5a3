"""Pure. Unwrapping the 24-bit GPIO tick of the STM32 log packets into epochs.

A CRTP log packet carries only the tick's low 24 bits (``schemas.wire.LOG_TICK_BITS``), which
wrap every 2^24 ticks (≈ 69.9 h at 15 ms). An STM32 reboot restarts the counter at 0 (a new
*epoch*, DESIGN §4). UDP may also deliver a packet late, so a small step back is reordering,
not a reboot.

Worked numbers: raw 16 777 210 then raw 5 is a wrap (unwrapped 16 777 221, same epoch);
raw 90 000 then raw 12 is a reboot (epoch + 1, tick 12); raw 500 then raw 498 is a late packet
(tick 498, same epoch).

The first tick of an epoch is taken as it is (base 0: a fresh STM32's log tick then equals the
GAP8's 64-bit frame tick). A late packet from before a wrap that preceded the first tick seen
(raw 5, then raw 16 777 210) proves the counter had wrapped: the epoch's base moves up one
modulus (tick 16 777 210, the next raw 7 is 16 777 223), so no tick is ever negative. The ticks
before that packet (at most ``REORDER_TICKS`` of them) keep the old base.
"""

from __future__ import annotations

from dataclasses import dataclass

from schemas.wire import LOG_TICK_MODULUS

WRAP_WINDOW_TICKS = 1 << 16  # a wrap goes from the top 2^16 ticks to the bottom 2^16 (≈16 min)
REORDER_TICKS = 64  # ≈ 1 s: a step back this small is a late datagram, not a reboot


@dataclass(frozen=True, slots=True)
class UnwrappedTick:
    tick: int  # monotonic within the epoch
    epoch: int  # 0 for the first, +1 after each reboot


class TickUnwrapper:
    """Feed raw 24-bit ticks in arrival order; get epoch-relative unwrapped ticks."""

    def __init__(self, modulus: int = LOG_TICK_MODULUS) -> None:
        self._modulus = modulus
        self._epoch = 0
        self._high: int | None = None  # highest unwrapped tick seen in this epoch

    @property
    def epoch(self) -> int:
        return self._epoch

    def unwrap(self, raw: int) -> UnwrappedTick:
        if not 0 <= raw < self._modulus:
            raise ValueError(f"raw tick {raw!r} is outside [0, {self._modulus})")
        if self._high is None:
            self._high = raw
            return UnwrappedTick(raw, self._epoch)
        high = self._high
        high_raw = high % self._modulus
        back = (high_raw - raw) % self._modulus
        if back <= REORDER_TICKS:  # a late packet (or the same tick again)
            tick = high - back
            if tick < 0:  # from before a wrap that preceded the epoch's first tick: rebase
                tick += self._modulus
                self._high = high + self._modulus
        elif raw > high_raw:
            tick = high + (raw - high_raw)
        elif high_raw >= self._modulus - WRAP_WINDOW_TICKS and raw < WRAP_WINDOW_TICKS:
            tick = high + (raw - high_raw) % self._modulus  # the 24-bit counter wrapped
        else:  # the counter restarted: the STM32 rebooted
            self._epoch += 1
            self._high = raw
            return UnwrappedTick(raw, self._epoch)
        self._high = max(self._high, tick)
        return UnwrappedTick(tick, self._epoch)
