"""A real SDL2 virtual game controller (``SDL_JoystickAttachVirtual``) for the gamepad tests.

SDL gives a virtual controller of 6 axes and 15 buttons the standard layout, in order:
leftx lefty rightx righty lefttrigger righttrigger; a b x y back guide start leftstick
rightstick leftshoulder rightshoulder dpup dpdown dpleft dpright.
"""

from __future__ import annotations

from collector.pilot.gamepad import sdl
from collector.pilot.mapping import CONTROLLER_AXES, CONTROLLER_BUTTONS

N_BUTTONS = 15


class VirtualPad:
    def __init__(self) -> None:
        s = self._s = sdl()
        self.index = s.SDL_JoystickAttachVirtual(
            s.SDL_JOYSTICK_TYPE_GAMECONTROLLER, len(CONTROLLER_AXES), N_BUTTONS, 0
        )
        if self.index < 0:
            raise RuntimeError(f"SDL_JoystickAttachVirtual: {s.SDL_GetError().decode()}")
        self._joystick = s.SDL_JoystickOpen(self.index)
        self.instance_id = s.SDL_JoystickInstanceID(self._joystick)
        self.attached = True

    def set_axis(self, name: str, value: float) -> None:
        """``value`` in [-1, 1] (SDL: +x right, +y down)."""
        raw = max(-32768, min(32767, round(value * 32767)))
        self._s.SDL_JoystickSetVirtualAxis(self._joystick, CONTROLLER_AXES.index(name), raw)

    def set_button(self, name: str, down: bool) -> None:
        index = CONTROLLER_BUTTONS.index(name)
        self._s.SDL_JoystickSetVirtualButton(self._joystick, index, 1 if down else 0)

    def detach(self) -> None:
        if self.attached:
            self.attached = False
            self._s.SDL_JoystickClose(self._joystick)
            self._s.SDL_JoystickDetachVirtual(self.index_now())

    def index_now(self) -> int:
        """The device index of this pad now (indices shift as other pads come and go)."""
        s = self._s
        for i in range(s.SDL_NumJoysticks()):
            if s.SDL_JoystickGetDeviceInstanceID(i) == self.instance_id:
                return i
        raise RuntimeError("the virtual pad is gone")
