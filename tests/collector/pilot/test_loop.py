"""The setpoint loop: steady rate on absolute deadlines, kill on stop, kill on a crash."""

from __future__ import annotations

import threading
import time

import numpy as np
import pytest

from collector.pilot.controls import (
    NOTIFY_STOP,
    STOP,
    ArmRequest,
    Command,
    Controls,
    Setpoint,
    SetpointKind,
)
from collector.pilot.loop import SentSetpoint, SetpointLoop, describe
from collector.pilot.mapping import FlightLimits
from collector.pilot.safety import FlightPhase, FlightSafety
from collector.pilot.sources import KeySource


class RecordingLink:
    def __init__(self) -> None:
        self.sent: list[tuple[int, Command]] = []
        self.up: int | None = 1
        self.lock = threading.Lock()

    def generation(self) -> int | None:
        return self.up

    def send(self, command: Command) -> None:
        with self.lock:
            self.sent.append((time.monotonic_ns(), command))

    def drone_armed(self) -> bool | None:
        return True  # a drone that arms when asked


def run_loop(
    source: KeySource, *, time_scale: float = 1.0
) -> tuple[SetpointLoop, RecordingLink, list[SentSetpoint], list[tuple[str, str]]]:
    link = RecordingLink()
    sent: list[SentSetpoint] = []
    events: list[tuple[str, str]] = []
    loop = SetpointLoop(
        source,
        FlightSafety(FlightLimits(), source=source.name),
        link,
        on_sent=sent.append,
        on_event=lambda level, text: events.append((level, text)),
        time_scale=time_scale,
    )
    loop.start()
    return loop, link, sent, events


def press(source: KeySource, key: str, hold_s: float = 0.05) -> None:
    source.set_keys({key})
    time.sleep(hold_s)
    source.set_keys(())
    time.sleep(hold_s)


def wait_phase(source: KeySource, phase: FlightPhase, timeout_s: float = 10.0) -> None:
    deadline = time.monotonic() + timeout_s
    while source.phase is not phase:
        assert time.monotonic() < deadline, f"still {source.phase}, not {phase}"
        time.sleep(0.01)


@pytest.mark.parametrize("time_scale", [1.0, 4.0])
def test_keys_fly_at_a_steady_rate_and_stop_kills(time_scale: float) -> None:
    keys = KeySource()
    loop, link, sent, events = run_loop(keys, time_scale=time_scale)
    try:
        press(keys, "m")
        press(keys, "t")
        wait_phase(keys, FlightPhase.FLYING, timeout_s=10 / time_scale + 5)
        keys.set_keys({"a"})  # yaw left at KEY_STICK
        time.sleep(1.0)
    finally:
        loop.stop("recorder exit")
    assert not loop.running
    hover = [
        (t, c) for t, c in link.sent if isinstance(c, Setpoint) and c.kind is SetpointKind.HOVER
    ]
    times = np.array([t for t, _ in hover])
    intervals_ms = np.diff(times) / 1e6
    period_ms = 10.0 / time_scale
    # on the grid: the count over the span is what the rate says, less the periods skipped
    # (late ones are never made up in bursts), which are counted
    span_periods = (times[-1] - times[0]) / 1e6 / period_ms
    assert len(hover) - 1 <= span_periods + 1
    # (each restart of the grid after a skip moves it by less than a period)
    slack = 2 + loop.restarts
    assert len(hover) - 1 + loop.skipped_periods == pytest.approx(span_periods, abs=slack)
    assert np.median(intervals_ms) == pytest.approx(period_ms, rel=0.15)
    yaws = {c.yaw_rate_dps for _, c in hover if isinstance(c, Setpoint)}
    assert 0.6 * 90.0 in yaws
    # the end: stop setpoints for kill_stop_s (device time), then notify-stop and disarm
    tail = [c for _, c in link.sent][-3:]
    assert tail[-2:] == [NOTIFY_STOP, ArmRequest(False)] and tail[0] == STOP
    assert any(level == "error" and "kill: recorder exit while flying" in t for level, t in events)
    # what the recorder writes is what was sent, in order, numbered
    assert [s.command for s in sent] == [c for _, c in link.sent]
    assert [s.seq for s in sent] == list(range(len(sent)))
    assert describe(sent[-1].command) == {"kind": "disarm"}


class ExplodingSource(KeySource):
    def __init__(self) -> None:
        super().__init__()
        self.explode = threading.Event()

    def controls(self, now_ns: int) -> Controls:
        if self.explode.is_set():
            raise ZeroDivisionError("a bug in a pilot source")
        return super().controls(now_ns)


def test_a_crash_in_the_loop_stops_the_motors_and_says_so() -> None:
    source = ExplodingSource()
    loop, link, _sent, events = run_loop(source)
    try:
        press(source, "m")
        press(source, "t")
        time.sleep(0.3)
        source.explode.set()
        deadline = time.monotonic() + 5
        while loop.running and time.monotonic() < deadline:
            time.sleep(0.01)
    finally:
        loop.stop("test end")
    assert loop.crashed
    commands = [c for _, c in link.sent]
    assert commands[-2:] == [NOTIFY_STOP, ArmRequest(False)]
    assert commands[-3] == STOP
    crash = [t for level, t in events if level == "error" and "pilot loop crashed" in t]
    assert crash and "ZeroDivisionError: a bug in a pilot source" in crash[0]
