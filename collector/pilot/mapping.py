"""Pure. The pilot mapping: which stick is which axis, inversion, dead zone, expo
``(1 - e)·x + e·x³`` and the flight limits (full yaw stick = ``max_yaw_rate_dps``, default 90 =
yaw_rate 1.0); mappings live in TOML."""

from __future__ import annotations

import math
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass, field, fields, replace
from enum import StrEnum
from typing import Any

from collector.pilot.controls import Button, Controls
from schemas.errors import ConfigError
from schemas.wire import YAW_RATE_FULL_STICK_DPS

AXIS_RAW_MAX = 32767  # SDL axes are int16; -32768 clips to -1


class InputApi(StrEnum):
    CONTROLLER = "controller"  # SDL GameController names: any pad SDL knows (Xbox, PS4, ...)
    JOYSTICK = "joystick"  # raw SDL joystick indices: "a0".."aN", "b0".."bN"


class FlightMode(StrEnum):
    HOVER = "hover"  # assisted (flow deck): vx, vy, yaw rate, height
    MANUAL = "manual"  # roll, pitch, yaw rate, thrust


CONTROLLER_AXES = ("leftx", "lefty", "rightx", "righty", "lefttrigger", "righttrigger")
CONTROLLER_BUTTONS = (
    "a", "b", "x", "y", "back", "guide", "start", "leftstick", "rightstick", "leftshoulder",
    "rightshoulder", "dpup", "dpdown", "dpleft", "dpright", "misc1", "paddle1", "paddle2",
    "paddle3", "paddle4", "touchpad",
)  # fmt: skip
PILOT_AXES = ("yaw", "pitch", "roll", "thrust")


@dataclass(frozen=True, slots=True)
class AxisMap:
    """One pilot axis: the device input it reads and how that reading is shaped."""

    input: str  # "leftx" (controller) or "a3" (joystick)
    invert: bool = False
    dead_zone: float = 0.1  # fraction of the travel around the centre that reads 0
    expo: float = 0.0  # 0 = linear, 1 = cubic


@dataclass(frozen=True, slots=True)
class FlightLimits:
    """What full stick means and how take-off and landing go (hover mode unless noted)."""

    mode: FlightMode = FlightMode.HOVER
    max_yaw_rate_dps: float = YAW_RATE_FULL_STICK_DPS
    max_speed_mps: float = 0.5  # full pitch / roll stick
    max_climb_mps: float = 0.5  # full thrust stick moves the height target this fast
    takeoff_height_m: float = 1.0
    min_height_m: float = 0.2
    max_height_m: float = 2.0
    takeoff_speed_mps: float = 0.5
    land_speed_mps: float = 0.3
    hover_before_land_s: float = 1.0  # device lost mid-flight: hover this long, then land
    kill_stop_s: float = 0.3  # stop setpoints are repeated this long, then notify-stop
    arm_timeout_s: float = 2.0  # the drone must confirm an arm within this (asked every 0.1 s)
    max_tilt_deg: float = 30.0  # manual mode: full roll / pitch stick
    min_thrust: int = 16250  # manual mode: thrust just above 0 stick (25 % of 65000)
    max_thrust: int = 52000  # manual mode: full thrust stick (80 %)


@dataclass(frozen=True, slots=True)
class PilotMapping:
    """A gamepad mapping plus the flight limits (the whole ``--pilot-config`` file)."""

    api: InputApi = InputApi.CONTROLLER
    device: str = ""  # substring of the device name to pick; "" = the first pad
    yaw: AxisMap = AxisMap("leftx", invert=True, dead_zone=0.12, expo=0.2)
    pitch: AxisMap = AxisMap("righty", invert=True)
    roll: AxisMap = AxisMap("rightx", invert=True)
    thrust: AxisMap = AxisMap("lefty", invert=True, dead_zone=0.15)
    buttons: Mapping[Button, str] = field(
        default_factory=lambda: {
            Button.ARM: "a",
            Button.TAKEOFF: "y",
            Button.LAND: "x",
            Button.KILL: "b",
        }
    )
    flight: FlightLimits = FlightLimits()

    def axis(self, name: str) -> AxisMap:
        found: AxisMap = getattr(self, name)
        return found


# Mode 2 (left stick: thrust + yaw; right stick: pitch + roll) for pads SDL knows by name.
DEFAULT_MAPPING = PilotMapping()
# The same layout by raw index (an SDL joystick that is not a known GameController).
JOYSTICK_MAPPING = PilotMapping(
    api=InputApi.JOYSTICK,
    yaw=replace(DEFAULT_MAPPING.yaw, input="a0"),
    pitch=replace(DEFAULT_MAPPING.pitch, input="a3"),
    roll=replace(DEFAULT_MAPPING.roll, input="a2"),
    thrust=replace(DEFAULT_MAPPING.thrust, input="a1"),
    buttons={Button.ARM: "b0", Button.TAKEOFF: "b3", Button.LAND: "b2", Button.KILL: "b1"},
)


def normalise_raw(raw: int) -> float:
    """An SDL int16 axis reading as [-1, 1]: ``normalise_raw(-32768) == -1.0``."""
    return max(-1.0, min(1.0, raw / AXIS_RAW_MAX))


def shape_axis(value: float, axis: AxisMap) -> float:
    """Invert, dead zone, expo: odd, monotone, 0 inside the dead zone, ±1 at full stick.

    ``shape_axis(0.56, AxisMap("leftx", dead_zone=0.12)) == 0.5``.
    """
    v = max(-1.0, min(1.0, float(value)))
    if math.isnan(v):
        return 0.0
    if axis.invert:
        v = -v
    magnitude = abs(v)
    if magnitude <= axis.dead_zone:
        return 0.0
    x = (magnitude - axis.dead_zone) / (1.0 - axis.dead_zone)
    y = (1.0 - axis.expo) * x + axis.expo * x**3
    return math.copysign(min(1.0, y), v)


# ------------------------------------------------------------------------------------ TOML
def _valid_input(api: InputApi, kind: str, value: str) -> bool:
    if api is InputApi.CONTROLLER:
        return value in (CONTROLLER_AXES if kind == "axis" else CONTROLLER_BUTTONS)
    prefix = "a" if kind == "axis" else "b"
    return value.startswith(prefix) and value[1:].isdigit() and len(value) <= 4


def _expect(source: str, key: str, value: object, kind: type | tuple[type, ...]) -> Any:
    if isinstance(value, bool) and kind in (int, float, (int, float)):
        raise ConfigError(f"{source}: {key} = {value!r} must be a number")
    if not isinstance(value, kind):
        name = kind.__name__ if isinstance(kind, type) else "number"
        raise ConfigError(f"{source}: {key} = {value!r} must be a {name}")
    return value


def _unknown(source: str, where: str, table: Mapping[str, object], known: tuple[str, ...]) -> None:
    for key in table:
        if key not in known:
            raise ConfigError(
                f"{source}: unknown key {where}{key!r}; known: {', '.join(sorted(known))}"
            )


def _parse_axis(source: str, name: str, table: object, api: InputApi, base: AxisMap) -> AxisMap:
    where = f"axes.{name}"
    entries: dict[str, Any] = _expect(source, where, table, dict)
    _unknown(source, f"{where}.", entries, ("input", "invert", "dead_zone", "expo"))
    axis = base
    if "input" in entries:
        value = _expect(source, f"{where}.input", entries["input"], str)
        if not _valid_input(api, "axis", value):
            hint = ", ".join(CONTROLLER_AXES) if api is InputApi.CONTROLLER else '"a0".."a99"'
            raise ConfigError(f"{source}: {where}.input = {value!r} is not an axis; use {hint}")
        axis = replace(axis, input=value)
    if "invert" in entries:
        axis = replace(axis, invert=_expect(source, f"{where}.invert", entries["invert"], bool))
    shaping: dict[str, Any] = {}
    for key, upper in (("dead_zone", 0.9), ("expo", 1.0)):
        if key in entries:
            number = float(_expect(source, f"{where}.{key}", entries[key], (int, float)))
            if not 0.0 <= number <= upper:
                raise ConfigError(f"{source}: {where}.{key} = {number!r} must be in [0, {upper}]")
            shaping[key] = number
    return replace(axis, **shaping)


def _parse_flight(source: str, table: object) -> FlightLimits:
    entries: dict[str, Any] = _expect(source, "flight", table, dict)
    names = tuple(f.name for f in fields(FlightLimits))
    _unknown(source, "flight.", entries, names)
    changes: dict[str, Any] = {}
    for key, value in entries.items():
        if key == "mode":
            text = _expect(source, "flight.mode", value, str)
            if text not in tuple(FlightMode):
                raise ConfigError(f"{source}: flight.mode = {text!r}; use 'hover' or 'manual'")
            changes["mode"] = FlightMode(text)
        elif key in ("min_thrust", "max_thrust"):
            number = _expect(source, f"flight.{key}", value, int)
            if not 0 <= number <= 0xFFFF:
                raise ConfigError(f"{source}: flight.{key} = {number!r} must be in [0, 65535]")
            changes[key] = number
        else:
            number = float(_expect(source, f"flight.{key}", value, (int, float)))
            if not (math.isfinite(number) and number > 0):
                raise ConfigError(f"{source}: flight.{key} = {value!r} must be a number > 0")
            changes[key] = number
    limits = replace(FlightLimits(), **changes)
    if not limits.min_height_m <= limits.takeoff_height_m <= limits.max_height_m:
        raise ConfigError(
            f"{source}: flight.takeoff_height_m = {limits.takeoff_height_m!r} must lie between "
            f"min_height_m ({limits.min_height_m!r}) and max_height_m ({limits.max_height_m!r})"
        )
    if limits.min_thrust > limits.max_thrust:
        raise ConfigError(f"{source}: flight.min_thrust must not exceed flight.max_thrust")
    return limits


def parse_mapping(text: str, *, source: str) -> PilotMapping:
    """A mapping from TOML text; missing keys keep the defaults of the file's ``api``.

    Raises ConfigError naming ``source`` and the key on any bad value.
    """
    try:
        doc = tomllib.loads(text)
    except tomllib.TOMLDecodeError as err:
        raise ConfigError(f"{source}: not valid TOML ({err})") from None
    _unknown(source, "", doc, ("gamepad", "axes", "buttons", "flight"))
    pad = _expect(source, "gamepad", doc.get("gamepad", {}), dict)
    _unknown(source, "gamepad.", pad, ("api", "device"))
    api_text = _expect(source, "gamepad.api", pad.get("api", "controller"), str)
    if api_text not in tuple(InputApi):
        raise ConfigError(f"{source}: gamepad.api = {api_text!r}; use 'controller' or 'joystick'")
    api = InputApi(api_text)
    mapping = DEFAULT_MAPPING if api is InputApi.CONTROLLER else JOYSTICK_MAPPING
    mapping = replace(mapping, device=_expect(source, "gamepad.device", pad.get("device", ""), str))
    axes = _expect(source, "axes", doc.get("axes", {}), dict)
    _unknown(source, "axes.", axes, PILOT_AXES)
    shaped: dict[str, Any] = {}
    for name, table in axes.items():
        shaped[name] = _parse_axis(source, name, table, api, mapping.axis(name))
    mapping = replace(mapping, **shaped)
    buttons_table = _expect(source, "buttons", doc.get("buttons", {}), dict)
    _unknown(source, "buttons.", buttons_table, tuple(b.value for b in Button))
    buttons = dict(mapping.buttons)
    for key, value in buttons_table.items():
        text = _expect(source, f"buttons.{key}", value, str)
        if not _valid_input(api, "button", text):
            hint = ", ".join(CONTROLLER_BUTTONS) if api is InputApi.CONTROLLER else '"b0".."b99"'
            raise ConfigError(f"{source}: buttons.{key} = {text!r} is not a button; use {hint}")
        buttons[Button(key)] = text
    mapping = replace(mapping, buttons=buttons)
    if "flight" in doc:
        mapping = replace(mapping, flight=_parse_flight(source, doc["flight"]))
    return mapping


def _toml_value(value: object) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, StrEnum):
        return f'"{value.value}"'
    if isinstance(value, str):
        escaped = value.replace("\\", "\\\\").replace('"', '\\"')
        return f'"{escaped}"'
    if isinstance(value, float):
        return repr(value)
    return str(value)


def mapping_to_toml(mapping: PilotMapping) -> str:
    """The TOML text :func:`parse_mapping` reads back to an equal mapping."""
    lines = [
        "# dronet-collect pilot mapping (`dronet-collect record --pilot gamepad --pilot-config F`)",
        "[gamepad]",
        f"api = {_toml_value(mapping.api)}  # controller: SDL pad names; joystick: raw indices",
        f"device = {_toml_value(mapping.device)}  # part of the pad's name; empty = the first pad",
    ]
    for name in PILOT_AXES:
        axis = mapping.axis(name)
        lines += ["", f"[axes.{name}]"]
        lines += [f"{f.name} = {_toml_value(getattr(axis, f.name))}" for f in fields(AxisMap)]
    lines += ["", "[buttons]"]
    lines += [f"{b.value} = {_toml_value(mapping.buttons[b])}" for b in Button]
    lines += ["", "[flight]"]
    lines += [
        f"{f.name} = {_toml_value(getattr(mapping.flight, f.name))}" for f in fields(FlightLimits)
    ]
    return "\n".join(lines) + "\n"


@dataclass(frozen=True, slots=True)
class RawPad:
    """One reading of a device by input name: axes in [-1, 1] (triggers in [0, 1]), buttons
    held down. Names follow the device's api (``"leftx"``/``"a"`` or ``"a0"``/``"b0"``)."""

    axes: Mapping[str, float]
    buttons: frozenset[str]


def controls_from_pad(raw: RawPad, mapping: PilotMapping) -> Controls:
    """The pilot's controls from a device reading (an input the device lacks reads 0 / up)."""

    def axis(name: str) -> float:
        return shape_axis(raw.axes.get(mapping.axis(name).input, 0.0), mapping.axis(name))

    held = frozenset(b for b, name in mapping.buttons.items() if name in raw.buttons)
    return Controls(axis("yaw"), axis("pitch"), axis("roll"), axis("thrust"), held)
