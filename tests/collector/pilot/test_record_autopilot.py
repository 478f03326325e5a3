"""``record --pilot autopilot`` against ``emulate --pilot remote``, end to end: after the link
drops (an STM32 reboot that closes its port) and cflib reconnects, the autopilot arms again and
the drone flies on (the emulator's truth is the judge)."""

from __future__ import annotations

import threading
from pathlib import Path

import pandas as pd
import pytest

from collector.pilot.run import PilotKind, PilotSettings
from collector.recorder import record
from collector.session import RecordConfig, RecordResult
from tests.collector.conftest import start_emulator
from tests.collector.pilot.test_remote_flight import logs

pytestmark = pytest.mark.slow
REBOOT_S = 6.0  # simulated, from the recorder's first datagram: the drone is flying by then
RECORD_S = 14.0


def test_after_a_link_drop_the_autopilot_arms_again_and_flies_on(tmp_path: Path) -> None:
    emulator = start_emulator(
        tmp_path,
        *("--pilot", "remote", "--scenario", "corridor-straight", "--duration", "600"),
        *("--start-on-connect", "--fault", f"stm32_reboot_s={REBOOT_S:g}"),
        *("--fault", "stm32_reboot_drops_link=1"),
    )
    try:
        config = RecordConfig(
            radio_uri=emulator.radio_uri,
            camera_uri=emulator.camera_uri,
            out_dir=tmp_path / "sessions",
            name="auto",
            connect_timeout_s=30,
            duration_s=RECORD_S,
            pilot=PilotSettings(PilotKind.AUTOPILOT),
        )
        result: list[RecordResult] = []
        recorder = threading.Thread(target=lambda: result.append(record(config)))
        recorder.start()
        recorder.join(timeout=RECORD_S + 60)
        assert result, "the recorder did not finish"
        assert emulator.stop() == 0, emulator.log_tail()
    finally:
        emulator.stop()
    setpoints = pd.read_parquet(emulator.truth / "setpoints.parquet")
    trajectory = pd.read_parquet(emulator.truth / "trajectory.parquet")
    events = pd.read_parquet(emulator.truth / "events.parquet")
    reboot_ns = int(REBOOT_S * 1e9)
    arms = setpoints[setpoints["kind"] == "arm"]["t_ns"]
    assert (arms < reboot_ns).any() and (arms > reboot_ns).any(), arms.tolist()
    # flying at height before the drop, and again after the re-arm and take-off
    flying = trajectory[(trajectory["state"] == "flying") & (trajectory["z_m"] > 0.9)]
    assert (flying["t_ns"] < reboot_ns).any()
    assert (flying["t_ns"] > int(arms[arms > reboot_ns].iloc[0])).any()
    assert not (events["kind"] == "crash").any(), events.to_string()
    texts = logs(result[0].path)
    lost = next(i for i, t in enumerate(texts) if "radio link lost" in t)
    assert "pilot: armed" in texts[lost:], texts
