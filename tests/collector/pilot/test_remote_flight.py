"""Closed loop: a virtual SDL game controller flies ``emulate --pilot remote`` through the real
recorder (cflib over UDP). The emulator's truth is the judge: the drone follows the sticks, it
lands when the pad is unplugged, it stops within 100 ms of the kill button, and the built
dataset's ``yaw_rate`` is the command the STM32 logged."""

from __future__ import annotations

import json
import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import pytest
from foxglove_schemas_protobuf.Log_pb2 import Log
from mcap.reader import make_reader

from collector.pilot.mapping import DEFAULT_MAPPING, shape_axis
from collector.pilot.run import PilotKind, PilotSettings
from collector.recorder import record
from collector.session import RecordConfig, RecordResult
from collector.sync.online import recorder_matcher
from labeling.build.config import AugmentConfig, BalanceConfig, BuildConfig
from labeling.build.pipeline import build_dataset
from schemas import topics
from schemas.json_time import time_ns
from tests.collector.conftest import Emulator, inspect_json, start_emulator
from tests.collector.pilot.virtual_pad import VirtualPad
from tests.faults.sensor_labels import judge_on_logged_tof

pytestmark = pytest.mark.slow
MAX_YAW = DEFAULT_MAPPING.flight.max_yaw_rate_dps
YAW_STICK = (0.6, -0.35, 0.9)  # SDL leftx: + = right
HOLD_S = 2.0


def commanded_dps(value: float) -> float:
    """What a stick position commands: 16-bit SDL value, dead zone, expo, 90 deg/s."""
    raw = round(value * 32767) / 32767
    return shape_axis(raw, DEFAULT_MAPPING.yaw) * MAX_YAW


@pytest.fixture
def emulator(tmp_path: Path) -> Iterator[Emulator]:
    emu = start_emulator(
        tmp_path, "--pilot", "remote", "--scenario", "corridor-straight", "--duration", "600"
    )
    yield emu
    emu.stop()


class Flight:
    """``record --pilot gamepad`` in a thread of this process, fed by a virtual pad."""

    def __init__(self, emulator: Emulator, out: Path) -> None:
        self.pad = VirtualPad()
        self.stop = threading.Event()
        self.out = out
        config = RecordConfig(
            radio_uri=emulator.radio_uri,
            camera_uri=emulator.camera_uri,
            out_dir=out,
            name="flight",
            connect_timeout_s=30,
            metadata={"acquisition": {"height_m": "1.0"}},
            pilot=PilotSettings(PilotKind.GAMEPAD, DEFAULT_MAPPING),
        )
        self.result: list[RecordResult] = []
        matcher = recorder_matcher(config.blocks, config.metadata)
        self.thread = threading.Thread(
            target=lambda: self.result.append(record(config, matcher=matcher, stop=self.stop))
        )
        self.thread.start()
        deadline = time.monotonic() + 60
        while not (out / "flight.mcap.part").exists():
            assert time.monotonic() < deadline and self.thread.is_alive(), "not recording"
            time.sleep(0.05)

    def press(self, button: str) -> int:
        """Press and release; the host time (ns) of the press."""
        t_ns = time.time_ns()
        self.pad.set_button(button, True)
        time.sleep(0.1)
        self.pad.set_button(button, False)
        time.sleep(0.1)
        return t_ns

    def until(self, check: Callable[[], bool], timeout_s: float = 20.0) -> None:
        deadline = time.monotonic() + timeout_s
        while not check():
            assert time.monotonic() < deadline
            time.sleep(0.05)

    def take_off(self) -> None:
        self.press("a")
        self.press("y")
        time.sleep(3.5)  # 1 m at 0.5 m/s, then settled

    def end(self) -> Path:
        self.pad.detach()
        self.stop.set()
        self.thread.join(timeout=60)
        assert self.result, "the recorder did not finish"
        return self.result[0].path


def read(path: Path, topic: str) -> list[dict[str, Any]]:
    with path.open("rb") as stream:
        reader = make_reader(stream)
        return [json.loads(m.data) for _s, _c, m in reader.iter_messages(topics=[topic])]


def logs(path: Path) -> list[str]:
    """The ``/collector/log`` texts of a recording."""
    out = []
    with path.open("rb") as stream:
        for _s, _c, message in make_reader(stream).iter_messages(topics=[topics.COLLECTOR_LOG]):
            log = Log()
            log.ParseFromString(message.data)
            out.append(log.message)
    return out


def truth(emulator: Emulator, name: str) -> pd.DataFrame:
    assert emulator.stop() == 0, emulator.log_tail()
    return pd.read_parquet(emulator.truth / f"{name}.parquet")


def test_sticks_fly_the_drone_and_unplugged_it_lands(emulator: Emulator, tmp_path: Path) -> None:
    flight = Flight(emulator, tmp_path / "sessions")
    flight.take_off()
    for value in YAW_STICK:
        flight.pad.set_axis("leftx", value)
        time.sleep(HOLD_S)
    flight.pad.set_axis("leftx", 0.0)
    time.sleep(0.5)
    flight.pad.detach()  # unplugged mid-flight: hover 1 s, then land at 0.3 m/s
    time.sleep(6.0)
    path = flight.end()
    trajectory = truth(emulator, "trajectory")
    events = truth(emulator, "events")

    # the STM32 logged exactly the commands: each stick position after dead zone, expo, scale
    logged = np.array([r["ctrltarget"]["yaw"] for r in read(path, "/stm32/range")], np.float32)
    expected = {np.float32(commanded_dps(v)) for v in YAW_STICK}
    assert expected <= set(logged.tolist())
    assert set(logged.tolist()) <= expected | {np.float32(0.0)}
    # the emulated drone turned at those rates (first-order response: settled after ~1 s)
    flying = trajectory[trajectory["state"] == "flying"]
    for value in YAW_STICK:
        held = flying[np.isclose(flying["sp_yaw_rate_dps"], commanded_dps(value), atol=1e-4)]
        assert len(held) >= 100 * (HOLD_S - 0.3), value
        settled = held.iloc[100:]
        rate_dps = np.degrees(settled["yaw_rate_rps"].to_numpy())
        assert np.median(rate_dps) == pytest.approx(commanded_dps(value), rel=0.05)
    # unplugged: it landed (height to the floor, motors off) and never crashed
    assert not (events["kind"] == "crash").any(), events.to_string()
    last = trajectory.iloc[-1]
    assert last["z_m"] < 0.05 and not last["motors_on"]
    assert "landed" in [r["phase"] for r in read(path, topics.PILOT_SETPOINT)]

    # the built dataset's yaw_rate is that command, normalised by full stick
    dataset = tmp_path / "dataset"
    build_dataset(path.parent, dataset, BuildConfig(), workers=1, show_progress=False)
    frames = pd.concat(pd.read_parquet(p) for p in dataset.glob("data/split=*/*.parquet"))
    labels = set(np.round(frames["yaw_rate"].to_numpy(), 5).tolist())
    for value in YAW_STICK:
        assert round(float(np.float32(commanded_dps(value))) / MAX_YAW, 5) in labels


def test_an_arm_refused_while_the_drone_boots_is_asked_again(tmp_path: Path) -> None:
    # the STM32's pre-flight checks pass 1.04 s after the recorder's first datagram, so the
    # pilot's first arm requests are refused, as a drone just switched on refuses them
    emulator = start_emulator(
        tmp_path,
        *("--pilot", "remote", "--scenario", "corridor-straight", "--duration", "600"),
        *("--start-on-connect", "--fault", "boot_ms=1000"),
    )
    try:
        flight = Flight(emulator, tmp_path / "sessions")
        flight.press("a")
        flight.press("y")  # at once: the take-off waits for the drone's yes
        time.sleep(4.5)  # refused for <= 1.04 s, then 1 m at 0.5 m/s
        path = flight.end()
        setpoints = truth(emulator, "setpoints")
        trajectory = truth(emulator, "trajectory")
    finally:
        emulator.stop()
    arming = setpoints[setpoints["kind"].isin(["arm", "arm_refused"])]["kind"].tolist()
    assert arming[0] == "arm_refused" and "arm" in arming, arming
    assert arming.index("arm") == len(arming) - 1  # asked until the yes, never after
    flying = trajectory[trajectory["state"] == "flying"]
    assert flying["z_m"].max() == pytest.approx(1.0, abs=0.05)
    texts = logs(path)
    assert any("the drone refused to arm" in t for t in texts), texts
    assert "pilot: armed" in texts and "pilot: take-off waits for the drone to arm" in texts


def test_a_crash_into_a_wall_shows_in_truth_mcap_inspect_and_labels(
    emulator: Emulator, tmp_path: Path
) -> None:
    flight = Flight(emulator, tmp_path / "sessions")
    flight.take_off()
    time.sleep(1.0)  # along the corridor: nothing within 2 m ahead
    flight.pad.set_axis("leftx", -1.0)  # full left: 90 deg/s, a quarter turn to the wall
    time.sleep(1.15)
    flight.pad.set_axis("leftx", 0.0)
    flight.pad.set_axis("righty", -1.0)  # full forward (SDL +y is down): into the wall
    time.sleep(4.0)
    path = flight.end()
    events = truth(emulator, "events")
    frames = pd.read_parquet(emulator.truth / "frames.parquet")
    samples = pd.read_parquet(emulator.truth / "samples.parquet")

    crash = events[events["kind"] == "crash"]
    assert len(crash) == 1 and crash["detail"].iloc[0] == "wall", events.to_string()
    crash_ns = int(crash["t_ns"].iloc[0])
    # the MCAP: the STM32 logged the crashed bit, and inspect counts it as an anomaly
    infos = [int(r["supervisor"]["info"]) for r in read(path, "/stm32/flight")]
    assert any(info & 0x80 for info in infos)
    assert inspect_json(path)["anomalies"].get("drone: crashed", 0) == 1
    # the labels: clear ahead along the corridor, collision facing the wall before the contact
    # (every frame once: no zero-yaw balancing, no augmented copies)
    dataset = tmp_path / "dataset"
    every_frame = BuildConfig(
        balance=BalanceConfig(remove_fraction=0.0), augment=AugmentConfig(enabled=False)
    )
    build_dataset(path.parent, dataset, every_frame, workers=1, show_progress=False)
    data = pd.concat(pd.read_parquet(p) for p in dataset.glob("data/split=*/*.parquet"))
    labelled = data[data["copy_index"] == 0].merge(frames.drop_duplicates("tick"), on="tick")
    judged = judge_on_logged_tof(labelled, samples, BuildConfig().collision)
    assert judged.wrong == 0 and judged.judged >= 30, judged
    before = labelled[labelled["exposure_ns"] < crash_ns].sort_values("exposure_ns")
    assert (before["collision"] == 0).sum() >= 10  # flying along the corridor
    assert (before.tail(5)["collision"] == 1).all()  # the wall ahead, just before the contact


def test_kill_button_stops_the_motors_within_100_ms(emulator: Emulator, tmp_path: Path) -> None:
    flight = Flight(emulator, tmp_path / "sessions")
    flight.take_off()
    flight.pad.set_axis("leftx", 0.6)
    time.sleep(1.0)
    pressed_ns = flight.press("b")
    time.sleep(2.0)
    path = flight.end()
    setpoints = truth(emulator, "setpoints")
    trajectory = truth(emulator, "trajectory")
    sent = read(path, topics.PILOT_SETPOINT)
    first_stop = next(r for r in sent if r["kind"] == "stop")
    host_ms = (time_ns(first_stop["host_send_time"]) - pressed_ns) / 1e6
    arrived_ns = int(setpoints[setpoints["kind"] == "stop"]["t_ns"].iloc[0])
    after = trajectory[trajectory["t_ns"] >= arrived_ns]
    off_ns = int(after[~after["motors_on"]]["t_ns"].iloc[0])
    drone_ms = (off_ns - arrived_ns) / 1e6
    assert host_ms + drone_ms <= 100.0, (host_ms, drone_ms)
    assert not trajectory[trajectory["t_ns"] > off_ns]["motors_on"].any()  # killed stays off
