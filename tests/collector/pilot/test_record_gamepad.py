"""``record`` with the gamepad pilot, end to end: a virtual SDL game controller in this process
flies through the real recorder, real cflib and UDP, against the real emulator process."""

from __future__ import annotations

import json
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import pytest
from foxglove_schemas_protobuf.Log_pb2 import Log
from mcap.reader import make_reader

from collector.pilot.mapping import DEFAULT_MAPPING, shape_axis
from collector.pilot.run import PilotKind, PilotSettings
from collector.recorder import record
from collector.session import RecordConfig, RecordResult
from collector.sync.online import recorder_matcher
from schemas import topics
from tests.collector.conftest import (
    Emulator,
    assert_foxglove_reads_everything,
    read_as_foxglove,
    start_emulator,
)
from tests.collector.pilot.virtual_pad import VirtualPad

pytestmark = pytest.mark.slow
YAW_STICK = (0.6, -0.35, 0.9)  # SDL leftx: + = right


@pytest.fixture
def emulator(tmp_path: Path) -> Iterator[Emulator]:
    emu = start_emulator(
        tmp_path, "--pilot", "remote", "--scenario", "corridor-straight", "--duration", "300"
    )
    yield emu
    emu.stop()


def messages(path: Path, topic: str) -> list[bytes]:
    with path.open("rb") as stream:
        return [m.data for _s, _c, m in make_reader(stream).iter_messages(topics=[topic])]


def logs(path: Path) -> list[str]:
    out = []
    for data in messages(path, topics.COLLECTOR_LOG):
        log = Log()
        log.ParseFromString(data)
        out.append(log.message)
    return out


def press(pad: VirtualPad, button: str) -> None:
    pad.set_button(button, True)
    time.sleep(0.1)
    pad.set_button(button, False)
    time.sleep(0.1)


def counts(path: Path) -> dict[str, int]:
    with path.open("rb") as stream:
        summary = make_reader(stream).get_summary()
    assert summary is not None and summary.statistics is not None
    by_id = summary.statistics.channel_message_counts
    return {c.topic: by_id.get(i, 0) for i, c in summary.channels.items()}


def test_a_gamepad_flight_then_unplugged_lands(
    emulator: Emulator, tmp_path: Path, node_reader: list[str]
) -> None:
    pad = VirtualPad()
    stop = threading.Event()
    config = RecordConfig(
        radio_uri=emulator.radio_uri,
        camera_uri=emulator.camera_uri,
        out_dir=tmp_path,
        name="pad",
        connect_timeout_s=30,
        pilot=PilotSettings(PilotKind.GAMEPAD, DEFAULT_MAPPING),
    )
    result: list[RecordResult] = []
    matcher = recorder_matcher(config.blocks, config.metadata)
    recorder = threading.Thread(
        target=lambda: result.append(record(config, matcher=matcher, stop=stop))
    )
    recorder.start()
    try:
        part = tmp_path / "pad.mcap.part"
        deadline = time.monotonic() + 60
        while not part.exists() and time.monotonic() < deadline:
            time.sleep(0.05)
        press(pad, "a")  # arm
        press(pad, "y")  # take off (1 m at 0.5 m/s)
        time.sleep(2.5)
        for value in YAW_STICK:
            pad.set_axis("leftx", value)
            time.sleep(0.6)
        pad.detach()  # unplugged mid-flight: hover 1 s, then land (~3.2 s)
        time.sleep(6.0)
    finally:
        pad.detach()
        stop.set()
        recorder.join(timeout=60)
    assert result, "the recorder did not finish"
    path = result[0].path
    sent = [json.loads(m) for m in messages(path, topics.PILOT_SETPOINT)]
    flying = [s for s in sent if s["kind"] == "hover" and s["phase"] == "flying"]
    yaws = {round(s["yaw_rate_dps"], 9) for s in flying}
    for value in YAW_STICK:  # each stick position's command, after dead zone, expo and scale
        raw = round(value * 32767) / 32767
        expected = shape_axis(raw, DEFAULT_MAPPING.yaw) * DEFAULT_MAPPING.flight.max_yaw_rate_dps
        assert round(expected, 9) in yaws, (expected, sorted(yaws))
    assert all(s["stick"]["yaw"] * 90.0 == pytest.approx(s["yaw_rate_dps"]) for s in flying)
    phases = [s["phase"] for s in sent]
    landing = phases.index("landing")
    assert "flying" not in phases[landing:]  # never flies on
    after = sent[landing:]
    assert all(s["yaw_rate_dps"] == 0 for s in after if s["kind"] == "hover")
    assert [s["kind"] for s in after if s["kind"] != "hover"][:2] == ["stop", "stop"]
    assert "landed" in phases
    text = logs(path)
    assert any("gamepad lost while flying: hovering 1 s, then landing" in t for t in text)
    assert any("pilot: landed, motors off" in t for t in text)
    with path.open("rb") as stream:
        meta = {m.name: m.metadata for m in make_reader(stream).iter_metadata()}
    assert meta["pilot"]["source"] == "gamepad" and "[axes.yaw]" in meta["pilot"]["mapping_toml"]
    # Foxglove opens /pilot/setpoint like every other channel, every number exact
    assert_foxglove_reads_everything(read_as_foxglove(node_reader, path), counts(path))
