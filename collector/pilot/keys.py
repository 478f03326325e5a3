"""Pure. Keyboard flying: canonical key names (:func:`canonical_key`) to sticks and buttons; a held
key is a partial stick, with shift full; kill is space (or ``k``), always."""

from __future__ import annotations

from collections.abc import Iterable

from collector.pilot.controls import Button, Controls

KEY_STICK = 0.6  # a held key deflects the stick this much; with shift, fully
# key -> (axis, sign)
AXIS_KEYS: dict[str, tuple[str, float]] = {
    "w": ("pitch", 1.0),
    "s": ("pitch", -1.0),
    "up": ("pitch", 1.0),
    "down": ("pitch", -1.0),
    "a": ("yaw", 1.0),
    "d": ("yaw", -1.0),
    "left": ("yaw", 1.0),
    "right": ("yaw", -1.0),
    "q": ("roll", 1.0),
    "e": ("roll", -1.0),
    "r": ("thrust", 1.0),
    "f": ("thrust", -1.0),
}
BUTTON_KEYS: dict[str, Button] = {
    "m": Button.ARM,
    "t": Button.TAKEOFF,
    "l": Button.LAND,
    "space": Button.KILL,
    "k": Button.KILL,
}
HELP = (
    "keys: m arm/disarm, t take off, l land, SPACE or k KILL; w/s forward/back, a/d yaw "
    "left/right (or arrows), q/e sideways, r/f up/down; Shift = full stick"
)
_BROWSER = {" ": "space", "arrowup": "up", "arrowdown": "down", "arrowleft": "left",
            "arrowright": "right", "spacebar": "space"}  # fmt: skip


def canonical_key(name: str) -> str:
    """A browser ``KeyboardEvent.key`` (or a terminal character) as a canonical key name:
    ``canonical_key("ArrowUp") == "up"``, ``canonical_key("W") == "w"``."""
    lowered = name.lower()
    return _BROWSER.get(lowered, lowered)


def controls_from_keys(pressed: Iterable[str], *, connected: bool = True) -> Controls:
    """The controls a set of held canonical keys stands for (opposite keys cancel)."""
    keys = frozenset(pressed)
    scale = 1.0 if "shift" in keys else KEY_STICK
    axes = {"yaw": 0.0, "pitch": 0.0, "roll": 0.0, "thrust": 0.0}
    for key in keys:
        hit = AXIS_KEYS.get(key)
        if hit is not None:
            axes[hit[0]] += hit[1]
    v = {name: max(-1.0, min(1.0, value)) * scale for name, value in axes.items()}
    buttons = frozenset(BUTTON_KEYS[k] for k in keys if k in BUTTON_KEYS)
    return Controls(v["yaw"], v["pitch"], v["roll"], v["thrust"], buttons, connected)
