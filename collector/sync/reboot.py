"""Pure. The offset stage of the sync engine: an STM32 epoch after the first gets its GAP8 − STM32
counter offset from its first frames (:mod:`collector.sync.offset`) before any of its segments is
placed; waiting on data only (frames by rank, samples by tick), so online equals offline.
"""

from __future__ import annotations

import numpy as np

from collector.sync.model import F64, EpochState, FrameState, SyncConfig
from collector.sync.offset import OffsetDecision, decide_offset, phase_stats
from collector.sync.segment import SegmentInput, window_line


def offset_frames(ep: EpochState, config: SyncConfig) -> list[FrameState]:
    """The frames the estimate uses: the epoch's first ``frames`` not read late, by rank."""
    usable = [f for f in ep.offset_frames if not f.late_read]
    return usable[: config.offset.frames]


def offset_ready(ep: EpochState, config: SyncConfig, no_more_frames: bool) -> bool:
    """Whether the frames and the samples of their segment windows are all in."""
    frames = offset_frames(ep, config)
    if len(frames) < config.offset.frames and not no_more_frames:
        return False
    if ep.closed or not frames:
        return True
    last = max(_segment(f, config) for f in frames)
    needed = (last + 1) * config.segment_ticks + config.window_ticks + config.reorder_ticks
    return ep.max_tick >= needed


def _segment(frame: FrameState, config: SyncConfig) -> int:
    return int(np.floor(frame.coarse_tick)) // config.segment_ticks


def post_phases(ep: EpochState, frames: list[FrameState], config: SyncConfig) -> F64:
    """Each frame's host time on the line of the segment its host time points at, in ticks
    past its raw GAP8 tick (≈ reference phase − offset)."""
    lines = {}
    out = np.empty(len(frames), dtype=np.float64)
    s, w = config.segment_ticks, config.window_ticks
    for i, frame in enumerate(frames):
        k = _segment(frame, config)
        if k not in lines:
            a = int(np.searchsorted(ep.tick, k * s - w, "left"))
            z = int(np.searchsorted(ep.tick, (k + 1) * s + w, "left"))
            empty = np.zeros(0, dtype=np.int64)
            lines[k] = window_line(
                SegmentInput(
                    core_lo_tick=k * s,
                    core_hi_tick=(k + 1) * s,
                    tick=ep.tick[a:z],
                    host_ns=ep.host[a:z] - ep.first_host_ns,
                    block=ep.block[a:z],
                    block_period_ns=(),
                    frame_tick=empty,
                    frame_host_ns=empty,
                    frame_late_read=None,
                    anchor_host_ns=None,
                    previous_line=None,
                    time_scale=config.time_scale,
                    nominal_tick_ns=config.nominal_tick_ns,
                    consistency_ticks=config.consistency_ticks,
                    max_drift_ppm=config.max_drift_ppm,
                )
            )
        line = lines[k]
        host = float(frame.host_ns - ep.first_host_ns)
        out[i] = (host - line.intercept_ns) / line.slope_ns - frame.tick
    return out


def decide(ep: EpochState, reference: F64, config: SyncConfig) -> OffsetDecision:
    """The epoch's offset from the reference phases and its first frames."""
    frames = offset_frames(ep, config)
    post = phase_stats(post_phases(ep, frames, config))
    return decide_offset(phase_stats(reference), post, config.offset)
