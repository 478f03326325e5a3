"""Pure. What a pilot gives (sticks in [-1, 1]: ``yaw`` + = left, ``pitch`` + = forward, ``roll``
+ = left, ``thrust`` + = up; buttons) and what the drone is sent (m/s, m, deg, deg/s, thrust)."""

from __future__ import annotations

from dataclasses import dataclass, field
from enum import StrEnum


class Button(StrEnum):
    ARM = "arm"  # arm / disarm (toggle, on the press)
    TAKEOFF = "takeoff"
    LAND = "land"
    KILL = "kill"  # motors off at once, whatever the phase


@dataclass(frozen=True, slots=True)
class Controls:
    """One reading of a pilot source: shaped stick axes, buttons held down, and whether the
    device is there at all (an unplugged gamepad reads ``connected=False``)."""

    yaw: float = 0.0
    pitch: float = 0.0
    roll: float = 0.0
    thrust: float = 0.0
    buttons: frozenset[Button] = frozenset()
    connected: bool = True


NEUTRAL = Controls()


class SetpointKind(StrEnum):
    HOVER = "hover"  # Commander.send_hover_setpoint(vx, vy, yawrate, zdistance)
    RPYT = "rpyt"  # Commander.send_setpoint(roll, pitch, yawrate, thrust)
    STOP = "stop"  # Commander.send_stop_setpoint(): motors off
    NOTIFY_STOP = "notify_stop"  # Commander.send_notify_setpoint_stop(): hand over, then watchdog


@dataclass(frozen=True, slots=True)
class Setpoint:
    """One commander packet. ``yaw_rate_dps`` is + = left in every kind (the loop converts to
    the legacy RPYT sign, which the firmware negates)."""

    kind: SetpointKind
    vx_mps: float = 0.0
    vy_mps: float = 0.0
    yaw_rate_dps: float = 0.0
    z_m: float = 0.0
    roll_deg: float = 0.0
    pitch_deg: float = 0.0
    thrust: int = 0  # 0..65535, RPYT only


STOP = Setpoint(SetpointKind.STOP)
NOTIFY_STOP = Setpoint(SetpointKind.NOTIFY_STOP)


@dataclass(frozen=True, slots=True)
class ArmRequest:
    """``supervisor.send_arming_request(arm)`` (``platform.send_arming_request`` in older cflib)."""

    arm: bool


Command = Setpoint | ArmRequest


@dataclass(frozen=True, slots=True)
class PilotEvent:
    """Something the recorder writes on ``/collector/log``: level "info" / "warning" / "error"."""

    level: str
    text: str


@dataclass(frozen=True, slots=True)
class Step:
    """What one control period produces: commands to send, in order, and events to log."""

    commands: tuple[Command, ...] = ()
    events: tuple[PilotEvent, ...] = field(default=())
