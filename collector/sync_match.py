"""Pure. Vectorised matching of image times to state times, and the ``/sync/match`` message.

``match_nearest`` is the O((N + M) log M) replacement of the anchor's per-image
``argmin |state_tick − image_tick|`` (pulp-dronet ``dataset_post_processing.py``): one
``searchsorted`` over the sorted state times, the nearer neighbour, and a maximum gap beyond which
the frame is flagged unmatched (-1) instead of silently taking a far-away state.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

I64 = NDArray[np.int64]
F64 = NDArray[np.float64]


def match_nearest(query_ns: I64, sorted_ns: I64, max_gap_ns: int) -> I64:
    """Index into ``sorted_ns`` of the nearest state for each query, -1 if none within the gap.

    Ties go to the earlier state (as ``argmin`` would). ``sorted_ns`` must be non-decreasing.
    >>> match_nearest(np.array([5, 14, 100]), np.array([0, 10, 20]), 6).tolist()
    [0, 1, -1]
    """
    q = np.asarray(query_ns, dtype=np.int64)
    s = np.asarray(sorted_ns, dtype=np.int64)
    if s.size == 0:
        return np.full(q.shape, -1, dtype=np.int64)
    right = np.searchsorted(s, q, side="left")
    left = np.clip(right - 1, 0, s.size - 1)
    right_c = np.clip(right, 0, s.size - 1)
    d_left = np.abs(q - s[left])
    d_right = np.abs(s[right_c] - q)
    best = np.where(d_right < d_left, right_c, left)
    best = np.searchsorted(s, s[best], side="left")  # the first of equal times, as argmin
    dist = np.minimum(d_left, d_right)
    return np.where(dist <= max_gap_ns, best, -1).astype(np.int64)


def interpolate_at(
    query_ns: I64, sorted_ns: I64, values: F64, max_gap_ns: int, *, angle_deg: bool = False
) -> F64:
    """Linear interpolation of a continuous value between the bracketing states.

    Both neighbours within ``max_gap_ns``: interpolated; only one: its value; none: NaN.
    ``angle_deg`` unwraps degrees first (yaw crosses ±180°) and wraps the result back.
    """
    q = np.asarray(query_ns, dtype=np.int64)
    s = np.asarray(sorted_ns, dtype=np.int64)
    v = np.asarray(values, dtype=np.float64)
    out = np.full(q.shape, np.nan, dtype=np.float64)
    if s.size == 0:
        return out
    if angle_deg:
        v = np.rad2deg(np.unwrap(np.deg2rad(v)))
    hi = np.searchsorted(s, q, side="left")
    lo = hi - 1
    lo_ok = (lo >= 0) & (q - s[np.clip(lo, 0, s.size - 1)] <= max_gap_ns)
    hi_ok = (hi < s.size) & (s[np.clip(hi, 0, s.size - 1)] - q <= max_gap_ns)
    exact = (hi < s.size) & (s[np.clip(hi, 0, s.size - 1)] == q)
    lo_c = np.clip(lo, 0, s.size - 1)
    hi_c = np.clip(hi, 0, s.size - 1)
    span = (s[hi_c] - s[lo_c]).astype(np.float64)
    with np.errstate(divide="ignore", invalid="ignore"):
        frac = np.where(span > 0, (q - s[lo_c]) / span, 0.0)
    both = lo_ok & hi_ok
    out = np.where(both, v[lo_c] + frac * (v[hi_c] - v[lo_c]), out)
    out = np.where(~both & lo_ok, v[lo_c], out)
    out = np.where(~both & hi_ok, v[hi_c], out)
    out = np.where(exact, v[hi_c], out)
    if angle_deg:
        out = (out + 180.0) % 360.0 - 180.0
    return out


@dataclass(frozen=True, slots=True)
class SyncMatch:
    """One ``/sync/match`` message (``schemas/json/SyncMatch.json``); None = unmatched."""

    frame_seq: int
    frame_tick: int
    epoch: int
    matched: bool
    t_exposure_ns: int  # estimated exposure, device ns since tick 0 of the epoch
    host_receive_ns: int
    t_state_ns: int | None = None
    residual_ns: int | None = None  # t_state_ns - t_exposure_ns
    state_tick: int | None = None
    range_mm: int | None = None
    range_status: int | None = None
    yaw_rate_cmd_dps: float | None = None
    controller_yaw_rate_dps: float | None = None
    x_m: float | None = None
    y_m: float | None = None
    z_m: float | None = None
    yaw_deg: float | None = None

    def to_json(self) -> dict[str, Any]:
        """The message as a JSON object (every schema property present, nulls included)."""
        return {name: getattr(self, name) for name in self.__slots__}

    @classmethod
    def from_json(cls, obj: dict[str, Any]) -> SyncMatch:
        fields: dict[str, Any] = {name: obj.get(name) for name in cls.__slots__}
        return cls(**fields)
