"""map-controls against a virtual SDL game controller: the prompts are answered by moving it."""

from __future__ import annotations

import threading
import time
from pathlib import Path

import pytest

from collector.pilot.controls import Button
from collector.pilot.errors import PilotError
from collector.pilot.map_controls import map_controls, write_mapping
from collector.pilot.mapping import InputApi, parse_mapping
from tests.collector.pilot.virtual_pad import VirtualPad

# a pad wired oddly: yaw on the right stick, pitch pushed forward reads +, kill on "y"
ANSWERS = {
    "YAW": ("axis", "rightx", 0.9),
    "PITCH": ("axis", "lefty", 0.9),
    "ROLL": ("axis", "leftx", -0.9),
    "THRUST": ("axis", "righty", -0.9),
    "ARM": ("button", "start", 1),
    "TAKE-OFF": ("button", "a", 1),
    "LAND": ("button", "x", 1),
    "KILL": ("button", "y", 1),
}


def answer(pad: VirtualPad, text: str) -> None:
    for word, (kind, name, value) in ANSWERS.items():
        if f"the {word} " in text:
            time.sleep(0.1)
            if kind == "axis":
                pad.set_axis(name, float(value))
                time.sleep(0.15)
                pad.set_axis(name, 0.0)
            else:
                pad.set_button(name, True)
                time.sleep(0.15)
                pad.set_button(name, False)
            return


def test_map_a_pad_by_answering_the_prompts(tmp_path: Path) -> None:
    pad = VirtualPad()
    prompts: list[str] = []

    def prompt(text: str) -> None:
        prompts.append(text)
        threading.Thread(target=answer, args=(pad, text), daemon=True).start()

    try:
        mapping = map_controls(device="Virtual", prompt=prompt, timeout_s=10.0)
    finally:
        pad.detach()
    assert mapping.api is InputApi.CONTROLLER and mapping.device == "Virtual Controller"
    assert (mapping.yaw.input, mapping.yaw.invert) == ("rightx", True)  # right = turn right
    assert (mapping.pitch.input, mapping.pitch.invert) == ("lefty", False)
    assert (mapping.roll.input, mapping.roll.invert) == ("leftx", False)
    assert (mapping.thrust.input, mapping.thrust.invert) == ("righty", True)
    assert mapping.buttons == {
        Button.ARM: "start",
        Button.TAKEOFF: "a",
        Button.LAND: "x",
        Button.KILL: "y",
    }
    out = tmp_path / "pad.toml"
    write_mapping(out, mapping)
    assert parse_mapping(out.read_text(), source=str(out)) == mapping
    assert [p.name for p in tmp_path.iterdir()] == ["pad.toml"]  # no temp file left
    assert any("move the YAW stick to the RIGHT" in p for p in prompts)


def test_nothing_moves_is_a_clear_error() -> None:
    pad = VirtualPad()
    try:
        with pytest.raises(PilotError, match=r"no stick moved within 0\.5 s"):
            map_controls(device="Virtual", prompt=lambda _text: None, timeout_s=0.5)
    finally:
        pad.detach()


def test_no_such_pad_and_no_such_folder(tmp_path: Path) -> None:
    with pytest.raises(PilotError, match="no gamepad matches 'Nope'"):
        map_controls(device="Nope", prompt=lambda _text: None)
    from collector.pilot.mapping import DEFAULT_MAPPING

    with pytest.raises(PilotError, match="does not exist"):
        write_mapping(tmp_path / "missing" / "pad.toml", DEFAULT_MAPPING)
