"""Adapter. The station's pilot: :mod:`collector.pilot`'s setpoint loop on the session's live
link, the page's arm / take-off / land / kill as one-period presses over the chosen source, and
the landing of a page-flown drone once no tab is left. Times: host monotonic ns."""

from __future__ import annotations

import threading
import time
from collections import deque
from collections.abc import Callable, Iterable

from collector.camera.frame import DecodedFrame, FrameStatus
from collector.live import LinkEvent, LiveLink
from collector.pilot.controls import Button, Controls
from collector.pilot.run import PilotKind, PilotRun, PilotSettings
from collector.pilot.safety import AIRBORNE, FlightPhase
from collector.pilot.sources import PilotSource
from collector.radio import RadioSample

NO_PAGE_GRACE_S = 2.0  # a page-flown drone waits this long for a tab (a reload) before landing
KILL_KEYS = frozenset({"k", "space"})
LAND_WAIT_MARGIN_S = 3.0  # on a station stop: how much longer than a landing to wait for one
# the source reads the page (keyboard) or only the page can kill it (autopilot): no tab, land
PAGE_FLIES = frozenset({PilotKind.KEYS, PilotKind.AUTOPILOT})

EventSink = Callable[[str, str], None]


class ConsoleControls:
    """A :class:`PilotSource` over another one: adds the page's presses and held kill, drops
    the source's own arm / take-off when the page owns them, and reads ``connected=False``
    once no tab has been open for ``grace_s`` (the safety layer then hovers, then lands)."""

    def __init__(
        self,
        base: PilotSource,
        *,
        on_event: EventSink,
        page_flies: bool,
        page_arms: bool,
        grace_s: float = NO_PAGE_GRACE_S,
    ) -> None:
        self.name = base.name
        self._base = base
        self._on_event = on_event
        self._page_flies = page_flies
        self._drop = frozenset({Button.ARM, Button.TAKEOFF}) if page_arms else frozenset()
        self._grace_ns = int(grace_s * 1e9)
        self._lock = threading.Lock()
        self._queue: deque[Button] = deque()
        self._kill_pending = False
        self._kill_held = False
        self._pressed_last = False
        self._gone_ns: int | None = None  # every tab closed at (host monotonic ns)
        self._lost = False  # reported connected=False for want of a page
        self.phase = FlightPhase.DISARMED
        self.last = Controls()

    # ------------------------------------------------------------------ the page (any thread)
    def press(self, button: Button) -> None:
        with self._lock:
            if button is Button.KILL:
                self._kill_pending = True
                self._queue.clear()
            else:
                self._queue.append(button)

    def hold_kill(self, held: bool) -> None:
        with self._lock:
            self._kill_held = held
            if held:
                self._queue.clear()

    def page_left(self, now_ns: int) -> None:
        """Every tab is closed now."""
        with self._lock:
            phase = self.phase
            if self._gone_ns is None:
                self._gone_ns = now_ns
        if not self._page_flies:
            self._on_event("info", "console: every browser tab closed (not a kill)")
        elif phase in AIRBORNE:
            self._on_event(
                "warning",
                f"console: every browser tab closed while {phase.value} (not a kill): the "
                f"{self.name} lands unless a tab is back within {self._grace_ns / 1e9:g} s",
            )
        else:
            self._on_event("info", "console: every browser tab closed (not a kill)")

    def page_back(self) -> None:
        with self._lock:
            was_lost, self._lost = self._lost, False
            gone = self._gone_ns is not None
            self._gone_ns = None
        if was_lost:
            self._on_event("info", "console: a browser tab is back")
        elif gone and self._page_flies and self.phase in AIRBORNE:
            self._on_event("info", "console: a browser tab is back: flying on")

    # ------------------------------------------------------------------ the loop's thread
    def controls(self, now_ns: int) -> Controls:
        base = self._base.controls(now_ns)
        with self._lock:
            buttons = set(base.buttons - self._drop)
            if self._kill_pending or self._kill_held:
                self._kill_pending = False
                buttons.add(Button.KILL)
            if self._pressed_last:
                self._pressed_last = False  # one period released between two presses
            elif self._queue:
                buttons.add(self._queue.popleft())
                self._pressed_last = True
            connected = base.connected and not self._check_page(now_ns)
        out = Controls(base.yaw, base.pitch, base.roll, base.thrust, frozenset(buttons), connected)
        self.last = out
        return out

    def _check_page(self, now_ns: int) -> bool:
        """True while the page counts as lost (called with the lock held)."""
        if not self._page_flies or self._gone_ns is None:
            return False
        if not self._lost and now_ns - self._gone_ns >= self._grace_ns:
            self._lost = True
            self._on_event(
                "warning",
                f"console: no browser tab for {self._grace_ns / 1e9:g} s ({self.phase.value}): "
                f"the {self.name} counts as lost",
            )
        return self._lost

    def on_phase(self, phase: FlightPhase) -> None:
        self.phase = phase
        self._base.on_phase(phase)

    def close(self) -> None:
        self._base.close()


class StationPilot:
    """The pilot of a station: one :class:`PilotRun` for the whole session (the loop starts
    with the link and stops with the station), fed by the page and the link's data."""

    def __init__(self, settings: PilotSettings, link: LiveLink) -> None:
        self.settings = settings
        self.kind = settings.kind
        self.link = link
        self.run = PilotRun(settings, on_sent=link.publish, on_event=link.post)
        self.controls: ConsoleControls | None = None
        self._metadata: dict[str, str] = {}
        self._stopped = False

    # ------------------------------------------------------------------ lifetime
    def prepare(self) -> None:
        """Open the source (no gamepad: fails now, before the link)."""
        self.run.prepare()
        self._metadata = self.run.metadata()

    def start(self) -> None:
        """Send setpoints on the link's radio (connected), until :meth:`close`."""
        self.link.subscribe(self)
        self.run.start(self.link.radio.commander_link, wrap=self._wrap)

    def _wrap(self, source: PilotSource) -> PilotSource:
        self.controls = ConsoleControls(
            source,
            on_event=self.link.post,
            page_flies=self.kind in PAGE_FLIES,
            page_arms=self.kind is PilotKind.AUTOPILOT,
        )
        return self.controls

    def metadata(self) -> dict[str, str]:
        """The ``pilot`` metadata record of every acquisition."""
        return dict(self._metadata)

    def land_then_close(self, reason: str) -> None:
        """Land an airborne drone (waits for it), then stop the loop (stop setpoints)."""
        c = self.controls
        if c is not None and c.phase in AIRBORNE and not self._stopped:
            self.link.post("warning", f"pilot: {reason} while {c.phase.value}: landing first")
            c.press(Button.LAND)
            limits = self.settings.mapping.flight
            wait_s = limits.hover_before_land_s + limits.max_height_m / limits.land_speed_mps
            deadline = time.monotonic() + (wait_s + LAND_WAIT_MARGIN_S) / self.settings.time_scale
            while c.phase in AIRBORNE and time.monotonic() < deadline and not self._stopped:
                time.sleep(0.05)
        self.close(reason)

    def request_kill(self, reason: str) -> None:
        """Motors off now, without waiting (a signal handler)."""
        self._stopped = True
        self.run.request_stop(reason)

    def close(self, reason: str = "station exit") -> None:
        self._stopped = True
        self.run.stop(reason)
        self.link.unsubscribe(self)

    # ------------------------------------------------------------------ the page's controls
    def arm(self) -> None:
        self._press(Button.ARM)

    def take_off(self) -> None:
        self._press(Button.TAKEOFF)

    def land(self) -> None:
        self._press(Button.LAND)

    def kill(self) -> None:
        self._press(Button.KILL)

    def _press(self, button: Button) -> None:
        if self.controls is not None:
            self.controls.press(button)

    def set_keys(self, held: Iterable[str]) -> None:
        """The page's held keys: kill keys kill (any pilot); the rest fly ``--pilot keyboard``."""
        keys = frozenset(held)
        if self.controls is not None:
            self.controls.hold_kill(bool(keys & KILL_KEYS))
        if self.run.keys is not None:
            self.run.keys.set_keys(keys - KILL_KEYS)

    def page_left(self) -> None:
        if self.run.keys is not None:
            self.run.keys.set_keys(())
        if self.controls is not None:
            self.controls.hold_kill(False)
            self.controls.page_left(time.monotonic_ns())

    def page_back(self) -> None:
        if self.controls is not None:
            self.controls.page_back()

    # ------------------------------------------------------------------ link subscriber
    def handle(self, event: LinkEvent) -> None:
        """What the drone senses, for a pilot that flies from it (the autopilot)."""
        if isinstance(event, RadioSample):
            self.run.observe_sample(event.values, time.monotonic_ns())
        elif isinstance(event, DecodedFrame) and event.status is FrameStatus.OK:
            self.run.observe_frame(event.jpeg, time.monotonic_ns())

    def idle(self) -> None:
        pass

    # ------------------------------------------------------------------ status
    @property
    def phase(self) -> FlightPhase:
        return self.controls.phase if self.controls is not None else FlightPhase.DISARMED

    def status_line(self) -> str:
        return f"pilot: {self.kind_label} **{self.phase.value}**"

    @property
    def kind_label(self) -> str:
        return "keyboard (this page)" if self.kind is PilotKind.KEYS else self.kind.value

    def fly_text(self) -> str:
        """The fly panel's live state: source, connection, phase, sticks."""
        c = self.controls.last if self.controls is not None else Controls()
        device = self._metadata.get("device", "")
        name = f"{self.kind_label} {device!r}" if device else self.kind_label
        state = "connected" if c.connected else "**lost**"
        return (
            f"**{name}** {state} · phase **{self.phase.value}**  \n"
            f"sticks: yaw {c.yaw:+.2f} · pitch {c.pitch:+.2f} · roll {c.roll:+.2f} · "
            f"thrust {c.thrust:+.2f}"
        )


def station_kind(name: str) -> str:
    """``collect --pilot keyboard`` is the page's keyboard (``record``'s is the terminal)."""
    return PilotKind.KEYS.value if name == PilotKind.KEYBOARD.value else name


__all__ = ["ConsoleControls", "StationPilot", "station_kind"]
