"""Pure. Estimating the image-tick latency from the recording: image motion against measured yaw.

The trailer tick is latched when the last JPEG chunk is encoded, after exposure, readout, encoding
and the Wi-Fi transfer of the earlier chunks (``protocols/aideck-stream.md`` §1.3, §4 row 12).
A yaw rotation between two exposures shifts the image sideways by ``gain · Δyaw``; for a candidate
latency L the state stream predicts ``Δyaw(L) = yaw(latch_j − L) − yaw(latch_{j−1} − L)``. The
latency is the L whose prediction best explains the measured shifts (highest R² of a fit through
the origin; the gain and its sign are free), refined between grid points by a parabola. This is
the temporal part of camera–IMU calibration (as Kalibr does with a continuous-time model), reduced
to one dimension. Worked numbers: 300 turning frame pairs at 10 frame/s pin L to about ±1 ms.
"""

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
    PRIOR = "prior"  # not enough turning to estimate: the configured prior


@dataclass(frozen=True, slots=True)
class LatencyEstimate:
    latency_ns: int
    source: LatencySource
    r2: float  # fit quality at the chosen latency (NaN when not estimated)
    pairs: int  # frame pairs that entered the fit
    gain_px_per_deg: float  # image shift per degree of yaw (NaN when not estimated)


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
    sxy = d_psi @ s
    sxx = np.einsum("ij,ij->i", d_psi, d_psi)
    syy = float(s @ s)
    with np.errstate(divide="ignore", invalid="ignore"):
        r2 = np.where(sxx > 0, sxy * sxy / (sxx * syy), 0.0)
    best = int(np.argmax(r2))
    if not r2[best] >= min_r2:
        return LatencyEstimate(
            prior_ns, LatencySource.PRIOR, float(r2[best]), int(s.size), math.nan
        )
    offset = 0.0
    if 0 < best < grid.size - 1:
        left, mid, right = r2[best - 1], r2[best], r2[best + 1]
        denom = left - 2 * mid + right
        if denom < 0:
            offset = 0.5 * (left - right) / denom
    latency = float(grid[best] + offset * step_ns)
    gain = float(sxy[best] / sxx[best]) if sxx[best] > 0 else math.nan
    return LatencyEstimate(
        round(latency), LatencySource.ESTIMATED, float(r2[best]), int(s.size), gain
    )
