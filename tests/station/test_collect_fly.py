"""Flying from `dronet-collect collect` in headless Chromium against `emulate --pilot remote`:
the autopilot taken off from the page and recorded, the kill button, a closed tab (the drone
lands), a real SDL virtual gamepad (the STM32 logs its yaw) and a station stopped mid-flight.
The emulator's truth is the judge."""

from __future__ import annotations

import json
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import pytest
from foxglove_schemas_protobuf.Log_pb2 import Log
from mcap.reader import make_reader

from collector.pilot.mapping import DEFAULT_MAPPING, shape_axis
from collector.pilot.run import PilotKind, PilotSettings
from dronet_collect.flights import EmulatorProcess
from dronet_collect.station.app import Station as InProcessStation
from dronet_collect.station.app import StationConfig
from schemas import topics
from schemas.json_time import time_ns
from tests.station.conftest import Page, Station, start_emulator

pytestmark = [pytest.mark.slow, pytest.mark.timeout(900)]
KILL = "KILL (K) — motors off now"
ARM = "arm / disarm (M)"
TAKE_OFF = "take off (T)"
LAND = "land (L)"
ROOT = Path(__file__).resolve().parents[2]
ARTIFACTS = ROOT / "test-artifacts"  # collect.png: the README's picture (copied to docs/)
REMOTE = ("--pilot", "remote", "--scenario", "corridor-straight", "--duration", "900")


def _read(path: Path, topic: str) -> list[Any]:
    with path.open("rb") as stream:
        reader = make_reader(stream)
        assert reader.get_summary() is not None  # a complete file
        return [m for _s, _c, m in reader.iter_messages(topics=[topic])]


def _setpoints(path: Path) -> list[dict[str, Any]]:
    return [json.loads(m.data) for m in _read(path, topics.PILOT_SETPOINT)]


def _logs(path: Path) -> list[tuple[int, str]]:
    out = []
    for message in _read(path, topics.COLLECTOR_LOG):
        log = Log()
        log.ParseFromString(message.data)
        out.append((message.log_time, log.message))
    return out


def _metadata(path: Path) -> dict[str, dict[str, str]]:
    with path.open("rb") as stream:
        return {r.name: dict(r.metadata) for r in make_reader(stream).iter_metadata()}


def _truth(emulator: EmulatorProcess, name: str) -> pd.DataFrame:
    return pd.read_parquet(emulator.truth / f"{name}.parquet")


def _stop_emulator(emulator: EmulatorProcess) -> None:
    assert emulator.stop() == 0, emulator.log_tail()


def _take_off(page: Page) -> None:
    page.wait_text("phase disarmed")  # the pilot's panel is there
    page.click(ARM)
    page.wait_text("phase armed", 20_000)
    page.click(TAKE_OFF)
    page.wait_text("phase flying", 30_000)


def _record(page: Page, seconds: float, screenshot: Path | None = None) -> None:
    page.click("● Record")
    page.wait_text("REC acq-")
    time.sleep(seconds)
    if screenshot is not None:  # flying, recording: the README's picture
        screenshot.parent.mkdir(exist_ok=True)
        page.page.evaluate(
            "() => document.querySelectorAll('[role=alert]').forEach(e => e.remove())"
        )
        page.page.screenshot(path=str(screenshot))
    page.click("■ Stop")
    page.page.wait_for_function(
        "() => (document.querySelector('#summary-card') || {innerText: ''})"
        ".innerText.includes('duration')",
        timeout=60_000,
    )
    page.click("Keep")
    page.wait_text("— kept")


def test_the_autopilot_flies_from_the_page_and_the_kill_button_stops_the_motors(
    tmp_path: Path, browser_context: Any
) -> None:
    emulator = start_emulator(tmp_path, *REMOTE)
    session = tmp_path / "session"
    station = Station(emulator, session, "--pilot", "autopilot")
    try:
        page = Page(browser_context, station.url)
        assert page.page.get_by_role("button", name=KILL).is_visible()
        time.sleep(3.0)  # the autopilot never arms by itself on the station: the page does
        assert "phase disarmed" in page.text()
        _take_off(page)
        _record(page, 12.0, screenshot=ARTIFACTS / "collect.png")
        page.click(KILL)
        page.wait_text("phase killed", 10_000)
        time.sleep(2.0)
        page.page.close()
    finally:
        log = station.stop()
        _stop_emulator(emulator)
    assert "Traceback" not in log, log[-3000:]

    path = session / "acq-001.mcap"
    sent = _setpoints(path)
    flying = [s for s in sent if s["phase"] == "flying"]
    assert len(flying) >= 900, len(flying)  # 100 Hz while recorded
    assert {s["source"] for s in sent} == {"autopilot"}
    assert any(s["vx_mps"] > 0.1 for s in flying)  # it steers, not only hovers
    meta = _metadata(path)
    assert meta["pilot"]["source"] == "autopilot"
    trajectory = _truth(emulator, "trajectory")
    events = _truth(emulator, "events")
    assert not (events["kind"] == "crash").any(), events.to_string()
    airborne = trajectory[trajectory["state"] == "flying"]
    assert airborne["z_m"].max() > 0.45  # the acquisition's height_m (the form's 0.5 m)
    path_m = np.hypot(airborne["x_m"].diff(), airborne["y_m"].diff()).sum()
    assert path_m > 1.0, path_m
    # The kill: stop setpoints reach the drone, its motors go off and stay off.
    stops = _truth(emulator, "setpoints")
    stops = stops[stops["kind"] == "stop"]
    assert len(stops) > 0
    arrived_ns = int(stops["t_ns"].iloc[0])
    after = trajectory[trajectory["t_ns"] >= arrived_ns]
    off_ns = int(after[~after["motors_on"]]["t_ns"].iloc[0])
    assert (off_ns - arrived_ns) / 1e6 <= 50.0
    assert not trajectory[trajectory["t_ns"] > off_ns]["motors_on"].any()
    assert trajectory[trajectory["t_ns"] < arrived_ns]["z_m"].iloc[-1] > 0.3  # killed in the air


def test_a_closed_tab_lands_the_drone_flown_from_the_page(
    tmp_path: Path, browser_context: Any
) -> None:
    emulator = start_emulator(tmp_path, *REMOTE)
    session = tmp_path / "session"
    station = Station(emulator, session, "--pilot", "keyboard")
    try:
        page = Page(browser_context, station.url)
        _take_off(page)
        page.click("● Record")
        page.wait_text("REC acq-001")
        page.page.locator("body").press("a", delay=800)  # held A: yaw left for 0.8 s
        time.sleep(1.0)
        closed_ns = time.time_ns()
        page.page.close()  # the only tab, mid-flight
        time.sleep(10.0)  # 2 s grace, 1 s hover, 1 m down at 0.3 m/s
        page = Page(browser_context, station.url)
        page.wait_text("phase landed", 20_000)
        page.click("■ Stop")
        page.page.wait_for_function(
            "() => (document.querySelector('#summary-card') || {innerText: ''})"
            ".innerText.includes('duration')",
            timeout=60_000,
        )
        page.page.close()
    finally:
        log = station.stop()
        _stop_emulator(emulator)
    assert "Traceback" not in log, log[-3000:]

    path = session / "acq-001.mcap"
    sent = _setpoints(path)
    turning = [s for s in sent if s["phase"] == "flying" and s["yaw_rate_dps"] > 0]
    assert turning and {round(s["stick"]["yaw"], 3) for s in turning} == {0.6}
    landing = next(s for s in sent if s["phase"] == "landing")
    waited_s = (time_ns(landing["host_send_time"]) - closed_ns) / 1e9
    assert 2.0 <= waited_s <= 4.0, waited_s  # the grace for a reload, then down
    texts = [text for _t, text in _logs(path)]
    why = [
        "every browser tab closed while flying (not a kill)",
        "no browser tab for 2 s (flying): the keyboard counts as lost",
        "keyboard lost while flying: hovering 1 s, then landing",
        "pilot: landed, motors off",
    ]
    for line in why:
        assert any(line in t for t in texts), (line, texts)
    trajectory = _truth(emulator, "trajectory")
    events = _truth(emulator, "events")
    assert not (events["kind"] == "crash").any(), events.to_string()
    assert trajectory["z_m"].max() > 0.8
    last = trajectory.iloc[-1]
    assert last["z_m"] < 0.05 and not last["motors_on"]


def _commanded_dps(value: float) -> float:
    raw = round(value * 32767) / 32767
    return shape_axis(raw, DEFAULT_MAPPING.yaw) * DEFAULT_MAPPING.flight.max_yaw_rate_dps


def test_a_gamepad_flies_through_the_station_and_a_stop_lands_it(
    tmp_path: Path, browser_context: Any
) -> None:
    from tests.collector.pilot.virtual_pad import VirtualPad

    emulator = start_emulator(tmp_path, *REMOTE)
    pad = VirtualPad()
    session = tmp_path / "session"
    station = InProcessStation(
        StationConfig(
            out=session,
            radio_uri=emulator.radio_uri,
            camera_uri=emulator.camera_uri,
            connect_timeout_s=30.0,
            pilot=PilotSettings(PilotKind.GAMEPAD, DEFAULT_MAPPING),
        )
    )
    closed = threading.Event()
    try:
        station.connect()
        page = Page(browser_context, f"http://127.0.0.1:{station.port}/")
        page.wait_text("connected · phase", 20_000)
        _take_off(page)  # the page's buttons fly a gamepad pilot too
        page.click("● Record")
        page.wait_text("REC acq-001")
        for value in (0.6, -0.35):
            pad.set_axis("leftx", value)
            time.sleep(1.5)
        pad.set_axis("leftx", 0.0)
        time.sleep(0.5)
        page.page.close()  # the pad flies on without a tab: it has its own kill
        time.sleep(3.0)
        assert station.pilot is not None and station.pilot.phase.value == "flying"
        station.close("station stop (test)")  # lands first, then finishes the acquisition
        closed.set()
    finally:
        if not closed.is_set():
            station.close()
        pad.detach()
        _stop_emulator(emulator)

    path = session / "acq-001.mcap"
    logged = {
        np.float32(r["ctrltarget"]["yaw"]) for r in map(json.loads, _msgs(path, "/stm32/range"))
    }
    for value in (0.6, -0.35):  # the STM32 logged each stick position's command
        assert np.float32(_commanded_dps(value)) in logged, (value, sorted(logged))
    phases = [s["phase"] for s in _setpoints(path)]
    assert phases.index("landing") < phases.index("landed")
    texts = [text for _t, text in _logs(path)]
    assert any("station stop (test) while flying: landing first" in t for t in texts), texts
    assert any("pilot: landed, motors off" in t for t in texts)
    assert _metadata(path)["pilot"]["source"] == "gamepad"
    trajectory = _truth(emulator, "trajectory")
    assert trajectory["z_m"].max() > 0.8
    last = trajectory.iloc[-1]
    assert last["z_m"] < 0.05 and not last["motors_on"]


def _msgs(path: Path, topic: str) -> list[bytes]:
    return [m.data for m in _read(path, topic)]
