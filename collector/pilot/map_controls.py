"""Adapter. ``dronet-collect map-controls``: a new gamepad mapped by moving each stick when asked
(the direction sets the inversion); the TOML is written atomically."""

from __future__ import annotations

import contextlib
import os
import tempfile
import time
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path

from collector.pilot.controls import Button
from collector.pilot.errors import PilotError
from collector.pilot.gamepad import Pad, PadInfo, list_pads, pump_events, sdl
from collector.pilot.mapping import (
    DEFAULT_MAPPING,
    JOYSTICK_MAPPING,
    AxisMap,
    InputApi,
    PilotMapping,
    RawPad,
    mapping_to_toml,
)

MOVE = 0.5  # an axis counts as moved this far from its rest value
BACK = 0.25  # ... and as let go within this
POLL_S = 0.01
# (pilot axis, prompt, whether the prompted direction is + in the drone's frame)
AXIS_PROMPTS = (
    ("yaw", "move the YAW stick to the RIGHT (turn right), then let it go", False),
    ("pitch", "push the PITCH stick FORWARD (fly forward), then let it go", True),
    ("roll", "move the ROLL stick to the RIGHT (fly sideways to the right), then let it go", False),
    ("thrust", "push the THRUST stick UP (climb), then let it go", True),
)
BUTTON_PROMPTS = (
    (Button.ARM, "press the ARM button"),
    (Button.TAKEOFF, "press the TAKE-OFF button"),
    (Button.LAND, "press the LAND button"),
    (Button.KILL, "press the KILL button (motors off at once: pick one easy to hit)"),
)


def _read(pad: Pad) -> RawPad:
    pump_events()
    return pad.read()


def _rest(pad: Pad, seconds: float = 0.3) -> RawPad:
    deadline = time.monotonic() + seconds
    reading = _read(pad)
    while time.monotonic() < deadline:
        time.sleep(POLL_S)
        reading = _read(pad)
    return reading


def _wait_axis(pad: Pad, rest: RawPad, taken: set[str], timeout_s: float) -> tuple[str, float]:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        now = _read(pad)
        moved = {
            name: value - rest.axes.get(name, 0.0)
            for name, value in now.axes.items()
            if name not in taken and abs(value - rest.axes.get(name, 0.0)) > MOVE
        }
        if moved:
            name = max(moved, key=lambda n: abs(moved[n]))
            while time.monotonic() < deadline:  # let go
                if abs(_read(pad).axes.get(name, 0.0) - rest.axes.get(name, 0.0)) < BACK:
                    return name, moved[name]
                time.sleep(POLL_S)
        time.sleep(POLL_S)
    raise PilotError(f"no stick moved within {timeout_s:g} s; run map-controls again")


def _wait_button(pad: Pad, rest: RawPad, taken: set[str], timeout_s: float) -> str:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        pressed = sorted(_read(pad).buttons - rest.buttons - taken)
        if pressed:
            name = pressed[0]
            while time.monotonic() < deadline and name in _read(pad).buttons:
                time.sleep(POLL_S)
            return name
        time.sleep(POLL_S)
    raise PilotError(f"no button pressed within {timeout_s:g} s; run map-controls again")


def choose_device(pads: list[PadInfo], device: str) -> PadInfo:
    found = [p for p in pads if device.lower() in p.name.lower()]
    if not found:
        names = ", ".join(repr(p.name) for p in pads) or "none"
        raise PilotError(f"no gamepad matches {device!r} (SDL sees: {names}); plug it in")
    return found[0]


def map_controls(
    *,
    device: str = "",
    joystick: bool = False,
    prompt: Callable[[str], None],
    timeout_s: float = 30.0,
) -> PilotMapping:
    """Ask for each stick and button in turn on the first pad matching ``device``."""
    sdl()
    pump_events()
    info = choose_device(list_pads(), device)
    api = InputApi.JOYSTICK if joystick or not info.is_controller else InputApi.CONTROLLER
    base = DEFAULT_MAPPING if api is InputApi.CONTROLLER else JOYSTICK_MAPPING
    pad = Pad(info, api)
    try:
        prompt(f"mapping {info.name!r} ({api.value} inputs); leave the sticks centred")
        rest = _rest(pad)
        axes: dict[str, AxisMap] = {}
        taken: set[str] = set()
        for name, text, prompted_is_positive in AXIS_PROMPTS:
            prompt(text)
            found, delta = _wait_axis(pad, rest, taken, timeout_s)
            taken.add(found)
            invert = (delta > 0) != prompted_is_positive
            axes[name] = replace(base.axis(name), input=found, invert=invert)
            prompt(f"  {name}: {found}{' (inverted)' if invert else ''}")
        buttons: dict[Button, str] = {}
        pressed: set[str] = set()
        for button, text in BUTTON_PROMPTS:
            prompt(text)
            found_button = _wait_button(pad, rest, pressed, timeout_s)
            pressed.add(found_button)
            buttons[button] = found_button
            prompt(f"  {button.value}: {found_button}")
    finally:
        pad.close()
    return replace(
        base,
        device=info.name,
        buttons=buttons,
        yaw=axes["yaw"],
        pitch=axes["pitch"],
        roll=axes["roll"],
        thrust=axes["thrust"],
    )


def write_mapping(path: Path, mapping: PilotMapping) -> None:
    """``path`` written whole or not at all (temp file beside it, then rename)."""
    folder = path.parent
    if not folder.is_dir():
        raise PilotError(f"cannot write {str(path)!r}: folder {str(folder)!r} does not exist")
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".part", dir=folder)
    try:
        with os.fdopen(fd, "w") as out:
            out.write(mapping_to_toml(mapping))
            out.flush()
            os.fsync(out.fileno())
        Path(tmp).replace(path)
    except BaseException:
        with contextlib.suppress(OSError):
            Path(tmp).unlink()
        raise
