"""Pure. The scripted pilot (pure pursuit of a racing line, gamepad yaw with a 0.12 dead zone, full
stick 90 deg/s, left positive) and unicycle dynamics (τ 0.35 s speed, 0.12 s yaw) at 100 Hz."""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import IntEnum

import numpy as np

from firmware_stubs.world.paths import arc_lengths, resample, vertex_normals
from firmware_stubs.world.scenarios import FloorPlan, PlannedObstacle
from firmware_stubs.world.world import FloatArray, SurfaceKind, cast_rays, clearance_m
from schemas.acquisition import Behaviour
from schemas.wire import YAW_RATE_FULL_STICK_DPS

STEP_NS = 10_000_000  # 100 Hz physics and pilot
PILOT_EVERY_STEPS = 4  # the pilot looks and moves the stick at 25 Hz
DEAD_ZONE = 0.12  # gamepad axis dead zone
STICK_LEVELS = 127  # 8-bit signed axis
TAU_SPEED_S = 0.35
TAU_YAW_S = 0.12
LOOKAHEAD_M = 0.9
RACING_STEP_M = 0.1
STEER_GAIN = 2.2  # rad/s of yaw rate per rad of heading error
STOP_DISTANCE_M = 0.9  # stand_still: where the pilot stops in front of the obstacle
PEDESTRIAN_ALERT_M = 1.7
MIN_CLEARANCE_M = 0.1  # the drone's radius with props


def apply_dead_zone(axis: float) -> float:
    """Gamepad axis after dead zone and 8-bit quantisation: ``apply_dead_zone(0.1) == 0.0``."""
    axis = min(1.0, max(-1.0, float(axis)))
    if abs(axis) < DEAD_ZONE:
        return 0.0
    scaled = np.sign(axis) * (abs(axis) - DEAD_ZONE) / (1.0 - DEAD_ZONE)
    return float(np.round(scaled * STICK_LEVELS) / STICK_LEVELS)


def _wrap(angle: float) -> float:
    return (float(angle) + math.pi) % (2 * math.pi) - math.pi


@dataclass(frozen=True, slots=True)
class FlightState:
    """The drone at one instant (what the STM32 logs and the camera is posed with)."""

    t_ns: int
    x_m: float
    y_m: float
    z_m: float
    yaw_rad: float
    speed_mps: float
    yaw_rate_rps: float  # actual
    stick: float  # gamepad yaw axis after dead zone, [-1, 1]
    roll_deg: float
    pitch_deg: float
    thrust: float
    vbat_v: float
    speed_cmd_mps: float = 0.0  # the pilot's forward-speed command

    @property
    def yaw_rate_cmd_dps(self) -> float:
        """The pilot's yaw-rate command in deg/s (``ctrltarget.yaw``), left positive."""
        return self.stick * YAW_RATE_FULL_STICK_DPS


def racing_line(plan: FloorPlan, *, reverse: bool) -> tuple[FloatArray, list[PlannedObstacle]]:
    """Dense (0.1 m) line the pilot aims for, and the obstacles in flying order."""
    centre = resample(plan.centreline[::-1] if reverse else plan.centreline, RACING_STEP_M)
    total = float(arc_lengths(plan.centreline)[-1])
    s = arc_lengths(centre)
    obstacles = [
        PlannedObstacle(
            total - o.s_m if reverse else o.s_m,
            -o.lateral_m if reverse else o.lateral_m,
            o.half_width_m,
            o.stop_here and not reverse,
        )
        for o in plan.obstacles
    ]
    obstacles.sort(key=lambda o: o.s_m)
    offset = np.zeros_like(s)
    weight = np.zeros_like(s)
    half = plan.width_m / 2
    for o in obstacles:
        room_left = half - (o.lateral_m + o.half_width_m)
        room_right = (o.lateral_m - o.half_width_m) + half
        # pass through the middle of the wider gap, but no further than 0.6 m from the obstacle
        if room_left >= room_right:
            target = o.lateral_m + o.half_width_m + min(room_left / 2, 0.6)
        else:
            target = o.lateral_m - o.half_width_m - min(room_right / 2, 0.6)
        # ease in from 1.1 m before the obstacle (over 0.8 m), hold, ease out 1.2 m after it:
        # the pilot swerves late, so obstacles are often < 2 m ahead (collision label 1)
        before, after = 1.1, 1.2
        if o.stop_here:
            before = 0.2  # swing out only after the stop
        w = np.clip(np.minimum((s - (o.s_m - before)) / 0.3, ((o.s_m + after) - s) / 1.0), 0, 1)
        if not o.stop_here:
            w = np.clip(np.minimum((s - (o.s_m - before)) / 0.8, ((o.s_m + after) - s) / 1.0), 0, 1)
        w = 0.5 - 0.5 * np.cos(np.pi * w)
        if o.stop_here:
            # approach facing the obstacle, so the pilot stands still in front of it
            approach = np.clip(
                np.minimum((s - (o.s_m - 4.0)) / 1.0, ((o.s_m - 0.2) - s) / 0.1), 0, 1
            )
            take = approach > weight
            offset = np.where(take, o.lateral_m, offset)
            weight = np.maximum(weight, approach)
        take = w > weight
        offset = np.where(take, target, offset)
        weight = np.maximum(weight, w)
    normals = vertex_normals(centre)
    unit = normals / np.hypot(*normals.T)[:, None]
    return centre + unit * (offset * weight)[:, None], obstacles


class PilotMode(IntEnum):
    FOLLOW = 0
    STOP = 1
    TURN_AROUND = 2


class Flight:
    """Steps pilot and dynamics on demand; keeps the whole 100 Hz history for look-ups."""

    def __init__(self, plan: FloorPlan, rng: np.random.Generator) -> None:
        self.plan = plan
        self._rng = rng
        self._lines = [racing_line(plan, reverse=False), racing_line(plan, reverse=True)]
        self._direction = 0
        self._stops_done: set[int] = set()
        self._mode = PilotMode.FOLLOW
        self._mode_until_ns = 0
        self._turn_target = 0.0
        self._stick = 0.0
        self._v_cmd = 0.0
        self._waypoint: FloatArray | None = None
        self._surfaces = plan.world.surfaces_at(0)
        line = self._lines[0][0]
        start = int(0.8 / RACING_STEP_M)  # take off 0.8 m from the corridor's end wall
        start_yaw = float(np.arctan2(*(line[start + 5] - line[start])[::-1]))
        self._x, self._y = float(line[start][0]), float(line[start][1])
        self._progress = start
        self._yaw = start_yaw
        self._v = 0.0
        self._w = 0.0
        self._z_noise = 0.0
        self._height = plan.characteristics.height_m
        self._has_pedestrians = bool(plan.world.pedestrians)
        self._stand_still = plan.characteristics.behaviour == Behaviour.STAND_STILL
        self._history: list[FlightState] = []
        self._t_ns = 0

    # ------------------------------------------------------------------ queries
    def state_at(self, t_ns: int) -> FlightState:
        """The state at the last 10 ms step at or before ``t_ns`` (steps on as needed)."""
        index = max(0, t_ns // STEP_NS)
        while len(self._history) <= index:
            self._step()
        return self._history[index]

    # ------------------------------------------------------------------- stepping
    def _step(self) -> None:
        step = len(self._history)
        t_ns = step * STEP_NS
        if step % PILOT_EVERY_STEPS == 0:
            if self._has_pedestrians:  # people move: refresh what the pilot sees at 25 Hz
                self._surfaces = self.plan.world.surfaces_at(t_ns)
            self._pilot(t_ns)
        dt = STEP_NS * 1e-9
        w_cmd = math.radians(self._stick * YAW_RATE_FULL_STICK_DPS)
        accel = (self._v_cmd - self._v) / TAU_SPEED_S
        self._v += accel * dt
        self._w += (w_cmd - self._w) * dt / TAU_YAW_S
        self._yaw = _wrap(self._yaw + self._w * dt)
        nx = self._x + self._v * math.cos(self._yaw) * dt
        ny = self._y + self._v * math.sin(self._yaw) * dt
        if self._v == 0.0 or clearance_m(self._surfaces, nx, ny) > MIN_CLEARANCE_M:
            self._x, self._y = float(nx), float(ny)
        else:  # would touch something: the drone stalls there (the pilot will steer off)
            self._v = 0.0
        self._z_noise = 0.995 * self._z_noise + float(self._rng.normal(0.0, 0.0015))
        self._history.append(
            FlightState(
                t_ns=t_ns,
                x_m=self._x,
                y_m=self._y,
                z_m=self._height + self._z_noise,
                yaw_rad=self._yaw,
                speed_mps=self._v,
                yaw_rate_rps=self._w,
                stick=self._stick,
                roll_deg=math.degrees(math.atan(self._v * self._w / 9.81)),
                pitch_deg=math.degrees(math.atan(accel / 9.81)) + 4.0 * self._v,
                thrust=36_000.0 + 1_500.0 * abs(self._v) + float(self._rng.normal(0, 150)),
                vbat_v=4.15 - 0.0012 * (t_ns * 1e-9) + float(self._rng.normal(0, 0.004)),
                speed_cmd_mps=self._v_cmd,
            )
        )

    def _pilot(self, t_ns: int) -> None:
        line, obstacles = self._lines[self._direction]
        self._update_progress(line)
        s_now = self._progress * RACING_STEP_M
        if self._mode == PilotMode.TURN_AROUND:
            err = _wrap(self._turn_target - self._yaw)
            if abs(err) < np.radians(12):
                self._mode = PilotMode.FOLLOW
                self._stick = 0.0
            else:
                self._stick = 1.0 if err > 0 else -1.0
            self._v_cmd = 0.0
            return
        if self._mode == PilotMode.STOP:
            self._v_cmd = 0.0
            self._stick = 0.0
            if t_ns >= self._mode_until_ns and not self._pedestrian_ahead(t_ns):
                self._mode = PilotMode.FOLLOW
            return
        if len(line) - 1 - self._progress < int(0.9 / RACING_STEP_M):
            self._start_turn_around()
            return
        aim = self._progress + int(LOOKAHEAD_M / RACING_STEP_M)
        for i, o in enumerate(obstacles):
            key = i + 1000 * self._direction
            if not o.stop_here or key in self._stops_done:
                continue
            if s_now >= o.s_m - STOP_DISTANCE_M:
                self._stops_done.add(key)
                self._mode = PilotMode.STOP
                self._mode_until_ns = t_ns + int(self._rng.uniform(2.0, 4.0) * 1e9)
                self._v_cmd, self._stick = 0.0, 0.0
                # afterwards: yaw towards a point beside the obstacle and fly straight to it
                i = min(len(line) - 2, int((o.s_m + 0.6) / RACING_STEP_M))
                tangent = line[i + 1] - line[i - 1]
                tangent /= np.hypot(*tangent)
                self._waypoint = line[i] - tangent * 0.7
                return
            # approaching a stop: aim no further than the approach line (face the obstacle)
            aim = min(aim, int((o.s_m - 0.25) / RACING_STEP_M))
            break
        target = line[min(len(line) - 1, aim)]
        if self._waypoint is not None:
            target = self._waypoint
            if np.hypot(target[0] - self._x, target[1] - self._y) < 0.25:
                self._waypoint = None
        heading = float(np.arctan2(target[1] - self._y, target[0] - self._x))
        err = _wrap(heading - self._yaw)
        speed_scale = 1.0
        if self._has_pedestrians:
            left, centre, right = self._probe(t_ns)
            if centre < PEDESTRIAN_ALERT_M:
                if self._stand_still:
                    self._mode = PilotMode.STOP
                    self._mode_until_ns = t_ns + int(self._rng.uniform(0.5, 1.5) * 1e9)
                    self._v_cmd, self._stick = 0.0, 0.0
                    return
                err += 0.6 if left > right else -0.6
                speed_scale = 0.5
        self._stick = apply_dead_zone(STEER_GAIN * err / np.radians(YAW_RATE_FULL_STICK_DPS))
        # a big heading error: yaw on the spot first (v = 0 beyond 0.5 rad), then go
        self._v_cmd = self.plan.cruise_speed_mps * speed_scale * max(0.0, 1.0 - abs(err) / 0.5)

    def _start_turn_around(self) -> None:
        self._mode = PilotMode.TURN_AROUND
        self._turn_target = _wrap(self._yaw + np.pi)
        self._direction = 1 - self._direction
        self._progress = 0
        self._waypoint = None
        self._v_cmd = 0.0
        self._stick = 1.0

    def _update_progress(self, line: FloatArray) -> None:
        lo = max(0, self._progress - 5)
        hi = min(len(line), self._progress + 40)
        d = np.hypot(line[lo:hi, 0] - self._x, line[lo:hi, 1] - self._y)
        self._progress = lo + int(np.argmin(d))

    def _probe(self, t_ns: int) -> tuple[float, float, float]:
        """Distances to pedestrians to the left (+35°), straight ahead (±12°) and right."""
        surfaces = self._surfaces
        angles = self._yaw + np.radians(np.array([35.0, 12.0, 0.0, -12.0, -35.0]))
        hits = cast_rays((self._x, self._y), angles, surfaces, k=1)
        d = hits.distance_m[:, 0]
        people = (hits.surface[:, 0] >= 0) & (
            surfaces.kind[np.maximum(hits.surface[:, 0], 0)] == int(SurfaceKind.PEDESTRIAN)
        )
        d = np.where(people, d, 99.0)
        return float(d[0]), float(np.min(d[1:4])), float(d[4])

    def _pedestrian_ahead(self, t_ns: int) -> bool:
        return self._has_pedestrians and self._probe(t_ns)[1] < PEDESTRIAN_ALERT_M
