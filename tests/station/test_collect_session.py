"""`dronet-collect collect`: a reload keeps the state, a closed tab stops nothing, a restarted
session goes on numbering, and `--foxglove` serves the live topics over foxglove-sdk."""

from __future__ import annotations

import itertools
import json
import struct
import time
from pathlib import Path
from typing import Any, cast

import pytest
from foxglove_schemas_protobuf.CompressedImage_pb2 import CompressedImage
from mcap.reader import make_reader

from schemas import topics
from tests.station.conftest import Page, Station, start_emulator

pytestmark = [pytest.mark.slow, pytest.mark.timeout(900)]


def _read(path: Path) -> tuple[list[int], list[str]]:
    """(/camera/frame host receive times, /collector/log texts) of a complete MCAP."""
    from foxglove_schemas_protobuf.Log_pb2 import Log

    times: list[int] = []
    logs: list[str] = []
    with path.open("rb") as stream:
        reader = make_reader(stream)
        assert reader.get_summary() is not None  # complete: a summary section
        for _, channel, message in reader.iter_messages(
            topics=[topics.CAMERA_FRAME, topics.COLLECTOR_LOG]
        ):
            if channel.topic == topics.CAMERA_FRAME:
                times.append(message.log_time)
            else:
                log = Log()
                log.ParseFromString(message.data)
                logs.append(log.message)
    return times, logs


def test_reload_and_closed_tabs_keep_the_state_and_the_recording(
    tmp_path: Path, browser_context: Any
) -> None:
    emulator = start_emulator(tmp_path, "--scenario", "office-turns")
    session = tmp_path / "session"
    station = Station(emulator, session)
    try:
        page = Page(browser_context, station.url)
        page.type_into("place_id", "lab-3")
        page.choose("obstacles", "objects")
        page.click("● Record")
        page.wait_text("REC acq-001")
        # Reload: the same state (recording, list, form).
        page.page.reload()
        page.page.wait_for_function(
            "() => document.body && document.body.innerText.includes('REC acq-001')",
            timeout=60_000,
        )
        assert page.value("place_id") == "lab-3" and page.value("obstacles") == "objects"
        assert "recording" in page.page.locator("#acquisitions").inner_text()
        # Every tab closed mid-recording for 6 s: the recording goes on.
        page.page.close()
        closed_ns = time.time_ns()
        time.sleep(6.0)
        reopened_ns = time.time_ns()
        page = Page(browser_context, station.url)
        page.wait_text("REC acq-001")
        time.sleep(2.0)
        page.click("■ Stop")
        page.page.wait_for_function(
            "() => (document.querySelector('#summary-card') || {innerText: ''})"
            ".innerText.includes('duration')",
            timeout=60_000,
        )
        page.click("Keep")
        page.wait_text("— kept")
        page.page.close()
    finally:
        station.stop()

    times, logs = _read(session / "acq-001.mcap")
    assert not (session / "acq-001.mcap.part").exists()
    during = [t for t in times if closed_ns <= t <= reopened_ns]
    assert len(during) >= 30, len(during)  # ~60 frames at 10 frame/s while no tab was open
    gaps = [b - a for a, b in itertools.pairwise(times)]
    assert max(gaps) < 1_000_000_000
    assert any("browser tab disconnected (not a kill)" in line for line in logs)

    # A restarted session finds its acquisition and goes on numbering.
    station = Station(emulator, session)
    try:
        page = Page(browser_context, station.url)
        page.wait_text("acq-001")
        assert page.value("place_id") == "lab-3"  # remembered from the last acquisition
        page.click("● Record")
        page.wait_text("REC acq-002")
        time.sleep(2.0)
        page.click("■ Stop")
        page.page.close()
    finally:
        station.stop()
        emulator.stop()
    assert sorted(p.name for p in session.iterdir()) == ["acq-001.mcap", "acq-002.mcap"]


def test_foxglove_serves_the_live_topics(tmp_path: Path) -> None:
    from websockets.sync.client import connect

    emulator = start_emulator(tmp_path)
    station = Station(emulator, tmp_path / "session", "--foxglove", "--foxglove-port", "0")
    try:
        assert station.foxglove_url.startswith("ws://127.0.0.1:")
        protocol = cast(Any, "foxglove.sdk.v1")
        with connect(station.foxglove_url, subprotocols=[protocol]) as ws:
            channels: dict[str, dict[str, Any]] = {}
            deadline = time.monotonic() + 30
            while not {topics.CAMERA_IMAGE, "/stm32/range"} <= set(channels):
                assert time.monotonic() < deadline, channels
                message = ws.recv(timeout=30)
                if isinstance(message, str):
                    doc = json.loads(message)
                    if doc.get("op") == "advertise":
                        channels |= {c["topic"]: c for c in doc["channels"]}
            image, state = channels[topics.CAMERA_IMAGE], channels["/stm32/range"]
            assert image["schemaName"] == "foxglove.CompressedImage"
            assert image["encoding"] == "protobuf"
            assert state["encoding"] == "json"
            ws.send(
                json.dumps(
                    {
                        "op": "subscribe",
                        "subscriptions": [
                            {"id": 1, "channelId": image["id"]},
                            {"id": 2, "channelId": state["id"]},
                        ],
                    }
                )
            )
            got: dict[int, bytes] = {}
            while len(got) < 2:
                assert time.monotonic() < deadline + 30
                message = ws.recv(timeout=30)
                if isinstance(message, bytes) and message[0] == 1:
                    (sub,) = struct.unpack_from("<I", message, 1)
                    got[sub] = message[13:]
        picture = CompressedImage()
        picture.ParseFromString(got[1])
        assert picture.format == "jpeg" and picture.data[:2] == b"\xff\xd8"
        sample = json.loads(got[2])
        assert "range" in sample and "front" in sample["range"]
    finally:
        station.stop()
        emulator.stop()
