"""Adapter. The autopilot as a pilot source: log samples and frames in, stick axes out (through a
gamepad's dead zone and 8-bit steps); arms and takes off itself, again after a lost link (never
after a kill or a landing); clock = host monotonic × scale."""

from __future__ import annotations

import math
import threading
from collections.abc import Mapping

import cv2
import numpy as np

from collector.pilot.autopilot import AutopilotConfig, AutopilotPolicy, dark_bearings, stick
from collector.pilot.controls import Button, Controls
from collector.pilot.safety import FlightPhase

RANGE_VAR = "range.front"
STATUS_VAR = "mRange.rangeStatusFront"
POSE_VARS = ("stateEstimate.x", "stateEstimate.y", "stateEstimate.yaw")
VALID_STATUSES = frozenset({0})  # VL53L1x range status: valid
OUT_OF_RANGE_STATUS = 4  # reported as the sensor's maximum: free as far as it sees
CAMERA_HFOV_DEG = 80.0  # the emulated AI-deck camera
START_DELAY_S = 1.0  # after the first pose: arm, then take off (drone time)
PRESS_EVERY_S = 0.2  # a press lost while the link was down is soon made again
_UP = frozenset(
    {FlightPhase.ARMED, FlightPhase.TAKING_OFF, FlightPhase.FLYING, FlightPhase.LANDING}
)


class AutopilotSource:
    """Flies from what the drone senses; thread-safe (observations and controls on two threads)."""

    name = "autopilot"

    def __init__(
        self,
        config: AutopilotConfig | None = None,
        *,
        time_scale: float = 1.0,
        camera_hfov_deg: float = CAMERA_HFOV_DEG,
    ) -> None:
        self.policy = AutopilotPolicy(config)
        self._time_scale = time_scale
        self._hfov_deg = camera_hfov_deg
        self._lock = threading.Lock()
        self._pose: tuple[float, float, float] | None = None  # x m, y m, yaw rad
        self._last_range: tuple[int, int] | None = None
        self._first_pose_s: float | None = None
        self.phase = FlightPhase.DISARMED
        self._armed_once = False
        self._took_off = False
        self._last_press_s = -math.inf
        self._now_s = 0.0

    def _t_s(self, host_ns: int) -> float:
        return host_ns * 1e-9 * self._time_scale

    # ------------------------------------------------------------------------------ observing
    def observe_sample(self, values: Mapping[str, float | int], host_mono_ns: int) -> None:
        """One log block's values (any block: the pose and the ranger are picked out)."""
        t_s = self._t_s(host_mono_ns)
        with self._lock:
            if all(k in values for k in POSE_VARS):
                x, y, yaw_deg = (float(values[k]) for k in POSE_VARS)
                self._pose = (x, y, math.radians(yaw_deg))
                if self._first_pose_s is None:
                    self._first_pose_s = t_s
            if RANGE_VAR in values and STATUS_VAR in values and self._pose is not None:
                reading = (int(values[RANGE_VAR]), int(values[STATUS_VAR]))
                if reading == self._last_range:
                    return  # the 100 Hz log holds each 20 Hz reading
                self._last_range = reading
                mm, status = reading
                if status in VALID_STATUSES:
                    range_m: float | None = mm / 1000.0
                elif status == OUT_OF_RANGE_STATUS:
                    range_m = self.policy.config.max_range_m
                else:
                    range_m = None
                self.policy.observe_range(t_s, *self._pose, range_m)

    def observe_frame(self, jpeg: bytes, host_mono_ns: int) -> None:
        """One camera frame (decoded at 1/8 scale: ~41 × 31 pixels are plenty)."""
        if not jpeg:
            return
        gray = cv2.imdecode(np.frombuffer(jpeg, np.uint8), cv2.IMREAD_REDUCED_GRAYSCALE_8)
        if gray is None:
            return
        bearings = dark_bearings(np.asarray(gray, dtype=np.uint8), hfov_deg=self._hfov_deg)
        with self._lock:
            if self._pose is not None:
                self.policy.observe_dark(self._t_s(host_mono_ns), self._pose[2], bearings)

    # ------------------------------------------------------------------------------ flying
    def controls(self, now_ns: int) -> Controls:
        t_s = self._t_s(now_ns)
        with self._lock:
            phase, pose, first = self.phase, self._pose, self._first_pose_s
            if pose is None or first is None or t_s - first < START_DELAY_S:
                return Controls()
            button = self._button_for(phase, t_s)
            if button is not None:
                return Controls(buttons=frozenset({button}))
            if phase is not FlightPhase.FLYING:
                return Controls()
            yaw, pitch = self.policy.command(t_s, *pose)
        return Controls(yaw=stick(yaw), pitch=stick(pitch))

    def _button_for(self, phase: FlightPhase, t_s: float) -> Button | None:
        """Arm (once per link: a refused arm is not pressed again until a link loss), then take
        off; a press is one period long and repeated every PRESS_EVERY_S until the phase moves
        on."""
        if phase is FlightPhase.DISARMED and not self._armed_once:
            wanted = Button.ARM
        elif phase is FlightPhase.ARMED and not self._took_off:
            wanted = Button.TAKEOFF
        else:
            return None
        if t_s - self._last_press_s < PRESS_EVERY_S:
            return None
        self._last_press_s = t_s
        return wanted

    def on_phase(self, phase: FlightPhase) -> None:
        with self._lock:
            if phase in (FlightPhase.ARMING, FlightPhase.ARMED):
                self._armed_once = True
            elif phase is FlightPhase.TAKING_OFF:
                self._took_off = True
            elif phase is FlightPhase.DISARMED and self.phase in _UP:
                # only a lost link disarms a drone that was up: arm and take off again once
                # it is back (the safety layer ignores presses while it is down)
                self._armed_once = self._took_off = False
            self.phase = phase

    def close(self) -> None:
        return None
