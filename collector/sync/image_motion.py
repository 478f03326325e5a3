"""Pure. Horizontal image motion between consecutive frames, the camera side of latency estimation.

A yaw rotation moves the whole image sideways (≈ 3.7 px per degree for the AI-deck's ~87° wide
324-px image); forward flight expands it symmetrically and mostly cancels in the mean. We reduce a
frame to its column profile (mean of the horizontal gradient's magnitude per column, so lighting
changes and auto-exposure steps matter little) and find the shift between two profiles by 1-D phase
correlation with a parabolic sub-pixel peak.
"""

from __future__ import annotations

import cv2
import numpy as np
from numpy.typing import NDArray

F64 = NDArray[np.float64]


def column_profile(gray: NDArray[np.uint8]) -> F64:
    """One number per image column: mean |∂I/∂x| over the rows (length = width).

    The differences are exact in 8 bits (``cv2.absdiff``) and averaged in float32 (OpenCV:
    ~0.03 ms CPU for 324×244 against ~0.4 ms for the same in float64 numpy; the two differ by
    < 1e-5 of a grey level).
    """
    img = np.ascontiguousarray(gray, dtype=np.uint8)
    if img.ndim != 2 or img.shape[1] < 8:
        return np.zeros(0, dtype=np.float64)
    grad = cv2.absdiff(img[:, 1:], img[:, :-1])
    profile = cv2.reduce(grad, 0, cv2.REDUCE_AVG, dtype=cv2.CV_32F).ravel().astype(np.float64)
    return np.concatenate([profile, profile[-1:]])


def profile_shift_px(previous: F64, current: F64, *, max_shift_px: float = 80.0) -> float:
    """How far ``current`` is shifted right of ``previous`` in pixels (NaN if not measurable).

    Phase correlation on Hann-windowed, mean-removed profiles; a shift larger than
    ``max_shift_px`` or a flat profile gives NaN (too fast a turn, or a blank image).
    """
    a = np.asarray(previous, dtype=np.float64)
    b = np.asarray(current, dtype=np.float64)
    if a.size != b.size or a.size < 16:
        return float("nan")
    window = np.hanning(a.size)
    a = (a - a.mean()) * window
    b = (b - b.mean()) * window
    if not (np.any(a) and np.any(b)):
        return float("nan")
    n = 2 * a.size  # zero padding: no circular wrap-around of the shift
    cross = np.fft.rfft(b, n) * np.conj(np.fft.rfft(a, n))
    cross /= np.maximum(np.abs(cross), 1e-12)
    corr = np.fft.irfft(cross, n)
    limit = int(min(max_shift_px, a.size // 2))
    lags = np.concatenate([np.arange(0, limit + 1), np.arange(-limit, 0)])
    values = corr[lags % n]
    best = int(np.argmax(values))
    lag = float(lags[best])
    if abs(lags[best]) >= limit:
        return float("nan")
    left = corr[(lags[best] - 1) % n]
    mid = corr[lags[best] % n]
    right = corr[(lags[best] + 1) % n]
    denom = left - 2 * mid + right
    if denom < 0:
        lag += 0.5 * (left - right) / denom
    return lag


def profile_shifts_px(profiles: list[F64]) -> F64:
    """Shift of each profile against the one before it; the first is NaN."""
    out = np.full(len(profiles), np.nan, dtype=np.float64)
    for i in range(1, len(profiles)):
        out[i] = profile_shift_px(profiles[i - 1], profiles[i])
    return out
