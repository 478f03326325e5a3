"""Pure. Sync without a GPIO tick (CPX): frames matched to states on a fitted host↔STM32 clock.
Per STM32 epoch a robust line host = a + b·(tick·P) through the least-delayed log arrivals;
device ns = time scale·(host − a); mid-exposure from the streamer's back-to-back loop."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from collector.sync.clock import EpochTracker
from collector.sync.exposure import ExposureTracker, anchor_offset, exposure_ns
from collector.sync.match import SyncMatch, interpolate_at, match_nearest
from collector.sync.model import (
    CTRL_YAW_VAR,
    POSE_VARS,
    RANGE_VAR,
    STATUS_VAR,
    YAW_CMD_VAR,
    FrameTable,
    StateTable,
    SyncConfig,
)
from schemas.wire import LOG_TICK_MODULUS

F64 = NDArray[np.float64]
I64 = NDArray[np.int64]
METHOD = "host_clock"
ENVELOPE_BIN_NS = 500_000_000  # device ns per lower-envelope bin of the clock fit
MIN_PAIRS = 20  # back-to-back frame pairs needed to fit the image latency
MAX_PAIR_GAP_NS = 500_000_000  # host ns: a longer silence between two frames is no pair
EXPOSURE_SIGMA_NS = 500_000  # half-exposure error of the brightness reconstruction (device ns)


@dataclass(frozen=True, slots=True)
class Line:
    """``y = intercept + slope·x`` and the robust σ of its residuals."""

    intercept: float
    slope: float
    sigma: float

    def at(self, x: F64) -> F64:
        return self.intercept + self.slope * x


def robust_line(x: F64, y: F64, passes: int = 3) -> Line | None:
    """Least squares with 3.5σ-MAD rejection; None below 3 points."""
    keep = np.isfinite(x) & np.isfinite(y)
    line = None
    for _ in range(passes):
        if int(keep.sum()) < 3:
            return line
        xs, ys = x[keep], y[keep]
        if float(np.ptp(xs)) > 0:
            slope, intercept = np.polyfit(xs - xs.mean(), ys, 1)
            intercept -= slope * xs.mean()
        else:
            slope, intercept = 0.0, float(np.median(ys))
        resid = y - (intercept + slope * x)
        sigma = 1.4826 * float(np.median(np.abs(resid[keep] - np.median(resid[keep]))))
        line = Line(float(intercept), float(slope), sigma)
        keep = keep & (np.abs(resid) <= max(3.5 * sigma, 1.0))
    return line


@dataclass(frozen=True, slots=True)
class _Epoch:
    """One STM32 epoch: its clock line (host ns on device ns) and placed samples per block."""

    index: int
    line: Line
    first_host_ns: int
    last_host_ns: int
    placed: dict[int, tuple[I64, I64, NDArray[np.intp]]]  # block -> device ns, tick, row


def _epochs(states: Sequence[StateTable], config: SyncConfig) -> list[_Epoch]:
    """Unwrap every sample's tick (the one epoch rule), fit each epoch's line, place samples:
    a sample happened in its tick, so a host time past the tick's end on the line is cut there."""
    rows = [
        (int(h), b, i, int(t))
        for b, s in enumerate(states)
        for i, (t, h) in enumerate(zip(s.tick_raw.tolist(), s.host_ns.tolist(), strict=True))
    ]
    rows.sort()
    tracker = EpochTracker(config.epoch_rule(LOG_TICK_MODULUS))
    by_epoch: dict[int, list[tuple[int, int, int, int]]] = {}
    for arrival, b, i, raw in rows:
        unwrapped, epoch, accepted = tracker.push(raw, arrival)
        if accepted and raw > 0:
            by_epoch.setdefault(epoch, []).append((arrival, b, i, unwrapped))
    period = float(config.nominal_tick_ns)
    out = []
    for index, found in sorted(by_epoch.items()):
        arr = np.asarray(found, dtype=np.int64)
        host: I64 = arr[:, 0]
        block: I64 = arr[:, 1]
        row: I64 = arr[:, 2]
        tick: I64 = arr[:, 3]
        dev = tick.astype(np.float64) * period
        line = _envelope_line(dev, host.astype(np.float64), config.time_scale)
        if line is None:
            continue
        # arrivals are only delayed: one after the end of its tick on the line is late
        t_host = np.minimum(host.astype(np.float64), line.at(dev + period))
        t_dev = np.rint((t_host - line.intercept) * config.time_scale).astype(np.int64)
        placed = {}
        for b in range(len(states)):
            sel = np.flatnonzero(block == b)
            order = sel[np.argsort(t_dev[sel], kind="stable")]
            placed[b] = (t_dev[order], tick[order], row[order].astype(np.intp))
        out.append(_Epoch(index, line, int(host.min()), int(host.max()), placed))
    return out


def _envelope_line(dev: F64, host: F64, time_scale: float) -> Line | None:
    """The line through the least-delayed arrival of each bin (arrivals are only delayed)."""
    nominal = 1.0 / time_scale
    offset = host - nominal * dev
    bins = np.floor(dev / ENVELOPE_BIN_NS).astype(np.int64)
    xs, ys = [], []
    for k in np.unique(bins):
        sel = np.flatnonzero(bins == k)
        best = sel[int(np.argmin(offset[sel]))]
        xs.append(dev[best])
        ys.append(host[best])
    line = robust_line(np.asarray(xs), np.asarray(ys))
    if line is None or not 0.99 * nominal < line.slope < 1.01 * nominal:
        return None  # a rate beyond ±1 %: not this clock
    resid = host - line.at(dev)  # how late the arrivals are: σ of the placement
    spread = 1.4826 * float(np.median(np.abs(resid - np.median(resid))))
    return Line(line.intercept, line.slope, spread)


@dataclass(frozen=True, slots=True)
class FrameTiming:
    """Each frame's estimated mid-exposure (host ns, NaN: unknown) and its σ (host ns)."""

    t_host: F64
    sigma: F64
    latency: Line | None  # first byte − previous frame's end − exposure, against JPEG bytes


def frame_timing(frames: FrameTable, config: SyncConfig) -> FrameTiming:
    """Mid-exposure of each frame. The streamer captures again as soon as a frame is sent, so
    ``first byte(k+1) − last byte(k) = exposure + readout + encode(bytes)``: a robust line in
    the JPEG size gives the latency; each frame takes the less delayed of ``last byte(k) +
    exposure/2`` and ``first byte − line(size) − exposure/2``."""
    n = frames.seq.size
    scale = config.time_scale
    first = frames.first_byte_ns if frames.first_byte_ns is not None else np.full(n, -1)
    size = (frames.size_bytes if frames.size_bytes is not None else np.zeros(n)).astype(float)
    means = frames.mean_linear if frames.mean_linear is not None else np.full(n, math.nan)
    expo = _exposures(frames.seq, means, frames.ok, config) / scale
    recv = frames.host_ns.astype(np.float64)
    first_f = np.where(first >= 0, first, np.nan).astype(np.float64)
    gap = np.full(n, np.nan)
    gap[1:] = first_f[1:] - recv[:-1]
    pair = frames.ok & np.isfinite(gap) & (gap > 0) & (gap < MAX_PAIR_GAP_NS)
    latency = None
    if int(pair.sum()) >= MIN_PAIRS:
        latency = robust_line(size[pair], (gap - expo)[pair])
    t_host = np.full(n, np.nan)
    sigma = np.full(n, np.nan)
    if latency is None:
        return FrameTiming(t_host, sigma, None)
    from_first = first_f - latency.at(size) - expo / 2
    from_prev = np.full(n, np.nan)
    from_prev[1:] = recv[:-1] + expo[1:] / 2
    from_prev = np.where(pair, from_prev, np.nan)
    both = np.isfinite(from_first) & np.isfinite(from_prev)
    t_host = np.where(both, np.fmin(from_first, from_prev), from_first)
    one = latency.sigma  # σ of a gap: two host arrivals
    sigma = np.where(both, one / math.sqrt(2), one)
    return FrameTiming(t_host, sigma, latency)


def _exposures(seq: I64, means: F64, ok: NDArray[np.bool_], config: SyncConfig) -> F64:
    """Exposure (device ns) of each frame from image brightness, or the configured one."""
    if config.exposure_ns is not None:
        return np.full(seq.size, float(config.exposure_ns))
    tracker = ExposureTracker(config.ae)
    h = np.asarray(
        [tracker.push(int(s) + 1, float(m)) for s, m in zip(seq, means, strict=True)], dtype=float
    )
    offset = anchor_offset(h[ok] if ok.any() else h, config.ae)
    return np.asarray([exposure_ns(float(v), offset, config.ae) for v in h], dtype=float)


@dataclass(frozen=True, slots=True)
class HostClockResult:
    """The matches and what the ``sync`` metadata record says about them."""

    matches: list[SyncMatch]
    metadata: dict[str, str]


def synchronise_host_clock(
    frames: FrameTable, states: Sequence[StateTable], config: SyncConfig
) -> HostClockResult:
    """Match every frame to the state at its estimated exposure (``host_clock`` method)."""
    var_block = {v: (b, v) for b, s in reversed(list(enumerate(states))) for v in s.spec.variables}
    primary = var_block[RANGE_VAR][0] if RANGE_VAR in var_block else -1
    epochs = _epochs(states, config)
    timing = frame_timing(frames, config)
    matches: list[SyncMatch] = []
    for j in range(frames.seq.size):
        matches.append(_match_one(j, frames, timing, epochs, states, var_block, primary, config))
    uncert = np.asarray([m.uncertainty_ns for m in matches if m.matched], dtype=float)
    meta = {
        "method": METHOD,
        "matched": str(sum(m.matched for m in matches)),
        "frames": str(len(matches)),
        "epochs": str(len(epochs)),
        "uncertainty_p50_ms": f"{np.median(uncert) / 1e6:.2f}" if uncert.size else "nan",
        "uncertainty_p99_ms": f"{np.percentile(uncert, 99) / 1e6:.2f}" if uncert.size else "nan",
    }
    if timing.latency is not None and frames.size_bytes is not None and frames.seq.size:
        typical = float(np.median(frames.size_bytes))
        at = float(timing.latency.at(np.asarray([typical]))[0]) * config.time_scale
        meta["readout_encode_ms"] = f"{at / 1e6:.2f} at {typical:.0f} B"
        meta["encode_per_kb_ms"] = f"{timing.latency.slope * 1e3 * config.time_scale / 1e6:.3f}"
        meta["frame_jitter_ms"] = f"{timing.latency.sigma * config.time_scale / 1e6:.2f}"
    for ep in epochs:
        meta[f"clock_epoch_{ep.index}"] = (
            f"rate {ep.line.slope * config.time_scale:.6f}, arrival spread "
            f"{ep.line.sigma * config.time_scale / 1e6:.2f} ms"
        )
    return HostClockResult(matches, meta)


def _match_one(
    j: int,
    frames: FrameTable,
    timing: FrameTiming,
    epochs: Sequence[_Epoch],
    states: Sequence[StateTable],
    var_block: dict[str, tuple[int, str]],
    primary: int,
    config: SyncConfig,
) -> SyncMatch:
    seq, host = int(frames.seq[j]), int(frames.host_ns[j])
    t = float(timing.t_host[j])

    def unmatched(reason: str, t_dev: int = 0, epoch: int | None = None) -> SyncMatch:
        return SyncMatch(
            seq, -1, 0, False, t_dev, host, state_epoch=epoch, reason=reason, method=METHOD
        )

    if not frames.ok[j]:
        return unmatched("frame not decoded")
    if not math.isfinite(t):
        return unmatched("image latency unknown (too few back-to-back frames to fit it)")
    ep = next((e for e in reversed(epochs) if e.first_host_ns <= t), None)
    if ep is None or primary < 0:
        return unmatched("before the state log")
    t_dev = round((t - ep.line.intercept) * config.time_scale)  # device ns since tick 0
    query = np.asarray([t_dev], dtype=np.int64)
    gap = config.max_gap_ns
    t_p, tick_p, row_p = ep.placed[primary]
    idx = int(match_nearest(query, t_p, gap)[0])
    if idx < 0:
        return unmatched(f"no state within {gap / 1e6:g} ms", t_dev, ep.index)

    def nearest(var: str) -> float:
        return float(states[primary].values[var][row_p[idx]]) if var in var_block else math.nan

    def interp(var: str) -> float | None:
        if var not in var_block:
            return None
        b = var_block[var][0]
        t_b, _, row_b = ep.placed[b]
        value = interpolate_at(
            query, t_b, states[b].values[var][row_b], gap, angle_deg=var == POSE_VARS[3]
        )[0]
        return float(value) if math.isfinite(value) else None

    scale = config.time_scale
    sigma_dev = math.hypot(
        float(timing.sigma[j]) * scale,
        min(ep.line.sigma * scale, config.nominal_tick_ns / math.sqrt(12)),
        EXPOSURE_SIGMA_NS,
    )
    t_state = int(t_p[idx])
    rng, status = nearest(RANGE_VAR), nearest(STATUS_VAR)
    return SyncMatch(
        frame_seq=seq,
        frame_tick=-1,
        epoch=0,
        matched=True,
        t_exposure_ns=t_dev,
        host_receive_ns=host,
        t_state_ns=t_state,
        residual_ns=t_state - t_dev,
        state_tick=int(tick_p[idx]),
        range_mm=round(rng) if math.isfinite(rng) else None,
        range_status=round(status) if math.isfinite(status) else None,
        yaw_rate_cmd_dps=interp(YAW_CMD_VAR),
        controller_yaw_rate_dps=interp(CTRL_YAW_VAR),
        x_m=interp(POSE_VARS[0]),
        y_m=interp(POSE_VARS[1]),
        z_m=interp(POSE_VARS[2]),
        yaw_deg=interp(POSE_VARS[3]),
        state_epoch=ep.index,
        method=METHOD,
        uncertainty_ns=round(sigma_dev),
    )
