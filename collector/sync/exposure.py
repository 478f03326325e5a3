"""Pure. Each frame's exposure reconstructed from image brightness by replaying the camera's AE loop
(log exposure up to one constant, anchored at the calibration window's median = 8 ms)."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

F64 = NDArray[np.float64]

HIMAX_GAMMA = 1.8  # HM01B0 response v = 255·x^(1/1.8) (the AI-deck's default sensor setup)


@dataclass(frozen=True, slots=True)
class AeModel:
    """The camera's auto-exposure loop (GAP8 firmware defaults) and the exposure bounds."""

    target: float = 0.40  # mean linear intensity the AE aims for
    rate: float = 0.35  # fraction of the log error corrected per frame
    leak_frames: float = 3000.0  # the reconstruction forgets errors over ~5 min at 10 frame/s
    max_fill_frames: int = 10  # missing frames beyond this (a stall) are not bridged
    typical_ns: int = 8_000_000  # median exposure assumed over the calibration window
    min_ns: int = 500_000
    max_ns: int = 30_000_000


def linear_mean(gray: NDArray[np.uint8], gamma: float = HIMAX_GAMMA) -> float:
    """Mean linear intensity in [0, 1] of an 8-bit image (NaN for an empty one).

    >>> round(linear_mean(np.full((2, 2), 255, dtype=np.uint8)), 3)
    1.0
    """
    img = np.asarray(gray, dtype=np.uint8)
    if img.size == 0:
        return math.nan
    lut = (np.arange(256, dtype=np.float64) / 255.0) ** gamma
    counts = np.bincount(img.reshape(-1), minlength=256)
    return float(counts @ lut) / img.size


class ExposureTracker:
    """Causal log-exposure (relative, natural log) of each frame from its predecessors' means.

    ``push(tick, mean)`` in arrival order returns the frame's relative log exposure ``h``; the
    exposure is ``typical · exp(h − median h of the calibration window)``, clipped to the bounds.
    Frames the camera took but the host never got (drops: a tick step of two or more frame
    intervals, the interval being the median of the last 15 steps) repeat the last step.
    """

    __slots__ = ("_h", "_last_step", "_last_tick", "_model", "_steps")

    def __init__(self, model: AeModel) -> None:
        self._model = model
        self._h = 0.0  # log exposure of the next frame (relative)
        self._last_tick: int | None = None
        self._last_step = 0.0
        self._steps: list[int] = []  # recent tick steps between consecutive frames

    def push(self, tick: int, mean_linear: float) -> float:
        m = self._model
        keep = 1.0 - 1.0 / m.leak_frames
        if tick > 0 and self._last_tick is not None and tick > self._last_tick:
            step = tick - self._last_tick
            if len(self._steps) >= 5:
                interval = float(np.median(self._steps))
                missing = round(step / interval) - 1
                if 0 < missing <= m.max_fill_frames:  # (beyond: a stall, nothing to bridge)
                    for _ in range(missing):  # the AE ran on the frames we did not get
                        self._h = keep * self._h + self._last_step
                if missing == 0:
                    self._steps = [*self._steps[-14:], step]
            else:
                self._steps.append(step)
        if tick > 0:
            self._last_tick = tick
        h = self._h
        if math.isfinite(mean_linear) and mean_linear > 0:
            self._last_step = m.rate * (math.log(m.target) - math.log(max(mean_linear, 1e-3)))
        self._h = keep * self._h + self._last_step
        return h


def anchor_offset(h: F64, model: AeModel) -> float:
    """The constant that puts the window's median exposure at ``model.typical_ns`` (log ns)."""
    v = np.asarray(h, dtype=np.float64)
    v = v[np.isfinite(v)]
    base = math.log(model.typical_ns)
    return base - float(np.median(v)) if v.size else base


def exposure_ns(h: float, offset: float, model: AeModel) -> float:
    """Exposure duration of a frame with relative log exposure ``h`` (device ns)."""
    if not math.isfinite(h):
        return float(model.typical_ns)
    return min(max(math.exp(h + offset), float(model.min_ns)), float(model.max_ns))
