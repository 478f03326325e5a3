"""Adapter. The pilot of one recording (``record --pilot``): the source opened before any link, the
safety machine and setpoint loop started once the radio is up; :meth:`request_stop` never blocks."""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass, field, replace
from enum import StrEnum
from typing import Any

from collector.pilot.autopilot_source import AutopilotSource
from collector.pilot.errors import PilotError
from collector.pilot.gamepad import GamepadPilot
from collector.pilot.keys import HELP
from collector.pilot.loop import RATE_HZ, CflibLink, SentSetpoint, SetpointLoop
from collector.pilot.mapping import DEFAULT_MAPPING, PilotMapping, mapping_to_toml, parse_mapping
from collector.pilot.safety import FlightSafety
from collector.pilot.sources import KeySource, PilotSource, TerminalKeyboard


class PilotKind(StrEnum):
    NONE = "none"  # someone else flies (today's behaviour)
    GAMEPAD = "gamepad"
    KEYBOARD = "keyboard"  # the terminal
    AUTOPILOT = "autopilot"  # a test mode on a real drone
    KEYS = "keys"  # keys set from outside (a web page): PilotRun.keys


@dataclass(frozen=True, slots=True)
class PilotSettings:
    kind: PilotKind
    mapping: PilotMapping = field(default=DEFAULT_MAPPING)
    time_scale: float = 1.0  # the emulator's --time-scale (setpoints at 100 Hz of its time)
    rate_hz: float = RATE_HZ


Provider = Callable[[], tuple[int, Any] | None]
AUTOPILOT_ON_A_DRONE = (
    "TEST MODE: the autopilot flies a real drone from its front ToF and camera alone; it can "
    "hit things. Keep Ctrl-C at hand (it kills the motors)."
)


def pilot_settings(
    kind: str,
    *,
    mapping_toml: str | None,
    mapping_source: str,
    metadata: Mapping[str, Mapping[str, str]],
) -> PilotSettings | None:
    """``record --pilot KIND [--pilot-config F]``: the settings, or None for ``none``.

    The emulator's time scale comes from ``--meta emulator.time_scale=K``; the autopilot flies
    at the acquisition's ``height_m`` when one is given (a characteristic of the recording).
    """
    try:
        pilot = PilotKind(kind)
    except ValueError:
        choices = ", ".join(k.value for k in PilotKind if k is not PilotKind.KEYS)
        raise PilotError(f"unknown --pilot {kind!r}; choose one of {choices}") from None
    if pilot is PilotKind.NONE:
        return None
    mapping = DEFAULT_MAPPING
    if mapping_toml is not None:
        mapping = parse_mapping(mapping_toml, source=mapping_source)
    scale_text = metadata.get("emulator", {}).get("time_scale", "1")
    try:
        time_scale = float(scale_text)
    except ValueError:
        time_scale = 0.0
    if not time_scale > 0:
        raise PilotError(f"bad emulator.time_scale {scale_text!r} in --meta; use a number > 0")
    height = metadata.get("acquisition", {}).get("height_m")
    if pilot is PilotKind.AUTOPILOT and height:
        limits = mapping.flight
        try:
            wanted = min(limits.max_height_m, max(limits.min_height_m, float(height)))
        except ValueError:
            raise PilotError(f"bad height_m {height!r} in --meta; use metres, e.g. 1.0") from None
        mapping = replace(mapping, flight=replace(limits, takeoff_height_m=wanted))
    return PilotSettings(pilot, mapping, time_scale)


class PilotRun:
    def __init__(
        self,
        settings: PilotSettings,
        *,
        on_sent: Callable[[SentSetpoint], None],
        on_event: Callable[[str, str], None],
    ) -> None:
        if settings.kind is PilotKind.NONE:
            raise PilotError("no pilot to run: --pilot none")
        self.settings = settings
        self._on_sent = on_sent
        self._on_event = on_event
        self.source: PilotSource | None = None
        self.autopilot: AutopilotSource | None = None
        self.keys: KeySource | None = None
        self._loop: SetpointLoop | None = None

    def prepare(self) -> None:
        s = self.settings
        if s.kind is PilotKind.GAMEPAD:
            pad = GamepadPilot(s.mapping)
            pad.start()
            self.source = pad
            self._on_event("info", f"pilot: gamepad {pad.pad_name!r} ({s.mapping.api.value})")
        elif s.kind is PilotKind.KEYBOARD:
            self.source = TerminalKeyboard()
            self._on_event("info", f"pilot: terminal keyboard; {HELP}")
        elif s.kind is PilotKind.KEYS:
            self.keys = KeySource()
            self.source = self.keys
        else:
            self.autopilot = AutopilotSource(time_scale=s.time_scale)
            self.source = self.autopilot
            self._on_event("info", "pilot: autopilot (steers from the front ToF and the camera)")

    def metadata(self) -> dict[str, str]:
        """The ``pilot`` metadata record."""
        s = self.settings
        out = {
            "source": s.kind.value,
            "rate_hz": f"{s.rate_hz:g}",
            "time_scale": f"{s.time_scale:g}",
            "mode": s.mapping.flight.mode.value,
            "max_yaw_rate_dps": f"{s.mapping.flight.max_yaw_rate_dps:g}",
        }
        if s.kind is PilotKind.GAMEPAD:
            out["mapping_toml"] = mapping_to_toml(s.mapping)
            out["device"] = getattr(self.source, "pad_name", "")
        return out

    def start(
        self,
        commander_link: Provider,
        *,
        wrap: Callable[[PilotSource], PilotSource] | None = None,
    ) -> None:
        """Send setpoints from now on; ``wrap`` layers another source over the chosen one (a
        web page's buttons)."""
        if self.source is None:
            self.prepare()
        assert self.source is not None
        if wrap is not None:
            self.source = wrap(self.source)
        self._loop = SetpointLoop(
            self.source,
            FlightSafety(self.settings.mapping.flight, source=self.source.name),
            CflibLink(commander_link),
            on_sent=self._on_sent,
            on_event=self._on_event,
            rate_hz=self.settings.rate_hz,
            time_scale=self.settings.time_scale,
        )
        self._loop.start()

    def observe_sample(self, values: Any, host_mono_ns: int) -> None:
        if self.autopilot is not None:
            self.autopilot.observe_sample(values, host_mono_ns)

    def observe_frame(self, jpeg: bytes, host_mono_ns: int) -> None:
        if self.autopilot is not None:
            self.autopilot.observe_frame(jpeg, host_mono_ns)

    def request_stop(self, reason: str) -> None:
        """Start the kill now without waiting (safe in a signal handler)."""
        if self._loop is not None:
            self._loop.request_stop(reason)

    def stop(self, reason: str) -> None:
        """Kill, wait for the stop sequence to go out, close the source. Idempotent."""
        if self._loop is not None:
            self._loop.stop(reason)
        if self.source is not None:
            self.source.close()

    @property
    def crashed(self) -> bool:
        return self._loop is not None and self._loop.crashed
