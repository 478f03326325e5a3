"""The sending side on the wire: real cflib through the recorder's radio client to the emulator,
a relay capturing every datagram (both ways: the pilot arms only on the drone's reply); what is
checked is what crossed the link."""

from __future__ import annotations

import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

from collector.pilot.keys import KEY_STICK
from collector.pilot.loop import CflibLink, SentSetpoint, SetpointLoop
from collector.pilot.mapping import FlightLimits
from collector.pilot.safety import FlightPhase, FlightSafety
from collector.pilot.sources import KeySource
from collector.radio import RadioClient
from schemas.wire import LOG_BLOCKS
from tests.collector.conftest import Emulator, start_emulator
from tests.collector.pilot.udp_capture import UdpCapture

pytestmark = pytest.mark.slow


@pytest.fixture
def emulator(tmp_path: Path) -> Iterator[Emulator]:
    emu = start_emulator(
        tmp_path, "--pilot", "remote", "--scenario", "corridor-straight", "--duration", "120"
    )
    yield emu
    emu.stop()


def test_setpoints_cross_the_link_as_cflib_packs_them(emulator: Emulator) -> None:
    port = int(emulator.radio_uri.rsplit(":", 1)[1])
    capture = UdpCapture(("127.0.0.1", port))
    events: list[tuple[str, str]] = []
    radio = RadioClient(
        capture.uri,
        LOG_BLOCKS[:1],
        on_sample=lambda _s: None,
        on_event=lambda level, text: events.append((level, text)),
        connect_timeout_s=20,
    )
    radio.connect()
    keys = KeySource()
    sent: list[SentSetpoint] = []
    loop = SetpointLoop(
        keys,
        FlightSafety(FlightLimits(), source="keyboard"),
        CflibLink(radio.commander_link),
        on_sent=sent.append,
        on_event=lambda level, text: events.append((level, text)),
    )
    loop.start()
    try:
        for key in ("m", "t"):
            keys.set_keys({key})
            time.sleep(0.05)
            keys.set_keys(())
            time.sleep(0.05)
        deadline = time.monotonic() + 10
        while keys.phase is not FlightPhase.FLYING and time.monotonic() < deadline:
            time.sleep(0.01)
        keys.set_keys({"a", "w"})
        time.sleep(1.0)
    finally:
        loop.stop("test end")
        radio.close()
        capture.close()
    wire = capture.commands()
    # cflib's close_link sends one zero RPYT setpoint of its own, last
    assert wire[-1].kind == "rpyt" and list(wire[-1].values) == [0.0, 0.0, 0.0, 0.0]
    wire = wire[:-1]
    kinds = [c.kind for c in wire]
    assert kinds[0] == "arm" and kinds[1] == "rpyt"  # the zero setpoint unlocks the thrust
    assert kinds[-2:] == ["notify_stop", "disarm"] and kinds[-3] == "stop"
    stops = [c.t_ns for c in wire if c.kind == "stop"]  # 0.3 s of them, at the loop's rate
    assert (stops[-1] - stops[0]) / 1e9 == pytest.approx(0.3, abs=0.03)
    assert len(stops) == pytest.approx(30, abs=3)
    flying = [c for c in wire if c.kind == "hover" and c.values[2] != 0.0]
    assert flying, "no yawing hover setpoint crossed the link"
    vx, vy, yaw, z = flying[-1].values
    assert (yaw, vx, vy) == pytest.approx((KEY_STICK * 90.0, KEY_STICK * 0.5, 0.0))
    assert z == pytest.approx(1.0)
    # the recorded /pilot/setpoint values are the wire's, one for one
    hover_sent = [s.command for s in sent if s.command.__class__.__name__ == "Setpoint"]
    assert len([c for c in wire if c.kind in ("hover", "rpyt", "stop", "notify_stop")]) == len(
        hover_sent
    )
    times = np.array([c.t_ns for c in wire if c.kind == "hover"])
    assert np.median(np.diff(times)) / 1e6 == pytest.approx(10.0, rel=0.2)
