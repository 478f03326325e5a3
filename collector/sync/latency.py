"""Pure. The image-tick latency from the recording: the L (ns) whose state-predicted yaw steps best
explain the measured image shifts (highest R² of a fit through the origin)."""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import StrEnum

import numpy as np
from numpy.typing import NDArray

I64 = NDArray[np.int64]
F64 = NDArray[np.float64]


class LatencySource(StrEnum):
    ESTIMATED = "estimated"  # from image motion vs yaw in this recording
    CONFIGURED = "configured"  # given by configuration (a calibrated drone)
    STREAM = "stream"  # per frame, from the measured encode + transfer span of its chunks
    PRIOR = "prior"  # neither image motion nor stream spans usable: the configured prior


@dataclass(frozen=True, slots=True)
class LatencyEstimate:
    latency_ns: int
    source: LatencySource
    r2: float  # fit quality at the chosen latency (NaN when not estimated)
    pairs: int  # frame pairs that entered the fit
    gain_px_per_deg: float  # image shift per degree of yaw (NaN when not estimated)
    ci_low_ns: float = math.nan  # ~95 % interval (2 sigma from the Fisher information)
    ci_high_ns: float = math.nan


def estimate_latency(
    prev_latch_ns: F64,
    latch_ns: F64,
    shift_px: F64,
    yaw_t_ns: F64,
    yaw_deg: F64,
    *,
    max_latency_ns: int,
    step_ns: int,
    prior_ns: int,
    min_pairs: int,
    min_r2: float,
    max_ci_ns: float = math.inf,
) -> LatencyEstimate:
    """Latency that best aligns image shifts of frame pairs with the yaw change between them.

    ``prev_latch_ns/latch_ns`` are the two latch times of each pair (device ns), ``shift_px`` the
    measured shift; ``yaw_t_ns/yaw_deg`` the pose stream (sorted by time).
    """
    shift = np.asarray(shift_px, dtype=np.float64)
    ok = np.isfinite(shift)
    a = np.asarray(prev_latch_ns, dtype=np.float64)[ok]
    b = np.asarray(latch_ns, dtype=np.float64)[ok]
    s = shift[ok]
    if s.size < min_pairs or np.asarray(yaw_t_ns).size < 4:
        return LatencyEstimate(prior_ns, LatencySource.PRIOR, math.nan, int(s.size), math.nan)
    t = np.asarray(yaw_t_ns, dtype=np.float64)
    psi = np.rad2deg(np.unwrap(np.deg2rad(np.asarray(yaw_deg, dtype=np.float64))))
    grid = np.arange(0, max_latency_ns + 1, step_ns, dtype=np.float64)
    # (L, pair) matrix of predicted yaw changes
    d_psi = np.interp(b[None, :] - grid[:, None], t, psi) - np.interp(
        a[None, :] - grid[:, None], t, psi
    )
    keep = np.ones(s.size, dtype=np.bool_)
    # Pass 1 on every pair; pass 2 without the pairs pass 1 explains worst (a phase correlation
    # locked onto a repeating texture, a pedestrian crossing): 3.5 sigma of the MAD.
    for _ in range(2):
        r2, sxy, sxx = _r2(d_psi[:, keep], s[keep])
        best = int(np.argmax(r2))
        gain = float(sxy[best] / sxx[best]) if sxx[best] > 0 else 0.0
        resid = s - gain * d_psi[best]
        mad = float(np.median(np.abs(resid[keep] - np.median(resid[keep]))))
        keep = np.abs(resid) <= max(3.5 * 1.4826 * mad, 0.5)
        if int(keep.sum()) < min_pairs:
            break
    r2, sxy, sxx = _r2(d_psi[:, keep], s[keep])
    best = int(np.argmax(r2))
    n = int(keep.sum())
    # 2-sigma interval from the Fisher information: the shift of a pair moves with L by
    # gain·Δω (yaw-rate change between the two exposures), so smooth turns carry little timing
    # information. Worked numbers: Δω of 1.6 deg/s between frames, 0.9 px shift noise and 250
    # pairs give sigma_L ≈ 17 ms: not enough, and the prior is used.
    sigma_l = _sigma_l(d_psi[:, keep], s[keep], best, grid)
    # The same fit on differences of consecutive pairs is blind to slowly varying image motion
    # that is not yaw (translation past near walls); when the two disagree the model is wrong.
    d2, s2 = np.diff(d_psi[:, keep], axis=1), np.diff(s[keep])
    r2_2, _, _ = _r2(d2, s2)
    best2 = int(np.argmax(r2_2))
    sigma_2 = _sigma_l(d2, s2, best2, grid)
    disagree = abs(float(grid[best] - grid[best2])) > 2 * math.hypot(sigma_l, sigma_2)
    if disagree:
        sigma_l = math.inf
    ci = (float(grid[best]) - 2 * sigma_l, float(grid[best]) + 2 * sigma_l)
    if not r2[best] >= min_r2 or n < min_pairs or ci[1] - ci[0] > max_ci_ns:
        # too little turning to pin it down: the prior, with what the data could say
        return LatencyEstimate(prior_ns, LatencySource.PRIOR, float(r2[best]), n, math.nan, *ci)
    offset = 0.0
    if 0 < best < grid.size - 1:
        left, mid, right = r2[best - 1], r2[best], r2[best + 1]
        denom = left - 2 * mid + right
        if denom < 0:
            offset = 0.5 * (left - right) / denom
    latency = float(grid[best] + offset * step_ns)
    gain = float(sxy[best] / sxx[best]) if sxx[best] > 0 else math.nan
    return LatencyEstimate(round(latency), LatencySource.ESTIMATED, float(r2[best]), n, gain, *ci)


def _sigma_l(d_psi: F64, s: F64, best: int, grid: F64) -> float:
    """1-sigma of the latency at grid index ``best`` (Fisher information of the LS fit)."""
    sxx = float(d_psi[best] @ d_psi[best])
    if sxx <= 0 or s.size < 3:
        return math.inf
    gain = float(d_psi[best] @ s) / sxx
    lo, hi = max(best - 1, 0), min(best + 1, grid.size - 1)
    slope = (d_psi[hi] - d_psi[lo]) / max(float(grid[hi] - grid[lo]), 1.0)
    resid = s - gain * d_psi[best]
    noise = float(resid @ resid) / (s.size - 1)
    info = gain**2 * float(slope @ slope) / max(noise, 1e-12)
    return 1.0 / math.sqrt(info) if info > 0 else math.inf


def _r2(d_psi: F64, s: F64) -> tuple[F64, F64, F64]:
    """R² of the fit through the origin ``s ≈ g·d_psi`` for every row (candidate latency)."""
    sxy = d_psi @ s
    sxx = np.einsum("ij,ij->i", d_psi, d_psi)
    syy = float(s @ s)
    with np.errstate(divide="ignore", invalid="ignore"):
        r2 = np.where((sxx > 0) & (syy > 0), sxy * sxy / (sxx * syy), 0.0)
    return r2, sxy, sxx


@dataclass(frozen=True, slots=True)
class StreamLine:
    """Encode span of a frame's chunks against its entropy size: ``span ≈ a + b · bytes``."""

    intercept_ns: float
    slope_ns_per_byte: float
    frames: int  # frames that entered the fit (after rejection)


def fit_stream_line(
    entropy_bytes: F64, span_ns: F64, *, min_frames: int, rejections: int = 3, k_sigma: float = 3.5
) -> StreamLine | None:
    """Robust line through the measured (first chunk → latch) spans, or None when unusable.

    Host scheduling delays a few spans by up to ~15 ms (the first chunk read late, merged with
    the next ones); a least-squares line with ``rejections`` passes of ``k_sigma``·MAD rejection
    ignores them, and one line per recording averages the per-frame chunk quantisation out.
    """
    ok = np.isfinite(entropy_bytes) & np.isfinite(span_ns)
    x, y = entropy_bytes[ok], span_ns[ok]
    if x.size < min_frames or np.ptp(x) <= 0:
        return None
    design = np.stack([np.ones_like(x), x], axis=1)
    keep = np.ones(x.size, dtype=np.bool_)
    coef: F64 = np.zeros(2)
    for _ in range(rejections + 1):
        if int(keep.sum()) < min_frames or np.ptp(x[keep]) <= 0:
            return None
        coef = np.asarray(np.linalg.lstsq(design[keep], y[keep], rcond=None)[0], np.float64)
        resid = y - design @ coef
        med = float(np.median(resid[keep]))
        mad = 1.4826 * float(np.median(np.abs(resid[keep] - med)))
        if mad <= 0:
            break
        keep = np.abs(resid - med) <= k_sigma * mad
    if not coef[1] > 0:
        return None  # the span does not grow with the frame: not the GAP8's chunk timing
    return StreamLine(float(coef[0]), float(coef[1]), int(keep.sum()))
