"""Adapter. Gamepads through SDL2 (joystick subsystem only, headless): discovery, raw readings and
:class:`GamepadPilot`, polled on its own thread; an unplugged pad reads ``connected=False``."""

from __future__ import annotations

import ctypes
import threading
import time
import warnings
from dataclasses import dataclass
from types import ModuleType
from typing import Any

from collector.pilot.controls import Controls
from collector.pilot.errors import PilotError
from collector.pilot.mapping import (
    CONTROLLER_AXES,
    CONTROLLER_BUTTONS,
    InputApi,
    PilotMapping,
    RawPad,
    controls_from_pad,
    normalise_raw,
)
from collector.pilot.safety import FlightPhase

POLL_HZ = 200  # twice the setpoint rate: a stick move reaches the next setpoint
FIND_TIMEOUT_S = 1.0  # at start: how long to wait for SDL to enumerate the pad
_sdl_lock = threading.Lock()
_sdl_module: ModuleType | None = None


def sdl() -> ModuleType:
    """The ``sdl2`` module with the joystick and game controller subsystems initialised."""
    global _sdl_module
    with _sdl_lock:
        if _sdl_module is None:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")  # "Using SDL2 binaries from pysdl2-dll ..."
                try:
                    import sdl2
                except ImportError as err:  # no binaries for this platform
                    raise PilotError(
                        f"SDL2 is not usable here ({err}); install pysdl2-dll"
                    ) from err
            sdl2.SDL_SetHint(sdl2.SDL_HINT_JOYSTICK_ALLOW_BACKGROUND_EVENTS, b"1")
            if sdl2.SDL_Init(sdl2.SDL_INIT_JOYSTICK | sdl2.SDL_INIT_GAMECONTROLLER) != 0:
                raise PilotError(f"SDL2 cannot open joysticks: {sdl2.SDL_GetError().decode()}")
            _sdl_module = sdl2
        return _sdl_module


@dataclass(frozen=True, slots=True)
class PadInfo:
    index: int  # SDL device index (changes with hot-plugging)
    name: str
    is_controller: bool  # SDL knows its layout (GameController names work)


def list_pads() -> list[PadInfo]:
    s = sdl()
    s.SDL_JoystickUpdate()
    return [
        PadInfo(
            i,
            (s.SDL_JoystickNameForIndex(i) or b"").decode("utf-8", "replace"),
            bool(s.SDL_IsGameController(i)),
        )
        for i in range(s.SDL_NumJoysticks())
    ]


class Pad:
    """One open device, read by input name through the chosen api."""

    def __init__(self, info: PadInfo, api: InputApi) -> None:
        s = self._s = sdl()
        self.info = info
        self.api = api
        self._controller: Any = None
        if api is InputApi.CONTROLLER:
            self._controller = s.SDL_GameControllerOpen(info.index)
            if not self._controller:
                raise PilotError(f"cannot open gamepad {info.name!r}: {s.SDL_GetError().decode()}")
            self._joystick = s.SDL_GameControllerGetJoystick(self._controller)
        else:
            self._joystick = s.SDL_JoystickOpen(info.index)
            if not self._joystick:
                raise PilotError(f"cannot open joystick {info.name!r}: {s.SDL_GetError().decode()}")
        self.instance_id = int(s.SDL_JoystickInstanceID(self._joystick))
        self.n_axes = int(s.SDL_JoystickNumAxes(self._joystick))
        self.n_buttons = int(s.SDL_JoystickNumButtons(self._joystick))

    @property
    def attached(self) -> bool:
        return bool(self._s.SDL_JoystickGetAttached(self._joystick))

    def read(self) -> RawPad:
        s = self._s
        if self._controller is not None:
            c = self._controller
            axes = {
                name: normalise_raw(
                    s.SDL_GameControllerGetAxis(
                        c, s.SDL_GameControllerGetAxisFromString(name.encode())
                    )
                )
                for name in CONTROLLER_AXES
            }
            buttons = frozenset(
                name
                for name in CONTROLLER_BUTTONS
                if s.SDL_GameControllerGetButton(
                    c, s.SDL_GameControllerGetButtonFromString(name.encode())
                )
            )
            return RawPad(axes, buttons)
        j = self._joystick
        return RawPad(
            {f"a{i}": normalise_raw(s.SDL_JoystickGetAxis(j, i)) for i in range(self.n_axes)},
            frozenset(f"b{i}" for i in range(self.n_buttons) if s.SDL_JoystickGetButton(j, i)),
        )

    def close(self) -> None:
        if self._controller is not None:
            self._s.SDL_GameControllerClose(self._controller)
        else:
            self._s.SDL_JoystickClose(self._joystick)


def choose_pad(pads: list[PadInfo], mapping: PilotMapping) -> PadInfo | None:
    """The first pad whose name contains ``mapping.device`` and that the api can read."""
    wanted = mapping.device.lower()
    for pad in pads:
        if wanted in pad.name.lower() and (mapping.api is InputApi.JOYSTICK or pad.is_controller):
            return pad
    return None


def pump_events() -> list[tuple[str, int]]:
    """SDL's pending device events as ("added", device index) / ("removed", instance id)."""
    s = sdl()
    event = s.SDL_Event()
    found: list[tuple[str, int]] = []
    while s.SDL_PollEvent(ctypes.byref(event)):
        if event.type == s.SDL_JOYDEVICEADDED:
            found.append(("added", int(event.jdevice.which)))
        elif event.type == s.SDL_JOYDEVICEREMOVED:
            found.append(("removed", int(event.jdevice.which)))
    return found


class GamepadPilot:
    """The gamepad as a pilot source. ``start()`` raises PilotError when no pad is found."""

    name = "gamepad"

    def __init__(self, mapping: PilotMapping, *, poll_hz: float = POLL_HZ) -> None:
        self.mapping = mapping
        self._period_s = 1.0 / poll_hz
        self._lock = threading.Lock()
        self._controls = Controls(connected=False)
        self._stop = threading.Event()
        self._ready = threading.Event()
        self._error: PilotError | None = None
        self._thread = threading.Thread(target=self._run, name="pilot-gamepad", daemon=True)
        self.pad_name = ""
        self.phase = FlightPhase.DISARMED

    def start(self, timeout_s: float = FIND_TIMEOUT_S) -> None:
        self._timeout_s = timeout_s
        self._thread.start()
        self._ready.wait()
        if self._error is not None:
            self._thread.join()
            raise self._error

    def controls(self, now_ns: int) -> Controls:
        with self._lock:
            return self._controls

    def on_phase(self, phase: FlightPhase) -> None:
        self.phase = phase

    def close(self) -> None:
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(timeout=2.0)

    # ------------------------------------------------------------------------------ thread
    def _open_first(self) -> Pad | None:
        info = choose_pad(list_pads(), self.mapping)
        if info is None:
            return None
        pad = Pad(info, self.mapping.api)
        self.pad_name = info.name
        return pad

    def _run(self) -> None:
        pad: Pad | None
        try:
            pad = self._find_at_start()
        except PilotError as err:
            self._error = err
            self._ready.set()
            return
        self._ready.set()
        try:
            while not self._stop.wait(self._period_s):
                events = pump_events()
                if pad is not None and (not pad.attached or ("removed", pad.instance_id) in events):
                    pad.close()
                    pad = None
                    self._publish(Controls(connected=False))
                if pad is None and any(kind == "added" for kind, _ in events):
                    pad = self._open_first()
                if pad is not None:
                    self._publish(controls_from_pad(pad.read(), self.mapping))
        finally:
            if pad is not None:
                pad.close()

    def _find_at_start(self) -> Pad:
        deadline = time.monotonic() + self._timeout_s
        while True:
            pump_events()
            pad = self._open_first()
            if pad is not None:
                self._publish(controls_from_pad(pad.read(), self.mapping))
                return pad
            if time.monotonic() >= deadline:
                break
            time.sleep(0.05)
        pads = list_pads()
        if not pads:
            raise PilotError(
                "no gamepad found (SDL sees none); plug one in, or fly with --pilot keyboard"
            )
        names = ", ".join(repr(p.name) for p in pads)
        why = (
            f"none matches gamepad.device = {self.mapping.device!r}"
            if self.mapping.device
            else "none is a game controller SDL knows"
        )
        raise PilotError(
            f"gamepads found: {names}, but {why}; map yours with `dronet-collect map-controls`"
        )

    def _publish(self, controls: Controls) -> None:
        with self._lock:
            self._controls = controls
