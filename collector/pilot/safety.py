"""Pure. The flight phase (disarmed → arming → armed → taking off → flying → landing → landed;
killed) and the commands it sends, one call per control period; arming waits for the drone's yes;
every setpoint-less transition is an event."""

from __future__ import annotations

from enum import StrEnum

from collector.pilot.controls import (
    NOTIFY_STOP,
    STOP,
    ArmRequest,
    Button,
    Command,
    Controls,
    PilotEvent,
    Setpoint,
    SetpointKind,
    Step,
)
from collector.pilot.mapping import FlightLimits, FlightMode

LANDED_HEIGHT_M = 0.05  # the height target at which a landing cuts the motors
MAX_STEP_NS = 100_000_000  # a late period integrates at most this much
MANUAL_LAND_S = 3.0  # manual mode lands by ramping full thrust to 0 over this long
ARM_RETRY_S = 0.1  # an unconfirmed arm is asked again this often (drone time)


class FlightPhase(StrEnum):
    DISARMED = "disarmed"
    ARMING = "arming"  # asked, not yet confirmed by the drone
    ARMED = "armed"
    TAKING_OFF = "taking_off"
    FLYING = "flying"
    LANDING = "landing"
    LANDED = "landed"
    KILLED = "killed"


AIRBORNE = frozenset({FlightPhase.TAKING_OFF, FlightPhase.FLYING, FlightPhase.LANDING})


class FlightSafety:
    """Turns :class:`Controls` into commands and keeps the phase (not thread-safe: one caller)."""

    def __init__(self, limits: FlightLimits, *, source: str) -> None:
        self.limits = limits
        self.source = source  # "gamepad", "keyboard", ... for the event texts
        self.phase = FlightPhase.DISARMED
        self._held: frozenset[Button] = frozenset()
        self._last_ns: int | None = None
        self._z_m = 0.0  # hover: the height target; manual: unused
        self._thrust = 0.0  # manual: the last thrust sent
        self._hold_until_ns = 0  # landing: hover until then
        self._stop_until_ns: int | None = None  # stop setpoints until then, then notify-stop
        self._link_generation: int | None = None  # the link the drone was armed on
        self._link_was_down = False
        self._connected = True
        self._arm_asked_ns = 0  # arming: the latest request, and the first one
        self._arm_since_ns = 0
        self._arm_refused = False
        self._takeoff_waiting = False  # take-off pressed while arming

    # ------------------------------------------------------------------------------ outside
    @property
    def stopping(self) -> bool:
        """True while the stop sequence (stop setpoints, then notify-stop) is not over."""
        return self._stop_until_ns is not None

    def kill(self, now_ns: int, reason: str) -> Step:
        """Motors off now (stop setpoints for ``kill_stop_s``), whatever the phase."""
        was = self.phase
        events: tuple[PilotEvent, ...] = ()
        if was in AIRBORNE:
            events = (PilotEvent("error", f"kill: {reason} while {was.value}: motors off"),)
        elif was is not FlightPhase.KILLED:
            events = (PilotEvent("info", f"kill: {reason} ({was.value}): motors off"),)
        if was is FlightPhase.KILLED and self._stop_until_ns is None:
            return Step((), events)  # already stopped: nothing more to send
        self.phase = FlightPhase.KILLED
        if self._stop_until_ns is None:
            self._stop_until_ns = now_ns + int(self.limits.kill_stop_s * 1e9)
        return Step((STOP,), events)

    def step(
        self,
        now_ns: int,
        controls: Controls,
        link_generation: int | None,
        drone_armed: bool | None = None,
    ) -> Step:
        """One control period: ``link_generation`` is None while the radio link is down and
        changes on every reconnect; ``drone_armed`` is the drone's answer to the latest arm
        request (None: no answer yet)."""
        dt_s = 0.0 if self._last_ns is None else min(now_ns - self._last_ns, MAX_STEP_NS) * 1e-9
        self._last_ns = now_ns
        events: list[PilotEvent] = []
        lost = self._check_link(link_generation, events)
        if lost:
            return Step((), tuple(events))
        if not controls.connected:
            controls = Controls(connected=False)
        pressed = controls.buttons - self._held
        self._held = controls.buttons
        self._check_device(controls.connected, events)
        if Button.KILL in controls.buttons:  # held: nothing else happens, not even an arm
            if self.phase is FlightPhase.KILLED and self._stop_until_ns is None:
                return Step((), tuple(events))
            step = self.kill(now_ns, f"{self.source} kill button")
            return Step(step.commands, (*events, *step.events))
        if self.phase is FlightPhase.ARMING and Button.ARM not in pressed:
            commands = self._arming(now_ns, drone_armed, pressed, events)
        else:
            commands = self._advance(now_ns, dt_s, controls, pressed, link_generation, events)
        return Step(tuple(commands), tuple(events))

    # ------------------------------------------------------------------------------ checks
    def _check_link(self, generation: int | None, events: list[PilotEvent]) -> bool:
        """True when nothing can be sent this period (link down, or lost since arming)."""
        if generation is None:
            if not self._link_was_down:
                self._link_was_down = True
                self._drop_to_disarmed(events, "radio link lost")
            return True
        if self._link_was_down:
            self._link_was_down = False
            events.append(PilotEvent("info", "pilot: radio link back; disarmed, arm to fly again"))
        elif self._link_generation is not None and generation != self._link_generation:
            self._drop_to_disarmed(events, "radio link lost and reconnected")
            events.append(PilotEvent("info", "pilot: disarmed, arm to fly again"))
        self._link_generation = generation if self.phase is not FlightPhase.DISARMED else None
        return False

    def _drop_to_disarmed(self, events: list[PilotEvent], why: str) -> None:
        was = self.phase
        if was in AIRBORNE:
            events.append(
                PilotEvent(
                    "error",
                    f"pilot: {why} while {was.value}: no setpoints reach the drone (its "
                    "watchdog levels it after 0.5 s and stops the motors after 2 s)",
                )
            )
        elif was is not FlightPhase.DISARMED:
            events.append(PilotEvent("warning", f"pilot: {why} ({was.value}): disarmed"))
        self.phase = FlightPhase.DISARMED
        self._stop_until_ns = None
        self._link_generation = None
        self._takeoff_waiting = False

    def _check_device(self, connected: bool, events: list[PilotEvent]) -> None:
        if connected == self._connected:
            return
        self._connected = connected
        if connected:
            events.append(PilotEvent("info", f"pilot: {self.source} connected"))
        elif self.phase in (FlightPhase.TAKING_OFF, FlightPhase.FLYING):
            events.append(
                PilotEvent(
                    "warning",
                    f"pilot: {self.source} lost while {self.phase.value}: hovering "
                    f"{self.limits.hover_before_land_s:g} s, then landing",
                )
            )
        else:
            events.append(PilotEvent("warning", f"pilot: {self.source} lost ({self.phase.value})"))

    # ------------------------------------------------------------------------------ phases
    def _advance(
        self,
        now_ns: int,
        dt_s: float,
        controls: Controls,
        pressed: frozenset[Button],
        generation: int | None,
        events: list[PilotEvent],
    ) -> list[Command]:
        phase = self.phase
        if self._stop_until_ns is not None:
            return self._stop_sequence(now_ns)
        if Button.ARM in pressed:
            # landed: the firmware disarms by itself a few seconds later, so arm again to fly
            if phase in (FlightPhase.DISARMED, FlightPhase.KILLED, FlightPhase.LANDED):
                return self._arm(now_ns, generation)
            if phase in (FlightPhase.ARMING, FlightPhase.ARMED):
                self.phase = FlightPhase.DISARMED
                self._takeoff_waiting = False
                events.append(PilotEvent("info", "pilot: disarmed"))
                return [ArmRequest(False)]
        if phase is FlightPhase.ARMED:
            if Button.TAKEOFF in pressed:
                return self._take_off(events)
            return []
        if phase in (FlightPhase.DISARMED, FlightPhase.KILLED, FlightPhase.LANDED):
            if Button.TAKEOFF in pressed:
                events.append(PilotEvent("warning", "pilot: take-off ignored: arm first"))
            return []
        if phase is FlightPhase.LANDING:
            return self._landing(now_ns, dt_s, events)
        if not controls.connected or Button.LAND in pressed:
            self._start_landing(now_ns, hover_first=not controls.connected, events=events)
            return self._landing(now_ns, dt_s, events)
        if phase is FlightPhase.TAKING_OFF:
            return self._taking_off(dt_s, events)
        return [self._flying(dt_s, controls)]

    def _arm(self, now_ns: int, generation: int | None) -> list[Command]:
        self.phase = FlightPhase.ARMING
        self._link_generation = generation
        self._arm_asked_ns = self._arm_since_ns = now_ns
        self._arm_refused = False
        self._takeoff_waiting = False
        # a zero legacy setpoint too: the firmware's thrust lock wants one before flight
        return [ArmRequest(True), Setpoint(SetpointKind.RPYT)]

    def _arming(
        self,
        now_ns: int,
        drone_armed: bool | None,
        pressed: frozenset[Button],
        events: list[PilotEvent],
    ) -> list[Command]:
        """Wait for the drone's yes; ask again after a no (or no answer); give up in time."""
        if Button.TAKEOFF in pressed and not self._takeoff_waiting:
            self._takeoff_waiting = True
            events.append(PilotEvent("info", "pilot: take-off waits for the drone to arm"))
        if drone_armed:
            self.phase = FlightPhase.ARMED
            events.append(PilotEvent("info", "pilot: armed"))
            if self._takeoff_waiting:
                self._takeoff_waiting = False
                return self._take_off(events)
            return []
        if drone_armed is False and not self._arm_refused:
            self._arm_refused = True
            events.append(
                PilotEvent(
                    "warning",
                    "pilot: the drone refused to arm (not ready yet?); asking again for "
                    f"{self.limits.arm_timeout_s:g} s",
                )
            )
        waited_s = (now_ns - self._arm_since_ns) * 1e-9
        if waited_s >= self.limits.arm_timeout_s:
            self.phase = FlightPhase.DISARMED
            self._takeoff_waiting = False
            answer = "refused every request" if self._arm_refused else "never answered"
            events.append(
                PilotEvent(
                    "error",
                    f"pilot: not armed: the drone {answer} for {waited_s:.1f} s (locked, "
                    "tilted or still calibrating?); check it, then arm again",
                )
            )
            return []
        if (now_ns - self._arm_asked_ns) * 1e-9 >= ARM_RETRY_S - 1e-9:
            self._arm_asked_ns = now_ns
            return [ArmRequest(True)]
        return []

    def _take_off(self, events: list[PilotEvent]) -> list[Command]:
        self.phase = FlightPhase.TAKING_OFF
        self._z_m = 0.0
        self._thrust = 0.0
        events.append(
            PilotEvent("info", f"pilot: taking off to {self.limits.takeoff_height_m:g} m")
        )
        return self._taking_off(0.0, events)

    def _taking_off(self, dt_s: float, events: list[PilotEvent]) -> list[Command]:
        limits = self.limits
        if limits.mode is FlightMode.MANUAL:
            self.phase = FlightPhase.FLYING  # the pilot's thrust stick takes it up
            return [Setpoint(SetpointKind.RPYT)]
        self._z_m = min(limits.takeoff_height_m, self._z_m + limits.takeoff_speed_mps * dt_s)
        if self._z_m >= limits.takeoff_height_m:
            self.phase = FlightPhase.FLYING
            events.append(PilotEvent("info", f"pilot: flying at {self._z_m:g} m"))
        return [Setpoint(SetpointKind.HOVER, z_m=self._z_m)]

    def _flying(self, dt_s: float, c: Controls) -> Setpoint:
        limits = self.limits
        yaw_rate = c.yaw * limits.max_yaw_rate_dps
        if limits.mode is FlightMode.MANUAL:
            self._thrust = (
                0.0
                if c.thrust <= 0
                else limits.min_thrust + c.thrust * (limits.max_thrust - limits.min_thrust)
            )
            return Setpoint(
                SetpointKind.RPYT,
                yaw_rate_dps=yaw_rate,
                roll_deg=c.roll * limits.max_tilt_deg,
                pitch_deg=c.pitch * limits.max_tilt_deg,
                thrust=round(self._thrust),
            )
        self._z_m += c.thrust * limits.max_climb_mps * dt_s
        self._z_m = min(limits.max_height_m, max(limits.min_height_m, self._z_m))
        return Setpoint(
            SetpointKind.HOVER,
            vx_mps=c.pitch * limits.max_speed_mps,
            vy_mps=c.roll * limits.max_speed_mps,
            yaw_rate_dps=yaw_rate,
            z_m=self._z_m,
        )

    def _start_landing(self, now_ns: int, *, hover_first: bool, events: list[PilotEvent]) -> None:
        self.phase = FlightPhase.LANDING
        hold_s = self.limits.hover_before_land_s if hover_first else 0.0
        self._hold_until_ns = now_ns + int(hold_s * 1e9)
        if not hover_first:
            events.append(PilotEvent("info", "pilot: landing"))

    def _landing(self, now_ns: int, dt_s: float, events: list[PilotEvent]) -> list[Command]:
        limits = self.limits
        if limits.mode is FlightMode.MANUAL:
            self._thrust = max(0.0, self._thrust - limits.max_thrust / MANUAL_LAND_S * dt_s)
            if self._thrust < limits.min_thrust:
                return self._landed(now_ns, events)
            return [Setpoint(SetpointKind.RPYT, thrust=round(self._thrust))]
        if now_ns >= self._hold_until_ns:
            self._z_m = max(0.0, self._z_m - limits.land_speed_mps * dt_s)
        if self._z_m <= LANDED_HEIGHT_M:
            return self._landed(now_ns, events)
        return [Setpoint(SetpointKind.HOVER, z_m=self._z_m)]

    def _landed(self, now_ns: int, events: list[PilotEvent]) -> list[Command]:
        self.phase = FlightPhase.LANDED
        events.append(PilotEvent("info", "pilot: landed, motors off"))
        self._stop_until_ns = now_ns + int(self.limits.kill_stop_s * 1e9)
        return [STOP]

    def _stop_sequence(self, now_ns: int) -> list[Command]:
        assert self._stop_until_ns is not None
        if now_ns < self._stop_until_ns:
            return [STOP]
        self._stop_until_ns = None
        if self.phase is FlightPhase.KILLED:
            return [NOTIFY_STOP, ArmRequest(False)]
        return [NOTIFY_STOP]
