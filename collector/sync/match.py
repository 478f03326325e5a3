"""Pure. Image times matched to state times (one ``searchsorted``, the nearer neighbour, -1 beyond
``max_gap_ns``), per epoch, and the ``/sync/match`` message."""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from collector.sync.model import (
    CTRL_YAW_VAR,
    GPIO_TICK_UNCERTAINTY_NS,
    POSE_VARS,
    RANGE_VAR,
    STATUS_VAR,
    YAW_CMD_VAR,
    EpochState,
    FrameState,
)
from schemas.json_time import time_json, with_ns_times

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
    state_epoch: int | None = None  # the STM32 epoch of state_tick, t_state_ns and t_exposure_ns
    reason: str | None = None  # why it is unmatched
    method: str | None = "gpio_tick"  # how it was matched: gpio_tick | host_clock
    uncertainty_ns: int | None = None  # estimated σ of t_exposure_ns (device ns)

    def to_json(self) -> dict[str, Any]:
        """The message as a JSON object: unknown (None) fields absent, the host time a
        ``{"sec", "nsec"}`` object (``schemas.json_time``)."""
        body: dict[str, Any] = {}
        for name in self.__slots__:
            value = getattr(self, name)
            if name == "host_receive_ns":
                body["host_receive_time"] = time_json(value)
            elif value is not None:
                body[name] = value
        return body

    @classmethod
    def from_json(cls, obj: dict[str, Any]) -> SyncMatch:
        """Either form: this one's, or that of recordings made before (nulls, integer ns)."""
        doc = with_ns_times(dict(obj))
        fields: dict[str, Any] = {name: doc.get(name) for name in cls.__slots__}
        return cls(**fields)


def block_series(ep: EpochState, block: int) -> tuple[I64, I64, I64]:
    """(device ns, tick, uid) of one block's placed samples in an epoch, sorted by time."""
    rows = sorted(ep.refined.get(block, []))
    arr = np.asarray(rows, dtype=np.int64).reshape(-1, 3)
    return arr[:, 0], arr[:, 1], arr[:, 2]


def match_epoch(
    ep: EpochState,
    frames: Sequence[FrameState],
    latency_ns: F64,
    *,
    primary_block: int,
    var_block: Mapping[str, tuple[int, int]],
    values: Mapping[int, tuple[float, ...]],
    max_gap_ns: int,
) -> list[SyncMatch]:
    """Match placed frames of ``ep`` at ``latch − latency``: nearest primary-block state within
    the gap (range, status from it), continuous values interpolated from their own blocks. A
    frame any of whose variables has no sample of its block within the gap is unmatched."""

    def column(uids: I64, var: str) -> F64:
        _, col = var_block[var]
        return np.asarray([values[u][col] for u in uids.tolist()], dtype=np.float64)

    gap = max_gap_ns
    t_e = np.rint(np.asarray([f.latch_ns for f in frames]) - latency_ns).astype(np.int64)
    t_p, tick_p, uid_p = block_series(ep, primary_block)
    idx = match_nearest(t_e, t_p, gap)
    found = idx >= 0
    near = np.where(found, idx, 0)
    series: dict[str, F64] = {}
    for var in (RANGE_VAR, STATUS_VAR):
        series[var] = column(uid_p[near], var) if t_p.size else np.full(t_e.size, np.nan)
    for var in (YAW_CMD_VAR, CTRL_YAW_VAR, *POSE_VARS):
        if var not in var_block:
            series[var] = np.full(t_e.size, np.nan)
            continue
        b, _ = var_block[var]
        t_b, _, uid_b = block_series(ep, b)
        series[var] = interpolate_at(
            t_e, t_b, column(uid_b, var), gap, angle_deg=var == POSE_VARS[3]
        )
    # a match is whole or absent: every variable a recorded block carries must have its value
    carried = (RANGE_VAR, STATUS_VAR, YAW_CMD_VAR, CTRL_YAW_VAR, *POSE_VARS)
    required = [v for v in carried if v in var_block]
    out = []
    for j, frame in enumerate(frames):
        missing = next((v for v in required if not math.isfinite(series[v][j])), None)
        if not found[j] or missing is not None:
            what = "state" if not found[j] else str(missing)
            reason = f"no {what} within {max_gap_ns / 1e6:g} ms"
            out.append(
                SyncMatch(
                    frame.seq,
                    frame.tick,
                    frame.camera_epoch,
                    False,
                    int(t_e[j]),
                    frame.host_ns,
                    state_epoch=ep.index,
                    reason=reason,
                )
            )
            continue
        t_state = int(t_p[idx[j]])
        out.append(
            SyncMatch(
                frame_seq=frame.seq,
                frame_tick=frame.tick,
                epoch=frame.camera_epoch,
                matched=True,
                t_exposure_ns=int(t_e[j]),
                host_receive_ns=frame.host_ns,
                t_state_ns=t_state,
                residual_ns=t_state - int(t_e[j]),
                state_tick=int(tick_p[idx[j]]),
                range_mm=_int_or_none(series[RANGE_VAR][j]),
                range_status=_int_or_none(series[STATUS_VAR][j]),
                yaw_rate_cmd_dps=_float_or_none(series[YAW_CMD_VAR][j]),
                controller_yaw_rate_dps=_float_or_none(series[CTRL_YAW_VAR][j]),
                x_m=_float_or_none(series[POSE_VARS[0]][j]),
                y_m=_float_or_none(series[POSE_VARS[1]][j]),
                z_m=_float_or_none(series[POSE_VARS[2]][j]),
                yaw_deg=_float_or_none(series[POSE_VARS[3]][j]),
                state_epoch=ep.index,
                uncertainty_ns=GPIO_TICK_UNCERTAINTY_NS,
            )
        )
    return out


def _int_or_none(value: float) -> int | None:
    return round(value) if math.isfinite(value) else None


def _float_or_none(value: float) -> float | None:
    return float(value) if math.isfinite(value) else None
