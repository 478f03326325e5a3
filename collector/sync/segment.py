"""Pure. One segment of the clock model: ticks fitted to host time over a bounded window of
messages, every message placed; the window is what an online matcher waits for."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from collector.sync.clock import (
    ClockLine,
    envelope_line,
    fit_plausible_line,
    norm_cdf,
    placement_stats,
    refine_schedule,
    truncated_normal_mean,
)

I64 = NDArray[np.int64]
F64 = NDArray[np.float64]


@dataclass(frozen=True, slots=True)
class SegmentInput:
    """The window of one segment (samples sorted by tick, host, block; frames by tick)."""

    core_lo_tick: int
    core_hi_tick: int  # exclusive
    tick: I64
    host_ns: I64
    block: I64  # index into block_period_ns
    block_period_ns: tuple[int, ...]
    frame_tick: I64
    frame_host_ns: I64
    frame_late_read: NDArray[np.bool_] | None  # frames the host read late: tick middle
    anchor_host_ns: float | None  # host time of tick 0 of the epoch; None: this segment sets it
    previous_line: ClockLine | None
    time_scale: float  # device ns per host ns
    nominal_tick_ns: int
    consistency_ticks: int  # a frame's host time this far before or after its tick: inconsistent
    max_late_ticks: int = 100  # ...unless it is late by at most this (a stalled host)
    max_drift_ppm: float = 10_000.0  # a fitted tick rate further from nominal is not believed
    frame_late_fraction: float = 0.0  # prior share of frames read late by a busy host


def _place(lo: F64, hi: F64, mu: F64, sigma: float) -> F64:
    """Truncated-normal placement, except for arrivals more than two ticks (and 4 sigma) late:
    a delay that long (a stalled host) says nothing about where in its tick the message was, so
    the middle. (A little late still points at the end of the tick: delays are mostly short.)"""
    t = truncated_normal_mean(lo, hi, mu, sigma)
    stalled = mu - hi > 4 * sigma + 2 * (hi - lo)
    return np.where(stalled, (lo + hi) / 2, t)


LATE_SPAN_NS = 100e6  # a badly delayed arrival is late by anything up to ~100 ms


def _place_mixture(lo: F64, hi: F64, mu: F64, sigma: float, late_fraction: float) -> F64:
    """Placement under host delays that are mostly Gaussian jitter and sometimes a late read.

    A fraction ``late_fraction`` of arrivals is late by anything up to ``LATE_SPAN_NS`` (the
    reading thread was descheduled on a loaded host); those say only "before my host time", so
    the tick's middle. The posterior mean weighs the truncated-normal mean against the middle by
    the two explanations' likelihoods. Worked numbers: σ = 1 ms, 5 % late reads: an arrival
    2.4 ms past the end of its tick is as likely jitter as a late read.
    """
    t = truncated_normal_mean(lo, hi, mu, sigma)
    if not late_fraction > 0 or not math.isfinite(sigma):
        return _place(lo, hi, mu, sigma)
    s = max(sigma, 1.0)
    width = np.maximum(hi - lo, 1.0)
    mass = norm_cdf((hi - mu) / s) - norm_cdf((lo - mu) / s)
    like_jitter = (1.0 - late_fraction) * mass / width
    like_late = np.where(mu >= lo, late_fraction / LATE_SPAN_NS, 0.0)
    with np.errstate(divide="ignore", invalid="ignore"):
        w = np.where(like_jitter + like_late > 0, like_jitter / (like_jitter + like_late), 1.0)
    out: F64 = w * t + (1.0 - w) * (lo + hi) / 2
    return out


@dataclass(frozen=True, slots=True)
class SegmentResult:
    line: ClockLine
    anchor_host_ns: float
    period_ns: float  # device ns per tick in this segment
    sample_jitter_ns: float
    frame_jitter_ns: float
    core_samples: NDArray[np.bool_]  # mask over the window's samples
    sample_t_ns: F64  # device ns of the core samples
    snapped: NDArray[np.bool_]  # core samples placed on their block's log schedule
    core_frames: NDArray[np.bool_]  # mask over the window's frames
    frame_latch_ns: F64  # device ns of the core frames' latch
    frame_consistent: NDArray[np.bool_]  # core frames whose host time agrees with their tick


def window_line(inp: SegmentInput) -> ClockLine:
    """The segment's tick→host line (the previous one if the window is nearly empty)."""
    nominal = inp.nominal_tick_ns / inp.time_scale
    if inp.tick.size < 8 and inp.previous_line is not None:
        return inp.previous_line
    line = fit_plausible_line(
        inp.tick,
        inp.host_ns,
        nominal_slope_ns=nominal,
        max_drift_ppm=inp.max_drift_ppm,
        previous=inp.previous_line,
    )
    return envelope_line(inp.tick, inp.host_ns, line)


def place_segment(inp: SegmentInput) -> SegmentResult:
    """Fit the window, then place the core samples and frames on the device clock."""
    k = inp.time_scale
    line = window_line(inp)
    anchor = line.intercept_ns if inp.anchor_host_ns is None else inp.anchor_host_ns
    period = line.slope_ns * k

    def device(tick: F64) -> F64:
        return k * (line.intercept_ns + line.slope_ns * tick - anchor)

    tick = inp.tick.astype(np.float64)
    lo = device(tick)
    hi = device(tick + 1.0)
    mu = k * (inp.host_ns.astype(np.float64) - anchor) + period / 2
    stats = placement_stats(mu - lo, period)
    coarse = _place(lo, hi, mu - stats.offset_ns, stats.jitter_ns)
    placed = coarse.copy()
    snapped = np.zeros(tick.size, dtype=np.bool_)
    for b, block_period in enumerate(inp.block_period_ns):
        idx = np.flatnonzero(inp.block == b)
        if idx.size == 0:
            continue
        order = idx[np.argsort(coarse[idx], kind="stable")]
        t_b, ok_b = refine_schedule(
            coarse[order], lo[order], hi[order], float(block_period), stats.jitter_ns
        )
        placed[order] = t_b
        snapped[order] = ok_b
    core = (inp.tick >= inp.core_lo_tick) & (inp.tick < inp.core_hi_tick)

    f_tick = inp.frame_tick.astype(np.float64)
    f_lo = device(f_tick)
    f_hi = device(f_tick + 1.0)
    f_mu = k * (inp.frame_host_ns.astype(np.float64) - anchor) + period / 2
    f_u = f_mu - f_lo
    late = f_u - period / 2
    late_read = (
        np.zeros(f_tick.size, dtype=np.bool_)
        if inp.frame_late_read is None
        else np.asarray(inp.frame_late_read, dtype=np.bool_)
    )
    near = np.abs(late) <= inp.consistency_ticks * max(period, 1.0)
    consistent = near | ((late > 0) & (late <= inp.max_late_ticks * max(period, 1.0)))
    f_stats = placement_stats(f_u[near & ~late_read], period)
    offset = f_stats.offset_ns if math.isfinite(f_stats.jitter_ns) else 0.0
    latch = _place_mixture(f_lo, f_hi, f_mu - offset, f_stats.jitter_ns, inp.frame_late_fraction)
    latch = np.where(late_read, (f_lo + f_hi) / 2, latch)
    f_core = (inp.frame_tick >= inp.core_lo_tick) & (inp.frame_tick < inp.core_hi_tick)
    return SegmentResult(
        line=line,
        anchor_host_ns=anchor,
        period_ns=period,
        sample_jitter_ns=stats.jitter_ns,
        frame_jitter_ns=f_stats.jitter_ns,
        core_samples=core,
        sample_t_ns=placed[core],
        snapped=snapped[core],
        core_frames=f_core,
        frame_latch_ns=latch[f_core],
        frame_consistent=consistent[f_core],
    )
