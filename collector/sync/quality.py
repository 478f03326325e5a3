"""Pure. A recording's sync quality for ``inspect`` (drift, latency, residuals, unmatched frames),
from what it holds (``/sync/match`` and the ``sync`` record), not from a new run."""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass

import numpy as np
from numpy.typing import NDArray

from collector.sync.match import SyncMatch

MS = 1e6


@dataclass(frozen=True, slots=True)
class SyncQuality:
    frames: int
    matched: int
    unmatched: int
    epochs: int  # camera epochs seen in the matches
    residual_p50_ms: float  # |t_state − t_exposure| percentiles over matched frames
    residual_p90_ms: float
    residual_p99_ms: float
    residual_max_ms: float
    drift_ppm: float  # from the sync metadata record (NaN when absent)
    tick_period_ms: float
    latency_ms: float
    latency_source: str
    sample_jitter_ms: float

    def to_dict(self) -> dict[str, object]:
        return {k: (None if isinstance(v, float) and not math.isfinite(v) else v)
                for k, v in asdict(self).items()}  # fmt: skip


def _num(record: Mapping[str, str], key: str, scale: float = 1.0) -> float:
    try:
        return float(record[key]) / scale
    except (KeyError, ValueError):
        return math.nan


def sync_quality(matches: Sequence[SyncMatch], sync_metadata: Mapping[str, str]) -> SyncQuality:
    """Summarise the matches: ``sync_quality([], {})`` is all zeros and NaNs."""
    residual = np.asarray(
        [abs(m.residual_ns) for m in matches if m.matched and m.residual_ns is not None],
        dtype=np.float64,
    )
    pct = np.percentile(residual, [50, 90, 99, 100]) / MS if residual.size else np.full(4, math.nan)
    matched = sum(1 for m in matches if m.matched)
    return SyncQuality(
        frames=len(matches),
        matched=matched,
        unmatched=len(matches) - matched,
        epochs=len({m.epoch for m in matches}),
        residual_p50_ms=float(pct[0]),
        residual_p90_ms=float(pct[1]),
        residual_p99_ms=float(pct[2]),
        residual_max_ms=float(pct[3]),
        drift_ppm=_num(sync_metadata, "drift_ppm"),
        tick_period_ms=_num(sync_metadata, "tick_period_ns", MS),
        latency_ms=_num(sync_metadata, "latency_ns", MS),
        latency_source=sync_metadata.get("latency_source", "unknown"),
        sample_jitter_ms=_num(sync_metadata, "sample_jitter_ns", MS),
    )


def format_sync_quality(q: SyncQuality) -> list[str]:
    """Lines for the terminal."""
    if q.frames == 0:
        return ["sync: no /sync/match messages (run `dronet-collect resync FILE`)"]
    return [
        (
            f"sync: {q.matched}/{q.frames} frames matched, {q.unmatched} unmatched, "
            f"{q.epochs} camera epoch(s)"
        ),
        (
            f"  tick period {q.tick_period_ms:.4f} ms (drift {q.drift_ppm:+.0f} ppm), "
            f"host jitter {q.sample_jitter_ms:.2f} ms"
        ),
        f"  image latency {q.latency_ms:.1f} ms ({q.latency_source})",
        (
            f"  |residual| p50 {q.residual_p50_ms:.2f} ms, p90 {q.residual_p90_ms:.2f} ms, "
            f"p99 {q.residual_p99_ms:.2f} ms, max {q.residual_max_ms:.2f} ms"
        ),
    ]


def residuals_ms(matches: Sequence[SyncMatch]) -> np.ndarray:
    """Signed residuals of matched frames in ms (for the histogram)."""
    return np.asarray(
        [m.residual_ns / MS for m in matches if m.matched and m.residual_ns is not None],
        dtype=np.float64,
    )


# A drone's tick goes back only when it reboots (an STM32 reset: a new log epoch; a GAP8 reset:
# a new camera epoch). A reboot takes seconds (boot, link, sync pulse), so more epochs than
# this over a recording mean ticks that go back on their own: corrupt input.
EPOCH_ALLOWANCE = 2
SECONDS_PER_EPOCH = 5.0


def implausible_epochs(state_epochs: int, camera_epochs: int, duration_ns: int) -> str | None:
    """What is wrong with a recording's tick streams, or None when they are plausible.

    At most ``2 + duration / 5 s`` epochs per clock: ``implausible_epochs(2, 1, 14e9)`` is None
    (a reboot), ``implausible_epochs(460, 1, 5e9)`` names the STM32 log ticks.
    """
    allowed = EPOCH_ALLOWANCE + int(max(duration_ns, 0) / 1e9 / SECONDS_PER_EPOCH)
    seconds = max(duration_ns, 0) / 1e9
    for what, epochs in (("STM32 log", state_epochs), ("camera frame", camera_epochs)):
        if epochs > allowed:
            return (
                f"the {what} ticks went back {epochs - 1} times in {seconds:.1f} s "
                f"({epochs} epochs; a tick goes back only when the drone reboots, so at most "
                f"{allowed} are plausible)"
            )
    return None


# A real GAP8 tick drifts by a few 1000 ppm, an emulator on a busy box slips behind its schedule
# by a few %; further off than this, the recording's time scale (the emulator's --time-scale,
# metadata `emulator.time_scale`) is not the one it was made at (a forgotten one is 2x, 4x...).
TIME_SCALE_TOLERANCE = 0.2


class TickRateMeter:
    """Device ns per host ns that makes the log's ticks nominal, message by message.

    Over consecutive messages (arrival order) that step 0–8 ticks forward (no wrap, reboot or
    late packet) the host time and tick steps are summed, so host delays count at the ends of
    each run only. Ticks 1, 3, 5 received 15 ms apart at a 15 ms nominal tick: 2.0.
    """

    __slots__ = ("_host_ns", "_last", "_ticks")

    def __init__(self) -> None:
        self._last: tuple[int, int] | None = None
        self._ticks = 0
        self._host_ns = 0

    @property
    def ticks(self) -> int:
        return self._ticks

    def push(self, tick_raw: int, host_ns: int) -> None:
        if self._last is not None:
            d_tick, d_host = tick_raw - self._last[0], host_ns - self._last[1]
            if 0 <= d_tick <= 8 and d_host >= 0:
                self._ticks += d_tick
                self._host_ns += d_host
        self._last = (tick_raw, host_ns)

    def scale(self, nominal_tick_ns: int) -> float:
        """NaN below 64 ticks of data."""
        if self._ticks < 64 or self._host_ns <= 0:
            return math.nan
        return nominal_tick_ns * self._ticks / self._host_ns


def measured_time_scale(
    tick_raw: NDArray[np.int64], host_ns: NDArray[np.int64], nominal_tick_ns: int
) -> float:
    """:class:`TickRateMeter` over one log block in arrival order."""
    meter = TickRateMeter()
    for tick, host in zip(np.asarray(tick_raw).tolist(), np.asarray(host_ns).tolist(), strict=True):
        meter.push(int(tick), int(host))
    return meter.scale(nominal_tick_ns)


def time_scale_problem(measured: float, configured: float) -> str | None:
    """What is wrong when the ticks say another time scale than the configured one."""
    if not math.isfinite(measured) or abs(measured / configured - 1) <= TIME_SCALE_TOLERANCE:
        return None
    return (
        f"the STM32 tick runs {measured / configured:.2f}x as fast as time scale {configured:g} "
        f"implies (a real drone's drifts < 1 %): recorded from an emulator at --time-scale "
        f"{measured:.3g}? pass --time-scale {measured:.3g} (and record with --meta "
        f"emulator.time_scale=K)"
    )
