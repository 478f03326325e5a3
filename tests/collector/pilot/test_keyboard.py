"""Keyboard flying: key names to sticks, and the terminal source on a real pseudo-terminal."""

from __future__ import annotations

import os
import time

import pytest

from collector.pilot.controls import Button
from collector.pilot.errors import PilotError
from collector.pilot.keys import KEY_STICK, canonical_key, controls_from_keys
from collector.pilot.sources import KeySource, TerminalKeyboard, decode_terminal


def test_keys_to_controls() -> None:
    c = controls_from_keys({"w", "a"})
    assert (c.pitch, c.yaw, c.roll, c.thrust) == (KEY_STICK, KEY_STICK, 0.0, 0.0)
    assert controls_from_keys({"w", "s"}).pitch == 0.0  # opposite keys cancel
    assert controls_from_keys({"d", "shift"}).yaw == -1.0  # right, full stick
    assert controls_from_keys({"space"}).buttons == {Button.KILL}
    assert controls_from_keys({"m", "t", "l", "k"}).buttons == set(Button)


def test_browser_key_names() -> None:
    assert [canonical_key(k) for k in ("ArrowUp", " ", "W", "Shift")] == [
        "up",
        "space",
        "w",
        "shift",
    ]
    page = KeySource()
    page.set_keys({"ArrowLeft", " "})
    c = page.controls(0)
    assert c.yaw == KEY_STICK and c.buttons == {Button.KILL} and c.connected
    page.set_connected(False)  # the page went away: nothing held, and it says so
    gone = page.controls(0)
    assert not gone.connected and gone.buttons == frozenset()


def test_terminal_bytes() -> None:
    assert decode_terminal(b"w\x1b[Da \x1b[A") == ["w", "left", "a", "space", "up"]
    assert decode_terminal(b"W") == ["w", "shift"]


def test_the_terminal_holds_a_key_until_its_repeats_stop() -> None:
    master, slave = os.openpty()
    keyboard = TerminalKeyboard(fd=slave, first_hold_s=0.3, repeat_hold_s=0.1)
    try:
        os.write(master, b"a")
        time.sleep(0.1)
        assert keyboard.controls(time.monotonic_ns()).yaw == KEY_STICK
        for _ in range(6):  # auto-repeat every 50 ms keeps it held
            time.sleep(0.05)
            os.write(master, b"a")
        time.sleep(0.05)
        assert keyboard.controls(time.monotonic_ns()).yaw == KEY_STICK
        time.sleep(0.2)  # repeats stopped: released after repeat_hold_s
        assert keyboard.controls(time.monotonic_ns()).yaw == 0.0
        os.write(master, b" ")
        time.sleep(0.1)
        assert keyboard.controls(time.monotonic_ns()).buttons == {Button.KILL}
    finally:
        keyboard.close()
        os.close(master)
        os.close(slave)


def test_no_terminal_is_one_clear_error() -> None:
    read_end, write_end = os.pipe()
    try:
        with pytest.raises(PilotError, match="standard input is not a tty"):
            TerminalKeyboard(fd=read_end)
    finally:
        os.close(read_end)
        os.close(write_end)
