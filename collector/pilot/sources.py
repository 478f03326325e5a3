"""Adapter. Pilot sources: the :class:`PilotSource` seam, browser-fed keys (:class:`KeySource`) and
the terminal keyboard (:class:`TerminalKeyboard`: raw tty, "held" from auto-repeat timing)."""

from __future__ import annotations

import contextlib
import os
import select
import sys
import termios
import threading
import time
import tty
from collections.abc import Callable, Iterable
from typing import Protocol

from collector.pilot.controls import Controls
from collector.pilot.errors import PilotError
from collector.pilot.keys import canonical_key, controls_from_keys
from collector.pilot.safety import FlightPhase

FIRST_HOLD_S = 0.7  # > the common 250-660 ms auto-repeat delays
REPEAT_HOLD_S = 0.15  # > the interval of a 10 Hz auto-repeat
_ESCAPES = {b"\x1b[A": "up", b"\x1b[B": "down", b"\x1b[C": "right", b"\x1b[D": "left"}


class PilotSource(Protocol):
    """What flies: read by the setpoint loop once per control period (from its own thread)."""

    name: str

    def controls(self, now_ns: int) -> Controls:
        """The sticks and buttons now (``connected=False`` when the device is gone)."""
        ...

    def on_phase(self, phase: FlightPhase) -> None:
        """The phase after this period's step (an autopilot presses its buttons from it)."""
        ...

    def close(self) -> None: ...


class KeySource:
    """Keys held right now, set from outside (a web page): ``set_keys(frozenset({"w"}))``.

    ``set_connected(False)`` when the page goes away: the drone hovers, then lands.
    """

    name = "keyboard"

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._keys: frozenset[str] = frozenset()
        self._connected = True
        self.phase = FlightPhase.DISARMED

    def set_keys(self, pressed: Iterable[str]) -> None:
        keys = frozenset(canonical_key(k) for k in pressed)
        with self._lock:
            self._keys = keys

    def set_connected(self, connected: bool) -> None:
        with self._lock:
            self._connected = connected
            if not connected:
                self._keys = frozenset()

    def controls(self, now_ns: int) -> Controls:
        with self._lock:
            return controls_from_keys(self._keys, connected=self._connected)

    def on_phase(self, phase: FlightPhase) -> None:
        self.phase = phase

    def close(self) -> None:
        self.set_connected(False)


def decode_terminal(data: bytes) -> list[str]:
    """Canonical keys in a chunk of terminal input (arrow escapes, letters, space; an
    uppercase letter also holds shift)."""
    keys: list[str] = []
    i = 0
    while i < len(data):
        escape = data[i : i + 3]
        if escape in _ESCAPES:
            keys.append(_ESCAPES[escape])
            i += 3
            continue
        char = chr(data[i])
        i += 1
        if char == " ":
            keys.append("space")
        elif char.isalpha() and char.isascii():
            keys.append(char.lower())
            if char.isupper():
                keys.append("shift")
        elif char.isdigit():
            keys.append(char)
    return keys


class TerminalKeyboard:
    """The terminal as a keyboard pilot (cbreak mode: Ctrl-C still interrupts)."""

    name = "keyboard"

    def __init__(
        self,
        *,
        fd: int | None = None,
        clock_ns: Callable[[], int] = time.monotonic_ns,
        first_hold_s: float = FIRST_HOLD_S,
        repeat_hold_s: float = REPEAT_HOLD_S,
    ) -> None:
        self._fd = sys.stdin.fileno() if fd is None else fd
        if not os.isatty(self._fd):
            raise PilotError(
                "--pilot keyboard needs a terminal: standard input is not a tty (run it in a "
                "terminal, or fly with --pilot gamepad)"
            )
        self._clock_ns = clock_ns
        self._first_ns = int(first_hold_s * 1e9)
        self._repeat_ns = int(repeat_hold_s * 1e9)
        self._lock = threading.Lock()
        self._until_ns: dict[str, int] = {}
        self._stop = threading.Event()
        self._saved = termios.tcgetattr(self._fd)
        tty.setcbreak(self._fd)
        self._thread = threading.Thread(target=self._read, name="pilot-keyboard", daemon=True)
        self._thread.start()
        self.phase = FlightPhase.DISARMED

    def press(self, keys: Iterable[str], now_ns: int) -> None:
        """Keys seen at ``now_ns`` (a repeat extends the hold by ``repeat_hold_s``)."""
        with self._lock:
            for key in keys:
                held = self._until_ns.get(key, 0) > now_ns
                self._until_ns[key] = now_ns + (self._repeat_ns if held else self._first_ns)

    def held(self, now_ns: int) -> frozenset[str]:
        with self._lock:
            return frozenset(k for k, until in self._until_ns.items() if until > now_ns)

    def controls(self, now_ns: int) -> Controls:
        return controls_from_keys(self.held(now_ns))

    def on_phase(self, phase: FlightPhase) -> None:
        self.phase = phase

    def _read(self) -> None:
        while not self._stop.is_set():
            ready, _, _ = select.select([self._fd], [], [], 0.05)
            if not ready:
                continue
            try:
                data = os.read(self._fd, 64)
            except OSError:
                return
            if not data:
                return
            self.press(decode_terminal(data), self._clock_ns())

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=1.0)
        with contextlib.suppress(termios.error):
            termios.tcsetattr(self._fd, termios.TCSADRAIN, self._saved)
