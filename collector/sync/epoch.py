"""Pure. The sync engine's clock-model stage: one STM32 epoch's segments, each placed once its whole
window of data is in (waiting on data, never on time, so online equals offline)."""

from __future__ import annotations

import bisect
import math
from collections import deque

import numpy as np

from collector.sync.clock import ClockLine, envelope_line, fit_plausible_line
from collector.sync.model import EpochState, Placement, SyncConfig
from collector.sync.segment import SegmentInput, place_segment, window_line


class EpochClock:
    """Runs the segments of every epoch; keeps the statistics ``summary`` reports."""

    def __init__(self, config: SyncConfig, block_periods_ns: tuple[int, ...]) -> None:
        self.config = config
        self.periods = block_periods_ns
        self.stats_period: list[float] = []
        self.stats_jitter: list[float] = []
        self.stats_fjitter: list[float] = []
        self.snapped = 0
        self.placed_samples = 0
        # phases (ticks) of the last frames placed on a known offset: the offset stage's reference
        self.reference: deque[float] = deque(maxlen=config.offset.frames)

    def run(
        self, ep: EpochState, *, finishing: bool, state_watermark: int, frame_watermark: int
    ) -> None:
        """Place every segment of ``ep`` whose window is complete (all of them if finishing)."""
        cfg = self.config
        s, w = cfg.segment_ticks, cfg.window_ticks
        consolidate(ep)
        if not ep.offset_decided:
            return
        if ep.anchor is None:
            # Extrapolating one 4 s window to tick 0 costs ~2 ms per 300 ticks of slope noise
            # (the 15 ms quantum is in the residuals); a 10 s line pins it to ~0.2 ms.
            end = ep.first_tick + cfg.anchor_ticks
            if not ep.closed and ep.max_tick < end + cfg.reorder_ticks:
                return
            z = int(np.searchsorted(ep.tick, end, "left"))
            if z < 8:
                z = ep.tick.size
            if z == 0:
                close_frames(ep)
                return
            host = ep.host[:z] - ep.first_host_ns
            line = fit_plausible_line(
                ep.tick[:z],
                host,
                nominal_slope_ns=cfg.nominal_tick_ns / cfg.time_scale,
                max_drift_ppm=cfg.max_drift_ppm,
            )
            ep.anchor = envelope_line(ep.tick[:z], host, line).intercept_ns
        while True:
            k = ep.next_segment
            lo_tick, hi_tick = k * s, (k + 1) * s
            if ep.closed and lo_tick > ep.max_tick:
                close_frames(ep)
                return
            if not ep.closed and ep.max_tick < hi_tick + w + cfg.reorder_ticks:
                return
            a = int(np.searchsorted(ep.tick, lo_tick - w, "left"))
            z = int(np.searchsorted(ep.tick, hi_tick + w, "left"))
            win_frames = [f for f in ep.placed_frames if lo_tick - w <= f.clock_tick < lo_tick]
            split = bisect.bisect_left(ep.frames, hi_tick, key=lambda f: f.clock_tick)
            core_frames = ep.frames[:split]
            window = win_frames + core_frames
            if a == z and not window and ep.last_line is not None:
                # nothing to place (a radio outage, or the ticks of a base moved by a wrap):
                # what place_segment would do, without building the window
                bound = self._bound(ep.last_line, hi_tick, ep.first_host_ns)
                if not finishing and not self._ready(bound, state_watermark, frame_watermark):
                    return
                ep.next_segment = k + 1
                ep.placed_frames = [f for f in ep.placed_frames if f.clock_tick >= hi_tick - w]
                continue
            inp = SegmentInput(
                core_lo_tick=lo_tick,
                core_hi_tick=hi_tick,
                tick=ep.tick[a:z],
                host_ns=ep.host[a:z] - ep.first_host_ns,  # small numbers: float64 keeps ns
                block=ep.block[a:z],
                block_period_ns=self.periods,
                frame_tick=np.asarray([f.clock_tick for f in window], dtype=np.int64),
                frame_host_ns=np.asarray([f.host_ns for f in window], dtype=np.int64)
                - ep.first_host_ns,
                frame_late_read=np.asarray([f.late_read for f in window], dtype=np.bool_),
                anchor_host_ns=ep.anchor,
                previous_line=ep.last_line,
                time_scale=cfg.time_scale,
                nominal_tick_ns=cfg.nominal_tick_ns,
                consistency_ticks=cfg.consistency_ticks,
                max_late_ticks=cfg.max_delay_ticks,
                max_drift_ppm=cfg.max_drift_ppm,
                frame_late_fraction=cfg.frame_late_fraction,
            )
            if not finishing and not self._frames_ready(
                inp, hi_tick, ep.first_host_ns, state_watermark, frame_watermark
            ):
                return
            res = place_segment(inp)
            ep.anchor, ep.last_line = res.anchor_host_ns, res.line
            ep.next_segment = k + 1
            uids = ep.uid[a:z][res.core_samples]
            ticks = ep.tick[a:z][res.core_samples]
            blocks = ep.block[a:z][res.core_samples]
            t_ns = np.rint(res.sample_t_ns).astype(np.int64)
            for b in range(len(self.periods)):
                sel = blocks == b
                rows = list(
                    zip(t_ns[sel].tolist(), ticks[sel].tolist(), uids[sel].tolist(), strict=True)
                )
                ep.refined.setdefault(b, []).extend(rows)
            self.snapped += int(res.snapped.sum())
            self.placed_samples += int(res.core_samples.sum())
            if res.line.samples >= 8 and res.core_samples.any():
                self.stats_period.append(res.period_ns)
                self.stats_jitter.append(res.sample_jitter_ns)
                if math.isfinite(res.frame_jitter_ns):
                    self.stats_fjitter.append(res.frame_jitter_ns)
            for frame, latch, ok in zip(
                core_frames, res.frame_latch_ns.tolist(), res.frame_consistent.tolist(), strict=True
            ):
                frame.placement = Placement.PLACED
                frame.latch_ns, frame.consistent = latch, bool(ok)
                ep.placed_frames.append(frame)
                since = float(frame.host_ns - ep.first_host_ns)
                phase = (since - res.line.intercept_ns) / res.line.slope_ns - frame.clock_tick
                if abs(phase) <= cfg.consistency_ticks and not frame.late_read:
                    self.reference.append(phase)
            del ep.frames[:split]
            ep.placed_frames = [f for f in ep.placed_frames if f.clock_tick >= hi_tick - w]

    def _frames_ready(
        self,
        inp: SegmentInput,
        hi_tick: int,
        origin_ns: int,
        state_watermark: int,
        frame_watermark: int,
    ) -> bool:
        """Whether every frame that could be consistent with this segment has arrived."""
        bound = self._bound(window_line(inp), hi_tick, origin_ns)
        return self._ready(bound, state_watermark, frame_watermark)

    def _bound(self, line: ClockLine, hi_tick: int, origin_ns: int) -> float:
        """The host time after which no frame can be consistent with the segment ending at
        ``hi_tick`` on ``line``."""
        cfg = self.config
        slack = (max(cfg.consistency_ticks, cfg.max_delay_ticks) + 0.5) * line.slope_ns
        return origin_ns + line.intercept_ns + line.slope_ns * hi_tick + slack

    def _ready(self, bound: float, state_watermark: int, frame_watermark: int) -> bool:
        if state_watermark < bound:
            return False
        return frame_watermark >= bound or state_watermark >= bound + self.config.hold_host_ns


class ReadCheck:
    """Flags frames whose host read times show the host was late reading them.

    The GAP8 sends a frame's chunks over ~15–25 ms as they are coded, so the span from its first
    entropy bytes to its last (``host_first_byte_ns`` → ``host_receive_ns``) grows with its size
    about linearly. A host that was descheduled reads the whole frame at once (span ≈ 0) or its
    last chunk late (span too long): its receive time is then no evidence of the latch, and the
    frame is placed in the middle of its tick. Expected span: the median span per byte of the
    last 64 measured frames; a frame is late-read when it is off by more than 4 ms and 4 robust
    sigmas. Causal, in arrival order, so online and offline agree.
    """

    __slots__ = ("_history",)

    def __init__(self) -> None:
        self._history: deque[tuple[float, float]] = deque(maxlen=64)

    def late(self, entropy_bytes: float, span_ns: float) -> bool:
        if not (math.isfinite(entropy_bytes) and entropy_bytes > 0 and math.isfinite(span_ns)):
            return False
        late = False
        if len(self._history) >= 16:
            hist = np.asarray(self._history, dtype=np.float64)
            per_byte = float(np.median(hist[:, 1] / hist[:, 0]))
            resid = hist[:, 1] - per_byte * hist[:, 0]
            sigma = 1.4826 * float(np.median(np.abs(resid - np.median(resid))))
            late = abs(span_ns - per_byte * entropy_bytes) > max(4e6, 4 * sigma)
        if span_ns > 0 and not late:
            self._history.append((entropy_bytes, span_ns))
        return late


def consolidate(ep: EpochState) -> None:
    """Merge the samples that arrived since the last run into the sorted arrays."""
    if not ep.pend:
        return
    add = np.asarray(ep.pend, dtype=np.int64).reshape(-1, 4)
    ep.pend.clear()
    tick = np.concatenate([ep.tick, add[:, 0]])
    host = np.concatenate([ep.host, add[:, 1]])
    block = np.concatenate([ep.block, add[:, 2]])
    uid = np.concatenate([ep.uid, add[:, 3]])
    order = np.lexsort((uid, block, host, tick))
    ep.tick, ep.host, ep.block, ep.uid = tick[order], host[order], block[order], uid[order]


def close_frames(ep: EpochState) -> None:
    """The epoch ended before these frames' segment: they are emitted unmatched."""
    for frame in ep.frames:
        frame.placement = Placement.UNPLACED
        frame.reason = "after the last state sample of its STM32 epoch"
    ep.frames = []
