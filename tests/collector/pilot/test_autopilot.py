"""The autopilot: decisions on literal observations, the source's arming, and closed-loop flights
through the emulator's worlds (ray-cast ToF, rendered camera, first-order dynamics)."""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest

from collector.pilot.autopilot import AutopilotMode, AutopilotPolicy, dark_bearings, stick
from collector.pilot.autopilot_source import POSE_VARS, AutopilotSource
from collector.pilot.controls import Button
from collector.pilot.safety import FlightPhase
from firmware_stubs.world.camera import Camera, Pose
from firmware_stubs.world.flight import Flight
from firmware_stubs.world.scenarios import build_floor_plan
from firmware_stubs.world.world import clearance_m, range_ahead_m


def sweep(policy: AutopilotPolicy, ranges: dict[float, float], t_s: float = 0.0) -> None:
    """The ranger swept across these bearings (deg) from the origin."""
    for bearing_deg, range_m in ranges.items():
        policy.observe_range(t_s, 0.0, 0.0, math.radians(bearing_deg), range_m)


def test_a_wall_ahead_turns_on_the_spot_towards_the_open_side() -> None:
    policy = AutopilotPolicy()
    # a wall 0.6 m ahead and on the right; open (out of range) to the left
    sweep(policy, {d: 0.6 / max(math.cos(math.radians(d)), 0.2) for d in range(-90, 31, 5)})
    sweep(policy, dict.fromkeys(range(35, 181, 5), 4.0))
    yaw, pitch = policy.command(0.1, 0.0, 0.0, 0.0)
    assert pitch == 0.0 and yaw > 0.5  # no forward motion, turning left


def test_a_dead_end_turns_round() -> None:
    policy = AutopilotPolicy()
    # shut 0.5 m all round the front half; open behind
    sweep(policy, dict.fromkeys(range(-110, 111, 5), 0.5))
    sweep(policy, dict.fromkeys([*range(115, 181, 5), *range(-175, -114, 5)], 4.0))
    yaw, pitch = policy.command(0.1, 0.0, 0.0, 0.0)
    modes = [policy.mode]
    for k in range(1, 200):  # keeps turning one way until the nose points at open space
        policy.command(0.1 + k * 0.04, 0.0, 0.0, math.radians(min(180, 5 * k)) * np.sign(yaw))
        modes.append(policy.mode)
    assert modes[0] is AutopilotMode.TURN and pitch == 0.0 and abs(yaw) > 0.5
    assert modes[-1] is AutopilotMode.CRUISE


def test_a_swept_free_corridor_is_flown_forward() -> None:
    policy = AutopilotPolicy()
    # corridor walls 1 m either side along +x, seen by a sweep; the way ahead out of range
    sweep(
        policy, {d: min(4.0, 1.0 / abs(math.sin(math.radians(d)))) for d in range(-60, 61, 5) if d}
    )
    sweep(policy, {0.0: 4.0})
    yaw, pitch = policy.command(0.1, 0.0, 0.0, 0.0)
    assert policy.mode is AutopilotMode.CRUISE
    assert pitch > 0.5 and abs(yaw) < 0.5


def test_dark_full_columns_are_near_obstacles() -> None:
    image = np.full((31, 41), 200, np.uint8)
    image[:, 30:36] = 30  # dark from top to bottom, right of centre
    image[10:20, 5:10] = 30  # dark only mid-height (far away): not near
    bearings = dark_bearings(image, hfov_deg=80.0)
    assert len(bearings) == 6 and np.all(bearings < 0)  # right = negative


def test_sticks_are_a_pads() -> None:
    assert stick(0.1) == 0.0 and stick(1.0) == 1.0 and stick(-1.0) == -1.0
    assert stick(0.5) == round((0.5 - 0.12) / 0.88 * 127) / 127


def test_the_source_arms_once_then_takes_off() -> None:
    source = AutopilotSource()
    pose = {"stateEstimate.x": 0.0, "stateEstimate.y": 0.0, "stateEstimate.yaw": 0.0}
    source.observe_sample(pose, 0)
    assert source.controls(500_000_000).buttons == frozenset()  # waits a second first
    assert source.controls(1_100_000_000).buttons == {Button.ARM}
    assert source.controls(1_110_000_000).buttons == frozenset()  # one period long
    source.on_phase(FlightPhase.ARMED)
    assert source.controls(2_200_000_000).buttons == {Button.TAKEOFF}
    source.on_phase(FlightPhase.TAKING_OFF)
    source.on_phase(FlightPhase.FLYING)
    source.on_phase(FlightPhase.DISARMED)  # the link was lost: arm and take off again
    assert source.controls(9_000_000_000).buttons == {Button.ARM}
    source.on_phase(FlightPhase.ARMING)
    source.on_phase(FlightPhase.ARMED)
    assert source.controls(10_100_000_000).buttons == {Button.TAKEOFF}


def test_the_source_never_rearms_after_a_refusal_a_kill_or_a_landing() -> None:
    for end in (FlightPhase.DISARMED, FlightPhase.KILLED, FlightPhase.LANDED):
        source = AutopilotSource()
        source.observe_sample(dict.fromkeys(POSE_VARS, 0.0), 0)
        assert source.controls(1_100_000_000).buttons == {Button.ARM}
        source.on_phase(FlightPhase.ARMING)
        if end is not FlightPhase.DISARMED:  # DISARMED: the drone refused every arm request
            source.on_phase(FlightPhase.ARMED)
            source.on_phase(FlightPhase.TAKING_OFF)
            source.on_phase(FlightPhase.FLYING)
        source.on_phase(end)
        pressed = {b for t in range(2, 30) for b in source.controls(t * 500_000_000).buttons}
        assert pressed == set(), end


def fly(scenario: str, seed: int, seconds: float) -> tuple[float, float, float]:
    """Closed loop in the world: (least clearance m, distance flown m, share |yaw| > 0.3)."""
    plan = build_floor_plan(scenario, np.random.default_rng(seed))
    start = Flight(plan, np.random.default_rng(1)).state_at(0)
    x, y, yaw, v, w = start.x_m, start.y_m, start.yaw_rad, 0.0, 0.0
    policy = AutopilotPolicy()
    camera = Camera(plan.world, seed)
    rng = np.random.default_rng(seed)
    least, flown, yaws = math.inf, 0.0, []
    dt = 0.01
    for k in range(round(seconds / dt)):
        t = k * dt
        t_ns = round(t * 1e9)
        if k % 5 == 0:  # the ToF at 20 Hz
            r = range_ahead_m(plan.world, x, y, yaw, t_ns)
            policy.observe_range(t, x, y, yaw, min(4.0, r + rng.normal(0, 0.004 + 0.006 * r)))
        if k % 10 == 0:  # the camera at 10 Hz, through a JPEG like the AI-deck's
            capture = camera.capture(Pose(x, y, plan.characteristics.height_m, yaw, w), t_ns, k)
            _ok, jpeg = cv2.imencode(".jpg", capture.image)
            gray = np.asarray(cv2.imdecode(jpeg, cv2.IMREAD_REDUCED_GRAYSCALE_8), np.uint8)
            policy.observe_dark(t, yaw, dark_bearings(gray, hfov_deg=80.0))
        yaw_axis, pitch_axis = (stick(a) for a in policy.command(t, x, y, yaw))
        yaws.append(yaw_axis)
        # hover dynamics: first-order forward speed (0.25 s) and yaw rate (0.17 s)
        v += (pitch_axis * 0.5 - v) * dt / 0.25
        w += (math.radians(yaw_axis * 90.0) - w) * dt / 0.17
        yaw = (yaw + w * dt + math.pi) % (2 * math.pi) - math.pi
        nx, ny = x + v * math.cos(yaw) * dt, y + v * math.sin(yaw) * dt
        flown += math.hypot(nx - x, ny - y)
        x, y = nx, ny
        least = min(least, clearance_m(plan.world.surfaces_at(t_ns), x, y))
    return least, flown, float(np.mean(np.abs(np.array(yaws)) > 0.3))


@pytest.mark.slow
@pytest.mark.parametrize(("scenario", "seed"), [("u-turn", 0), ("office-turns", 1)])
def test_the_autopilot_flies_the_worlds_without_touching_them(scenario: str, seed: int) -> None:
    least, flown, wide = fly(scenario, seed, 30.0)
    assert least > 0.1, f"touched a surface (clearance {least:.2f} m)"  # the emulator's crash
    assert flown > 3.0
    assert wide > 0.12  # the scripted pilot: ~10 % of frames with |yaw| > 0.3
