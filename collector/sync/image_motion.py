"""Pure. Horizontal image motion (px) between consecutive frames: column profiles of the gradient
magnitude, shifted by 1-D phase correlation with a parabolic sub-pixel peak."""

from __future__ import annotations

import math

import cv2
import numpy as np
from numpy.typing import NDArray

from collector.sync.exposure import linear_mean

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


class ImageMotion:
    """Per decoded frame: horizontal shift against the previous decodable one (px) and the
    mean linear intensity (the auto exposure's input; NaN when the JPEG does not decode).

    ~0.5 ms CPU per 324×244 frame, was ~1 ms (the decode ~0.17 ms of it): the column profile
    is computed in 8 bits and float32 by OpenCV, the mean from OpenCV's histogram. Decoding at
    reduced size (libjpeg's DCT scaling) would save little more: the Huffman decoding, which
    every scale needs, dominates (CPU: full 0.17 ms, IMREAD_REDUCED_GRAYSCALE_2 0.15, _4 0.12).
    """

    def __init__(self) -> None:
        self._previous: F64 | None = None
        self.mean_linear = math.nan  # of the frame last given to ``shift_px``

    def shift_px(self, jpeg: bytes) -> float:
        gray = _decode(jpeg)
        self.mean_linear = math.nan if gray is None else _mean_linear(gray)
        profile = None if gray is None else column_profile(gray)
        if profile is not None and not profile.size:
            profile = None
        previous, self._previous = self._previous, profile
        if profile is None or previous is None:
            return math.nan
        return profile_shift_px(previous, profile)


# linear_mean of each grey level: its table, taken from it (one definition of the curve)
_LUT = np.asarray([linear_mean(np.full((1, 1), v, dtype=np.uint8)) for v in range(256)])


def _mean_linear(gray: NDArray[np.uint8]) -> float:
    """:func:`~collector.sync.exposure.linear_mean` through OpenCV's histogram (~0.1 ms for
    324×244 against ~0.35 ms for numpy's ``bincount``; the same counts, the same table)."""
    if gray.size == 0:
        return math.nan
    counts = cv2.calcHist([gray], [0], None, [256], [0, 256]).ravel().astype(np.float64)
    return float(counts @ _LUT) / gray.size


def _decode(jpeg: bytes) -> NDArray[np.uint8] | None:
    if not jpeg:
        return None
    try:
        gray = cv2.imdecode(np.frombuffer(jpeg, dtype=np.uint8), cv2.IMREAD_GRAYSCALE)
    except cv2.error:  # e.g. a header declaring more pixels than OpenCV allows
        return None
    if gray is None:
        return None
    return np.asarray(gray, dtype=np.uint8)
