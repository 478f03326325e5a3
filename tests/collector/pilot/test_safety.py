"""The flight phase state machine: arm, take-off, fly, land, kill, device and link loss."""

from __future__ import annotations

from collections.abc import Iterator

import pytest

from collector.pilot.controls import (
    NEUTRAL,
    NOTIFY_STOP,
    STOP,
    ArmRequest,
    Button,
    Command,
    Controls,
    PilotEvent,
    Setpoint,
    SetpointKind,
)
from collector.pilot.mapping import FlightLimits, FlightMode
from collector.pilot.safety import AIRBORNE, LANDED_HEIGHT_M, FlightPhase, FlightSafety

PERIOD_NS = 10_000_000
LIMITS = FlightLimits()


class Flight:
    """A FlightSafety driven at 100 Hz, with everything it said kept."""

    def __init__(self, limits: FlightLimits = LIMITS) -> None:
        self.safety = FlightSafety(limits, source="gamepad")
        self.t_ns = 0
        self.commands: list[tuple[int, Command]] = []
        self.events: list[PilotEvent] = []
        self.link: int | None = 1
        self.drone_armed: bool | None = True  # the drone's answer to the latest arm request

    def run(self, seconds: float, controls: Controls = NEUTRAL) -> list[Command]:
        out: list[Command] = []
        for _ in range(round(seconds * 100)):
            step = self.safety.step(self.t_ns, controls, self.link, self.drone_armed)
            out += step.commands
            self.commands += [(self.t_ns, c) for c in step.commands]
            self.events += step.events
            self.t_ns += PERIOD_NS
        return out

    def press(self, button: Button) -> list[Command]:
        out = self.run(0.01, Controls(buttons=frozenset({button})))
        return out + self.run(0.01)

    def fly(self) -> None:
        self.press(Button.ARM)
        self.press(Button.TAKEOFF)
        self.run(3.0)
        assert self.phase() is FlightPhase.FLYING

    def phase(self) -> FlightPhase:
        return self.safety.phase

    def texts(self) -> Iterator[str]:
        return (e.text for e in self.events)


def hovers(commands: list[Command]) -> list[Setpoint]:
    return [c for c in commands if isinstance(c, Setpoint) and c.kind is SetpointKind.HOVER]


def test_arm_take_off_fly_land() -> None:
    f = Flight()
    assert f.run(1.0) == []  # disarmed: silent
    assert f.press(Button.TAKEOFF) == []  # not armed: ignored, and said so
    assert "pilot: take-off ignored: arm first" in f.texts()
    assert f.press(Button.ARM)[:2] == [ArmRequest(True), Setpoint(SetpointKind.RPYT)]
    assert f.phase() is FlightPhase.ARMED
    f.press(Button.TAKEOFF)
    climb = hovers(f.run(3.0))
    z = [s.z_m for s in climb]
    assert z == sorted(z) and z[-1] == LIMITS.takeoff_height_m
    assert f.phase() is FlightPhase.FLYING
    # full left yaw, half forward: 90 deg/s left, 0.25 m/s
    sent = hovers(f.run(0.5, Controls(yaw=1.0, pitch=0.5)))
    assert {(s.yaw_rate_dps, s.vx_mps, s.z_m) for s in sent} == {(90.0, 0.25, 1.0)}
    sent = hovers(f.run(1.0, Controls(thrust=1.0)))  # climb at 0.5 m/s
    assert sent[-1].z_m == pytest.approx(1.5, abs=0.01)
    f.press(Button.LAND)
    landing = f.run(10.0, Controls(yaw=1.0, pitch=1.0))  # the sticks no longer fly it
    assert all(s.yaw_rate_dps == 0 and s.vx_mps == 0 for s in hovers(landing))
    assert f.phase() is FlightPhase.LANDED
    assert landing[-1] == NOTIFY_STOP and STOP in landing
    assert f.run(1.0) == []
    # landed: the firmware disarms on its own, so flying again takes a new arm
    assert f.press(Button.TAKEOFF) == [] and f.phase() is FlightPhase.LANDED
    assert f.press(Button.ARM)[0] == ArmRequest(True)
    f.press(Button.TAKEOFF)
    assert f.phase() is FlightPhase.TAKING_OFF


def test_a_refused_arm_is_asked_again_and_take_off_waits_for_the_drone() -> None:
    f = Flight()
    f.drone_armed = False  # still calibrating: every request refused
    assert f.press(Button.ARM) == [ArmRequest(True), Setpoint(SetpointKind.RPYT)]
    assert f.press(Button.TAKEOFF) == []
    assert f.phase() is FlightPhase.ARMING
    asked = f.run(0.5)
    assert asked == [ArmRequest(True)] * 5  # every 0.1 s, nothing else
    assert "pilot: take-off waits for the drone to arm" in f.texts()
    assert sum("refused to arm" in t for t in f.texts()) == 1  # said once, not every retry
    f.drone_armed = True  # ready now
    climb = hovers(f.run(3.0))
    assert "pilot: armed" in f.texts() and f.phase() is FlightPhase.FLYING
    assert climb[-1].z_m == LIMITS.takeoff_height_m


def test_an_arm_the_drone_never_confirms_gives_up_and_never_takes_off() -> None:
    for answer in (False, None):  # refused, or no answer at all
        f = Flight()
        f.drone_armed = answer
        f.press(Button.ARM)
        f.press(Button.TAKEOFF)
        sent = f.run(LIMITS.arm_timeout_s + 1.0, Controls(yaw=1.0))
        assert set(sent) == {ArmRequest(True)} and not hovers(sent)
        assert f.phase() is FlightPhase.DISARMED
        (given_up,) = [e for e in f.events if e.text.startswith("pilot: not armed")]
        assert given_up.level == "error"
        assert ("refused" if answer is False else "never answered") in given_up.text
        f.drone_armed = True  # a new press arms a drone that is ready by now
        f.press(Button.ARM)
        assert f.phase() is FlightPhase.ARMED


def test_arm_pressed_again_while_arming_cancels() -> None:
    f = Flight()
    f.drone_armed = None
    f.press(Button.ARM)
    assert f.press(Button.ARM) == [ArmRequest(False)]
    f.drone_armed = True
    assert f.run(1.0) == [] and f.phase() is FlightPhase.DISARMED


def test_kill_button_at_any_phase_stops_then_notifies_then_disarms() -> None:
    for phase_setup in ("armed", "taking_off", "flying"):
        f = Flight()
        f.press(Button.ARM)
        if phase_setup != "armed":
            f.press(Button.TAKEOFF)
        if phase_setup == "flying":
            f.run(3.0)
        kill_at = f.t_ns
        f.run(0.05, Controls(yaw=1.0, buttons=frozenset({Button.KILL})))
        after = f.run(1.0, Controls(yaw=1.0))
        sent = [(t, c) for t, c in f.commands if t >= kill_at]
        assert sent[0] == (kill_at, STOP)  # the very period of the press
        stops = [t for t, c in sent if c == STOP]
        assert stops[-1] - kill_at == pytest.approx(LIMITS.kill_stop_s * 1e9, abs=PERIOD_NS)
        assert [c for _, c in sent if c != STOP] == [NOTIFY_STOP, ArmRequest(False)]
        assert f.phase() is FlightPhase.KILLED
        assert not hovers(after)
        if phase_setup != "armed":
            assert any(e.level == "error" and e.text.startswith("kill:") for e in f.events)


def test_killed_is_terminal_until_a_new_arm() -> None:
    f = Flight()
    f.fly()
    f.press(Button.KILL)
    f.run(1.0)
    assert f.press(Button.TAKEOFF) == [] and f.phase() is FlightPhase.KILLED
    # an arm while kill is held does nothing
    assert f.run(0.1, Controls(buttons=frozenset({Button.KILL, Button.ARM}))) == []
    f.run(0.1)
    assert f.press(Button.ARM)[0] == ArmRequest(True)
    f.press(Button.TAKEOFF)
    f.run(3.0)
    assert f.phase() is FlightPhase.FLYING


def test_external_kill_from_any_phase() -> None:
    f = Flight()
    f.fly()
    step = f.safety.kill(f.t_ns, "SIGTERM")
    assert step.commands == (STOP,)
    assert step.events[0].level == "error" and "SIGTERM while flying" in step.events[0].text
    stopping_at_once = f.safety.stopping
    f.run(1.0)
    assert stopping_at_once and not f.safety.stopping and f.phase() is FlightPhase.KILLED
    assert f.safety.kill(f.t_ns, "again").commands == ()


def test_device_lost_mid_flight_hovers_then_lands_and_never_flies_on() -> None:
    f = Flight()
    f.fly()
    gone = Controls(yaw=1.0, pitch=1.0, connected=False)
    lost_at = f.t_ns
    sent = hovers(f.run(1.0, gone))
    assert all(s.z_m == 1.0 and s.vx_mps == 0 and s.yaw_rate_dps == 0 for s in sent)
    assert f.phase() is FlightPhase.LANDING
    assert any("gamepad lost while flying: hovering 1 s, then landing" in t for t in f.texts())
    # back mid-landing, sticks pushed: still lands
    rest = f.run(6.0, Controls(yaw=1.0, pitch=1.0, thrust=1.0))
    assert all(s.yaw_rate_dps == 0 and s.vx_mps == 0 for s in hovers(rest))
    assert f.phase() is FlightPhase.LANDED
    landed_at = next(t for t, c in f.commands if c == STOP and t > lost_at)
    descent_m = LIMITS.takeoff_height_m - LANDED_HEIGHT_M
    expected_s = LIMITS.hover_before_land_s + descent_m / LIMITS.land_speed_mps
    assert (landed_at - lost_at) * 1e-9 == pytest.approx(expected_s, abs=0.1)


def test_link_loss_disarms_and_a_reconnect_needs_a_new_arm() -> None:
    f = Flight()
    f.fly()
    f.link = None
    assert f.run(0.5, Controls(yaw=1.0)) == []
    assert f.phase() is FlightPhase.DISARMED
    assert any(e.level == "error" and "radio link lost while flying" in e.text for e in f.events)
    f.link = 2
    assert f.run(1.0, Controls(yaw=1.0)) == []  # reconnected: nothing flies
    assert f.press(Button.TAKEOFF) == []
    assert "pilot: radio link back; disarmed, arm to fly again" in f.texts()
    # a reconnect between two periods (generation changed, never seen down) also disarms
    f.press(Button.ARM)
    f.press(Button.TAKEOFF)
    f.run(3.0)
    f.link = 3
    assert f.run(0.5, Controls(yaw=1.0)) == []
    assert f.phase() is FlightPhase.DISARMED


def test_manual_mode_sends_rpyt_and_lands_by_ramping_thrust() -> None:
    f = Flight(FlightLimits(mode=FlightMode.MANUAL))
    f.press(Button.ARM)
    f.press(Button.TAKEOFF)
    sent = f.run(0.5, Controls(yaw=-0.5, roll=1.0, pitch=-1.0, thrust=1.0))
    assert sent[-1] == Setpoint(
        SetpointKind.RPYT, yaw_rate_dps=-45.0, roll_deg=30.0, pitch_deg=-30.0, thrust=52000
    )
    f.press(Button.LAND)
    landing = f.run(5.0)
    thrusts = [c.thrust for c in landing if isinstance(c, Setpoint) and c.kind is SetpointKind.RPYT]
    assert thrusts == sorted(thrusts, reverse=True)
    assert f.phase() is FlightPhase.LANDED


def test_airborne_phases() -> None:
    assert {p.value for p in AIRBORNE} == {"taking_off", "flying", "landing"}
