"""Pure. The autopilot: from ToF hits (a short-lived map) and dark bearings it scores headings by
free travel minus turn cost, cruises weaving or stops and turns; rad, + = left, sticks ±1."""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import StrEnum

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]


@dataclass(frozen=True, slots=True)
class AutopilotConfig:
    cruise_stick: float = 0.8  # forward stick in a free corridor
    weave_deg: float = 15.0  # half-amplitude of the sweep around the chosen heading
    weave_period_s: float = 4.0
    scan_deg: float = 35.0  # the sweep's half-amplitude when the way ahead is nearly shut
    yaw_gain: float = 1.6  # yaw stick per rad of heading error
    turn_stick: float = 0.85  # yaw stick while turning on the spot
    clear_radius_m: float = 0.4  # the drone (0.1 m) plus a margin
    stop_free_m: float = 0.75  # free travel ahead below which the pilot stops and turns
    go_free_m: float = 1.4  # a turn ends when the heading ahead is this free
    slow_free_m: float = 2.0  # below this free travel the forward stick ramps down
    unknown_free_m: float = 1.2  # bearings the ranger has not swept lately
    dark_free_m: float = 1.0  # bearings the camera sees dark (an obstacle near)
    turn_cost_per_rad: float = 0.55
    max_range_m: float = 4.0  # the VL53L1x long mode
    memory_s: float = 8.0
    memory_points: int = 600
    seen_radius_m: float = 1.0  # a sweep counts for bearings from within this distance
    heading_step_deg: float = 10.0
    swath_deg: float = 10.0  # bearings either side a heading needs swept to count as known
    turn_first_rad: float = 0.5  # heading error beyond which the drone stops to turn
    side_clear_m: float = 0.6  # remembered hits closer than this slow the drone down
    body_m: float = 0.2
    update_hz: float = 25.0


class AutopilotMode(StrEnum):
    CRUISE = "cruise"
    TURN = "turn"


def _wrap(angle: float | FloatArray) -> FloatArray:
    return np.asarray((np.asarray(angle) + np.pi) % (2 * np.pi) - np.pi, dtype=np.float64)


class AutopilotPolicy:
    """Observations in, stick axes out; deterministic given the observations and ``phase_rad``."""

    def __init__(self, config: AutopilotConfig | None = None, *, phase_rad: float = 0.0) -> None:
        self.config = c = config or AutopilotConfig()
        self.mode = AutopilotMode.CRUISE
        self._phase = phase_rad
        n = c.memory_points
        self._hits = np.full((n, 2), np.nan)  # ToF hit points (m)
        self._hit_t = np.full(n, -np.inf)
        self._sweeps = np.full((n, 3), np.nan)  # (x, y, world bearing) of each reading
        self._sweep_t = np.full(n, -np.inf)
        self._hit_i = self._sweep_i = 0
        self._dark: FloatArray = np.zeros(0)  # world bearings seen dark lately
        self._dark_t = -np.inf
        self._turn_dir = 1.0
        self._target = 0.0  # world heading aimed for
        self._next_update_s = -np.inf
        self._axes = (0.0, 0.0)
        step = np.radians(c.heading_step_deg)
        self._offsets = np.arange(-np.pi, np.pi, step)

    # ------------------------------------------------------------------------------ observing
    def observe_range(
        self, t_s: float, x_m: float, y_m: float, yaw_rad: float, range_m: float | None
    ) -> None:
        """One front ranger reading (``None``: no valid reading; beyond range: ``max_range_m``)."""
        if range_m is None:
            return
        c = self.config
        i = self._sweep_i % c.memory_points
        self._sweeps[i] = (x_m, y_m, yaw_rad)
        self._sweep_t[i] = t_s
        self._sweep_i += 1
        if range_m < c.max_range_m:
            j = self._hit_i % c.memory_points
            self._hits[j] = (x_m + range_m * math.cos(yaw_rad), y_m + range_m * math.sin(yaw_rad))
            self._hit_t[j] = t_s
            self._hit_i += 1

    def observe_dark(self, t_s: float, yaw_rad: float, dark_bearings_rad: FloatArray) -> None:
        """Bearings (relative to the camera axis, + = left) of image columns seen dark."""
        self._dark = _wrap(yaw_rad + np.asarray(dark_bearings_rad, dtype=np.float64))
        self._dark_t = t_s

    # ------------------------------------------------------------------------------ deciding
    def free_travel(self, t_s: float, x_m: float, y_m: float, yaw_rad: float) -> FloatArray:
        """Free travel (m) along each heading offset of :attr:`offsets` from ``yaw_rad``."""
        c = self.config
        headings = yaw_rad + self._offsets
        free = np.full(headings.shape, c.max_range_m)
        live = (t_s - self._hit_t) < c.memory_s
        if live.any():
            rel = self._hits[live] - (x_m, y_m)
            ux, uy = np.cos(headings)[:, None], np.sin(headings)[:, None]
            along = rel[None, :, 0] * ux + rel[None, :, 1] * uy
            lateral = np.abs(rel[None, :, 1] * ux - rel[None, :, 0] * uy)
            r = c.clear_radius_m
            inside = lateral < r
            half_chord = np.sqrt(np.maximum(r * r - lateral * lateral, 0.0))
            # the heading meets a point's disc if the disc's far side is ahead of the drone
            meets = inside & (along + half_chord > 0.0)
            reach = np.where(meets, np.maximum(along - half_chord, 0.0), np.inf)
            free = np.minimum(free, reach.min(axis=1))
        seen = (t_s - self._sweep_t) < c.memory_s
        if seen.any():
            s = self._sweeps[seen]
            near = np.hypot(s[:, 0] - x_m, s[:, 1] - y_m) < c.seen_radius_m
            bearings = s[near, 2]
        else:
            bearings = np.zeros(0)
        half_step = np.radians(c.heading_step_deg)
        if bearings.size:
            gap = np.abs(_wrap(headings[:, None] - bearings[None, :])).min(axis=1)
            unseen = gap > half_step
        else:
            unseen = np.ones(headings.shape, dtype=bool)
        # the drone is wider than the beam: a heading is only as known as its neighbours
        neighbours = max(1, round(c.swath_deg / c.heading_step_deg))
        near_unseen = unseen.copy()
        for k in range(1, neighbours + 1):
            near_unseen |= np.roll(unseen, k) | np.roll(unseen, -k)
        free = np.where(near_unseen, np.minimum(free, c.unknown_free_m), free)
        if self._dark.size and t_s - self._dark_t < 0.5:
            gap = np.abs(_wrap(headings[:, None] - self._dark[None, :])).min(axis=1)
            free = np.where(gap < half_step / 2, np.minimum(free, c.dark_free_m), free)
        return free

    def _side_room(self, t_s: float, x_m: float, y_m: float, yaw_rad: float) -> float:
        """1 with room on both sides; down to 0 as a remembered hit comes within
        ``side_clear_m`` of the drone anywhere ahead of its beam."""
        c = self.config
        live = (t_s - self._hit_t) < c.memory_s
        if not live.any():
            return 1.0
        rel = self._hits[live] - (x_m, y_m)
        along = rel[:, 0] * math.cos(yaw_rad) + rel[:, 1] * math.sin(yaw_rad)
        near = np.hypot(rel[:, 0], rel[:, 1])[along > -0.1]
        if not near.size:
            return 1.0
        return float(np.clip((near.min() - c.body_m) / (c.side_clear_m - c.body_m), 0.0, 1.0))

    @property
    def offsets(self) -> FloatArray:
        return self._offsets

    def command(self, t_s: float, x_m: float, y_m: float, yaw_rad: float) -> tuple[float, float]:
        """(yaw stick, pitch stick) now; decisions are taken ``update_hz`` times a second."""
        c = self.config
        if t_s < self._next_update_s:
            return self._axes
        self._next_update_s = t_s + 1.0 / c.update_hz
        free = self.free_travel(t_s, x_m, y_m, yaw_rad)
        ahead = float(free[np.argmin(np.abs(self._offsets))])  # along the nose (it weaves)
        headings = _wrap(yaw_rad + self._offsets)
        if self.mode is AutopilotMode.TURN:
            if ahead < c.go_free_m:
                self._axes = (self._turn_dir * c.turn_stick, 0.0)
                return self._axes
            self.mode = AutopilotMode.CRUISE
            self._target = yaw_rad
        # score against the course held, not the nose: the sweep must not pull the course
        off_course = np.abs(_wrap(headings - self._target))
        score = np.minimum(free, 3.0) - c.turn_cost_per_rad * off_course
        best = int(np.argmax(np.where(off_course <= np.radians(100), score, -np.inf)))
        course_free = float(free[best])
        if course_free < c.stop_free_m:  # shut ahead and either side: stop and turn
            self.mode = AutopilotMode.TURN
            anywhere = int(np.argmax(np.minimum(free, 3.0) - 0.1 * np.abs(self._offsets)))
            self._turn_dir = 1.0 if float(self._offsets[anywhere]) >= 0 else -1.0
            self._axes = (self._turn_dir * c.turn_stick, 0.0)
            return self._axes
        self._target = float(headings[best])
        slow = max(0.0, min(1.0, (course_free - c.stop_free_m) / (c.slow_free_m - c.stop_free_m)))
        # the way ahead closing: look wider either side (the sweep paints the gaps)
        amplitude = np.radians(c.weave_deg + (c.scan_deg - c.weave_deg) * (1.0 - slow))
        weave = amplitude * math.sin(2 * math.pi * t_s / c.weave_period_s + self._phase)
        err = float(_wrap(self._target + weave - yaw_rad))
        yaw_axis = max(-1.0, min(1.0, c.yaw_gain * err))
        # forward is along the nose: only as far as it is free, with room at the sides
        nose = max(0.0, min(1.0, (ahead - c.body_m - 0.2) / (c.slow_free_m - c.body_m - 0.2)))
        speed = min(max(0.2, slow), nose, self._side_room(t_s, x_m, y_m, yaw_rad))
        # a big course change: turn on the spot first, as a pilot does round a corner (the
        # sweep itself is not one: the drone flies on while it looks around)
        turning = abs(float(_wrap(self._target - yaw_rad)))
        pitch_axis = c.cruise_stick * speed * max(0.0, 1.0 - turning / c.turn_first_rad)
        self._axes = (yaw_axis, pitch_axis)
        return self._axes


def dark_bearings(
    gray: NDArray[np.uint8], *, hfov_deg: float, threshold: float = 0.5, fill: float = 0.8
) -> FloatArray:
    """Bearings (rad, + = left of the axis) of the columns dark from top to bottom: a dark
    surface that fills the column is near (a 2 m panel fills it within ~1.6 m at 1 m height).

    Dark = below ``threshold`` × the image's 90th percentile (the lit walls) on at least
    ``fill`` of the rows. ``gray`` is any downscaled copy of the frame (rows × columns)."""
    cols = gray.shape[1]
    reference = max(float(np.percentile(gray, 90)), 1.0)
    dark_rows = (gray.astype(np.float64) < threshold * reference).mean(axis=0)
    focal_px = (cols / 2) / math.tan(math.radians(hfov_deg) / 2)
    bearing = np.arctan(((cols - 1) / 2 - np.arange(cols)) / focal_px)
    return np.asarray(bearing[dark_rows >= fill], dtype=np.float64)


def stick(axis: float, *, dead_zone: float = 0.12, levels: int = 127) -> float:
    """An axis as a gamepad would give it: dead zone, then 8-bit steps (``stick(0.1) == 0``)."""
    axis = max(-1.0, min(1.0, axis))
    if abs(axis) < dead_zone:
        return 0.0
    scaled = math.copysign((abs(axis) - dead_zone) / (1.0 - dead_zone), axis)
    return round(scaled * levels) / levels
