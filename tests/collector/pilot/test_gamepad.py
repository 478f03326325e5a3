"""The gamepad source through real SDL2, fed by a virtual SDL game controller (headless)."""

from __future__ import annotations

import time
from collections.abc import Callable, Iterator

import pytest

from collector.pilot.controls import Button, Controls
from collector.pilot.errors import PilotError
from collector.pilot.gamepad import GamepadPilot, list_pads
from collector.pilot.mapping import DEFAULT_MAPPING, AxisMap, shape_axis
from tests.collector.pilot.virtual_pad import VirtualPad


@pytest.fixture
def pad() -> Iterator[VirtualPad]:
    virtual = VirtualPad()
    yield virtual
    virtual.detach()


def wait_for(
    source: GamepadPilot, check: Callable[[Controls], bool], timeout_s: float = 3.0
) -> Controls:
    deadline = time.monotonic() + timeout_s
    while True:
        controls = source.controls(time.monotonic_ns())
        if check(controls) or time.monotonic() > deadline:
            return controls
        time.sleep(0.005)


def test_sdl_sees_the_virtual_pad_as_a_game_controller(pad: VirtualPad) -> None:
    assert any(p.is_controller and p.name == "Virtual Controller" for p in list_pads())


def test_sticks_and_buttons_arrive_shaped(pad: VirtualPad) -> None:
    source = GamepadPilot(DEFAULT_MAPPING)
    source.start()
    try:
        pad.set_axis("leftx", 0.7)  # yaw stick right
        pad.set_axis("righty", -0.4)  # pitch stick forward (SDL y is down)
        pad.set_button("b", True)
        got = wait_for(source, lambda c: c.yaw != 0 and c.pitch != 0 and bool(c.buttons))
        raw_x = round(0.7 * 32767) / 32767
        assert got.yaw == pytest.approx(shape_axis(raw_x, DEFAULT_MAPPING.yaw), abs=1e-9)
        assert got.yaw < 0  # right = negative yaw rate (left positive)
        assert got.pitch == pytest.approx(
            shape_axis(round(-0.4 * 32767) / 32767, DEFAULT_MAPPING.pitch), abs=1e-9
        )
        assert got.buttons == {Button.KILL} and got.connected
        pad.set_axis("leftx", 0.05)  # inside the dead zone
        assert wait_for(source, lambda c: c.yaw == 0.0).yaw == 0.0
    finally:
        source.close()


def test_unplugging_reads_disconnected_and_a_new_pad_reconnects(pad: VirtualPad) -> None:
    source = GamepadPilot(DEFAULT_MAPPING)
    source.start()
    try:
        pad.set_axis("leftx", -1.0)
        assert wait_for(source, lambda c: c.yaw == 1.0).yaw == 1.0
        pad.detach()
        gone = wait_for(source, lambda c: not c.connected)
        assert not gone.connected and gone.yaw == 0.0
        again = VirtualPad()
        try:
            assert wait_for(source, lambda c: c.connected).connected
        finally:
            again.detach()
    finally:
        source.close()


def test_no_matching_pad_is_one_clear_error(pad: VirtualPad) -> None:
    from dataclasses import replace

    source = GamepadPilot(replace(DEFAULT_MAPPING, device="DualSense"))
    with pytest.raises(PilotError, match=r"none matches gamepad\.device = 'DualSense'"):
        source.start(timeout_s=0.2)


def test_a_custom_axis_mapping(pad: VirtualPad) -> None:
    from dataclasses import replace

    mapping = replace(DEFAULT_MAPPING, yaw=AxisMap("rightx", invert=False, dead_zone=0.0, expo=0.0))
    source = GamepadPilot(mapping)
    source.start()
    try:
        pad.set_axis("rightx", 0.5)
        got = wait_for(source, lambda c: c.yaw != 0)
        assert got.yaw == pytest.approx(round(0.5 * 32767) / 32767)
    finally:
        source.close()
