"""Pure. Setpoint packets (CRTP ports 3, 7, 8) decoded as the firmware's ``setpoint_t``: m, m/s,
deg, deg/s (yaw positive counter-clockwise), raw thrust; a short packet is the null setpoint."""

from __future__ import annotations

import math
import struct
from dataclasses import dataclass, replace
from enum import IntEnum

RPYT_MIN_THRUST = 1000  # crtp_commander_rpyt.c: below this the motors stay off
RPYT_MAX_THRUST = 60000


class Mode(IntEnum):
    """``stab_mode_t``: how one axis of a setpoint is meant."""

    DISABLE = 0
    ABS = 1
    VELOCITY = 2


@dataclass(frozen=True, slots=True)
class Setpoint:
    """One setpoint (``kind`` names the packet type it came from)."""

    kind: str = "null"
    mode_x: Mode = Mode.DISABLE
    mode_y: Mode = Mode.DISABLE
    mode_z: Mode = Mode.DISABLE
    mode_roll: Mode = Mode.DISABLE
    mode_pitch: Mode = Mode.DISABLE
    mode_yaw: Mode = Mode.DISABLE
    x_m: float = 0.0
    y_m: float = 0.0
    z_m: float = 0.0
    vx_mps: float = 0.0
    vy_mps: float = 0.0
    vz_mps: float = 0.0
    roll_deg: float = 0.0
    pitch_deg: float = 0.0
    yaw_deg: float = 0.0
    roll_rate_dps: float = 0.0
    pitch_rate_dps: float = 0.0
    yaw_rate_dps: float = 0.0
    thrust: float = 0.0
    velocity_body: bool = False

    @property
    def wants_thrust(self) -> bool:
        """Whether the controller spins the motors for it (z controlled, or raw thrust > 0)."""
        return self.mode_z != Mode.DISABLE or self.thrust > 0.0

    def levelled(self) -> Setpoint:
        """The supervisor's *warning, level out* override: attitude 0, yaw rate 0, z kept."""
        return replace(
            self,
            mode_x=Mode.DISABLE,
            mode_y=Mode.DISABLE,
            mode_roll=Mode.ABS,
            mode_pitch=Mode.ABS,
            mode_yaw=Mode.VELOCITY,
            roll_deg=0.0,
            pitch_deg=0.0,
            yaw_rate_dps=0.0,
        )


NULL_SETPOINT = Setpoint()

# generic setpoint types (crtp_commander_generic.c packet_type)
STOP, VELOCITY_WORLD_LEGACY, ZDISTANCE_LEGACY, CPPM, ALT_HOLD, HOVER_LEGACY = 0, 1, 2, 3, 4, 5
FULL_STATE, POSITION, VELOCITY_WORLD, ZDISTANCE, HOVER, MANUAL = 6, 7, 8, 9, 10, 11
GENERIC_KINDS = {
    STOP: "stop",
    VELOCITY_WORLD_LEGACY: "velocity_world",
    ZDISTANCE_LEGACY: "zdistance",
    CPPM: "cppm",
    ALT_HOLD: "alt_hold",
    HOVER_LEGACY: "hover",
    FULL_STATE: "full_state",
    POSITION: "position",
    VELOCITY_WORLD: "velocity_world",
    ZDISTANCE: "zdistance",
    HOVER: "hover",
    MANUAL: "manual",
}


def _floats(body: bytes, n: int) -> tuple[float, ...] | None:
    if len(body) < 4 * n:
        return None
    return struct.unpack_from(f"<{n}f", body)


def decode_rpyt(payload: bytes, *, thrust_locked: bool) -> Setpoint:
    """Port 3 ``<fffH``: roll, pitch (deg, angle mode), yaw rate (deg/s, **negated**), thrust.

    ``decode_rpyt(struct.pack('<fffH', 0, 0, 30, 0), thrust_locked=False).yaw_rate_dps == -30``.
    """
    if len(payload) < 14:
        return Setpoint(kind="rpyt")
    roll, pitch, yaw, thrust = struct.unpack_from("<fffH", payload)
    raw = 0.0 if thrust_locked or thrust < RPYT_MIN_THRUST else float(min(thrust, RPYT_MAX_THRUST))
    return Setpoint(
        kind="rpyt",
        mode_roll=Mode.ABS,
        mode_pitch=Mode.ABS,
        mode_yaw=Mode.VELOCITY,
        roll_deg=roll,
        pitch_deg=pitch,
        yaw_rate_dps=-yaw,  # "legacy rate input is inverted"
        thrust=raw,
    )


def decode_generic(payload: bytes) -> Setpoint:
    """Port 7 channel 0: a type byte, then that type's packed body (protocols.md §4.1)."""
    if not payload:
        return NULL_SETPOINT
    kind, body = payload[0], payload[1:]
    name = GENERIC_KINDS.get(kind, "unknown")
    legacy_sign = -1.0 if kind in (VELOCITY_WORLD_LEGACY, ZDISTANCE_LEGACY, HOVER_LEGACY) else 1.0
    if kind in (HOVER, HOVER_LEGACY):
        v = _floats(body, 4)
        if v is None:
            return Setpoint(kind=name)
        return Setpoint(
            kind=name,
            mode_x=Mode.VELOCITY,
            mode_y=Mode.VELOCITY,
            mode_z=Mode.ABS,
            mode_yaw=Mode.VELOCITY,
            vx_mps=v[0],
            vy_mps=v[1],
            yaw_rate_dps=legacy_sign * v[2],
            z_m=v[3],
            velocity_body=True,
        )
    if kind in (VELOCITY_WORLD, VELOCITY_WORLD_LEGACY):
        v = _floats(body, 4)
        if v is None:
            return Setpoint(kind=name)
        return Setpoint(
            kind=name,
            mode_x=Mode.VELOCITY,
            mode_y=Mode.VELOCITY,
            mode_z=Mode.VELOCITY,
            mode_yaw=Mode.VELOCITY,
            vx_mps=v[0],
            vy_mps=v[1],
            vz_mps=v[2],
            yaw_rate_dps=legacy_sign * v[3],
        )
    if kind in (ZDISTANCE, ZDISTANCE_LEGACY, ALT_HOLD):
        v = _floats(body, 4)
        if v is None:
            return Setpoint(kind=name)
        z_mode = Mode.VELOCITY if kind == ALT_HOLD else Mode.ABS
        return Setpoint(
            kind=name,
            mode_z=z_mode,
            mode_roll=Mode.ABS,
            mode_pitch=Mode.ABS,
            mode_yaw=Mode.VELOCITY,
            roll_deg=v[0],
            pitch_deg=v[1],
            yaw_rate_dps=legacy_sign * v[2],
            z_m=v[3] if z_mode == Mode.ABS else 0.0,
            vz_mps=v[3] if z_mode == Mode.VELOCITY else 0.0,
        )
    if kind == POSITION:
        v = _floats(body, 4)
        if v is None:
            return Setpoint(kind=name)
        return Setpoint(
            kind=name,
            mode_x=Mode.ABS,
            mode_y=Mode.ABS,
            mode_z=Mode.ABS,
            mode_yaw=Mode.ABS,
            x_m=v[0],
            y_m=v[1],
            z_m=v[2],
            yaw_deg=v[3],
        )
    if kind == MANUAL:
        if len(body) < 15:
            return Setpoint(kind=name)
        roll, pitch, yaw_rate, thrust, rate = struct.unpack_from("<fffHB", body)
        attitude = Mode.VELOCITY if rate else Mode.ABS
        return Setpoint(
            kind=name,
            mode_roll=attitude,
            mode_pitch=attitude,
            mode_yaw=Mode.VELOCITY,
            roll_deg=0.0 if rate else roll,
            pitch_deg=0.0 if rate else pitch,
            roll_rate_dps=roll if rate else 0.0,
            pitch_rate_dps=pitch if rate else 0.0,
            yaw_rate_dps=yaw_rate,
            thrust=float(thrust),
        )
    if kind == FULL_STATE:
        if len(body) < 18:
            return Setpoint(kind=name)
        x, y, z, vx, vy, vz = struct.unpack_from("<6h", body)
        return Setpoint(
            kind=name,
            mode_x=Mode.ABS,
            mode_y=Mode.ABS,
            mode_z=Mode.ABS,
            x_m=x / 1000,
            y_m=y / 1000,
            z_m=z / 1000,
            vx_mps=vx / 1000,
            vy_mps=vy / 1000,
            vz_mps=vz / 1000,
        )
    if kind == CPPM:
        if len(body) < 9:
            return Setpoint(kind=name)
        roll_ch, pitch_ch, yaw_ch, thrust_ch = struct.unpack_from("<4H", body, 1)
        return Setpoint(
            kind=name,
            mode_roll=Mode.ABS,
            mode_pitch=Mode.ABS,
            mode_yaw=Mode.VELOCITY,
            roll_deg=-(roll_ch - 1500) / 500 * 50.0,  # cppm.angRoll default 50 deg
            pitch_deg=-(pitch_ch - 1500) / 500 * 50.0,
            yaw_rate_dps=-(yaw_ch - 1500) / 500 * 400.0,  # cppm.rateYaw default 400 deg/s
            thrust=max(0.0, (thrust_ch - 1000) / 1000 * 65535.0),
        )
    return Setpoint(kind=name)  # stop, and unknown types: the zeroed setpoint


@dataclass(frozen=True, slots=True)
class HighLevelCommand:
    """A port-8 command: take-off or land to ``height_m`` over ``duration_s``, or stop."""

    command: str  # "takeoff" | "land" | "stop" | "group_mask" | "unsupported"
    group_mask: int = 0
    height_m: float = 0.0
    duration_s: float = 0.0
    yaw_rad: float = 0.0
    use_current_yaw: bool = True
    relative: bool = False
    velocity_mps: float = 0.0  # take-off/land with velocity: average speed (0 = default)
    by_velocity: bool = False  # the duration follows from the distance and the velocity


HL_GROUP_MASK, HL_TAKEOFF, HL_LAND, HL_STOP = 0, 1, 2, 3
HL_TAKEOFF_2, HL_LAND_2, HL_TAKEOFF_VELOCITY, HL_LAND_VELOCITY = 7, 8, 9, 10


def decode_high_level(payload: bytes) -> HighLevelCommand:
    """Port 8: ``decode_high_level(struct.pack('<BBff?f', 7, 0, 0.4, 0.0, False, 2.0))`` is a
    take-off to 0.4 m in 2 s turning to yaw 0 (cflib's ``takeoff(0.4, 2.0)``)."""
    if not payload:
        return HighLevelCommand("unsupported")
    cmd, body = payload[0], payload[1:]
    try:
        if cmd == HL_GROUP_MASK:
            return HighLevelCommand("group_mask", group_mask=body[0])
        if cmd == HL_STOP:
            return HighLevelCommand("stop", group_mask=body[0])
        if cmd in (HL_TAKEOFF, HL_LAND):
            mask, height, duration = struct.unpack_from("<Bff", body)
            return HighLevelCommand(
                "takeoff" if cmd == HL_TAKEOFF else "land", mask, height, duration
            )
        if cmd in (HL_TAKEOFF_2, HL_LAND_2):
            mask, height, yaw, use_current, duration = struct.unpack_from("<Bff?f", body)
            return HighLevelCommand(
                "takeoff" if cmd == HL_TAKEOFF_2 else "land",
                mask,
                height,
                duration,
                yaw,
                use_current,
            )
        if cmd in (HL_TAKEOFF_VELOCITY, HL_LAND_VELOCITY):
            mask, height, relative, yaw, use_current, velocity = struct.unpack_from("<Bf?f?f", body)
            return HighLevelCommand(
                "takeoff" if cmd == HL_TAKEOFF_VELOCITY else "land",
                mask,
                height,
                0.0,
                yaw,
                use_current,
                relative,
                velocity,
                by_velocity=True,
            )
    except (struct.error, IndexError):
        return HighLevelCommand("unsupported")
    return HighLevelCommand("unsupported")


def smooth_step(s: float) -> tuple[float, float]:
    """The no-jerk 7th-order ramp on s in [0, 1]: (position fraction, its derivative d/ds).

    Zero velocity, acceleration and jerk at both ends: ``smooth_step(0.5) == (0.5, 2.1875)``.
    """
    s = min(1.0, max(0.0, s))
    p = s**4 * (35 - 84 * s + 70 * s**2 - 20 * s**3)
    dp = 140 * s**3 * (1 - s) ** 3
    return p, dp


def wrap_deg(angle: float) -> float:
    """An angle in degrees wrapped to [-180, 180)."""
    return (angle + 180.0) % 360.0 - 180.0


def shortest_rad(start: float, goal: float) -> float:
    """``goal`` expressed as the nearest equivalent angle to ``start`` (rad)."""
    return start + (goal - start + math.pi) % (2 * math.pi) - math.pi
