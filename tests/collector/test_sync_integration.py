"""Online (as recorded) == offline (resync) on a real emulate + record run, with faults on."""

from __future__ import annotations

import json
import subprocess
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from foxglove_schemas_protobuf.Log_pb2 import Log
from mcap.reader import make_reader

from collector.sync.recording_io import read_matches
from schemas import topics
from tests.collector.conftest import (
    DRONET,
    Emulator,
    inspect_json,
    start_emulator,
    start_recorder,
)

pytestmark = pytest.mark.slow


def _bodies(path: Path) -> list[dict[str, object]]:
    with path.open("rb") as stream:
        reader = make_reader(stream)
        out = [json.loads(m.data) for _, _, m in reader.iter_messages(topics=["/sync/match"])]
    return sorted(out, key=lambda b: int(b["frame_seq"]))


def test_online_equals_resync_and_the_flight_after_a_reboot_is_matched_right(
    tmp_path: Path, emulator_factory: list[Emulator]
) -> None:
    scale, record_s, reboot_s = 2.0, 22.0, 26.0
    # no --duration: the emulator runs until stopped; its clock starts at the recorder's
    # connect, so a slow start-up on a loaded box cannot put the reboot before the recording
    emulator = start_emulator(
        tmp_path, "--scenario", "u-turn", "--time-scale", str(scale), "--start-on-connect",
        "--fault", "camera_drop=0.1", "--fault", "radio_loss=0.05",
        "--fault", f"stm32_reboot_s={reboot_s}",
    )  # fmt: skip
    emulator_factory.append(emulator)
    out = tmp_path / "sessions"
    recorder = start_recorder(
        emulator, out, "--name", "acq", "--duration", str(record_s), "--connect-timeout", "60",
        "--meta", f"emulator.time_scale={scale}",
    )  # fmt: skip
    assert recorder.wait(timeout=180) == 0, recorder.stderr.read() if recorder.stderr else ""
    assert emulator.stop() == 0, emulator.log_tail()
    mcap = out / "acq.mcap"
    resynced = tmp_path / "resync.mcap"
    done = subprocess.run(
        [DRONET, "resync", str(mcap), "-o", str(resynced)],
        capture_output=True, text=True, timeout=120, check=False,
    )  # fmt: skip
    assert done.returncode == 0, done.stderr
    online, offline = _bodies(mcap), _bodies(resynced)
    assert len(online) > 30
    assert online == offline  # the recorder's live matches are exactly the offline ones
    with mcap.open("rb") as a, resynced.open("rb") as b:
        live = {m.name: m.metadata for m in make_reader(a).iter_metadata()}["sync"]
        again = {m.name: m.metadata for m in make_reader(b).iter_metadata()}["sync"]
    assert live == again  # same clock model, same latency (estimated from the JPEGs or prior)
    # the latency comes from the recording (the chunk spans), not the 40 ms prior: ≈ 28–31 ms.
    # Unless the box was so overloaded that the host read most frames in one go (seen at load
    # ~6 on 2 cores: log-sample jitter 59 ms, 176 of 399 frames with a zero span): then there
    # is nothing to measure and the prior is the right answer.
    if float(live["sample_jitter_ns"]) < 10e6:
        assert live["latency_source"] in {"stream", "estimated"}, live
        assert 20e6 < float(live["latency_ns"]) < 38e6, live

    matches, meta = read_matches(resynced)
    if int(meta["state_epochs"]) < 2:
        pytest.skip("the recorder connected after the STM32 reboot (a very loaded machine)")
    truth = pd.read_parquet(emulator.truth / "frames.parquet").set_index("tick")
    matched = [m for m in matches if m.matched]
    if "refused" in meta["counter_offset_epoch_1"]:
        # an offset is refused only when the host times cannot place it within half a tick
        # (log-sample jitter of tens of ms on an overloaded box); then nothing after the
        # reboot may be matched: a refusal never guesses
        assert float(meta["sample_jitter_ns"]) >= 10e6, meta
        assert not [m for m in matched if m.state_epoch == 1], meta
        pytest.skip(f"counter offset refused under host jitter: {meta['counter_offset_epoch_1']}")
    # after the reboot the STM32 counts from 0 while the GAP8 does not: matched on the
    # estimated counter offset, each at the right pose and on the right STM32 tick
    after = 0
    for m in matched:
        true = truth.loc[m.frame_tick]
        assert m.x_m is not None and m.y_m is not None, m
        assert np.hypot(m.x_m - true["x_m"], m.y_m - true["y_m"]) < 0.25, m
        assert m.residual_ns is not None and abs(m.residual_ns) <= 30_000_000
        after += m.state_epoch == 1
    kept = {m.frame_tick for m in matched}
    recorded = {m.frame_tick for m in matches}
    before = truth[truth["exposure_ns"] < (reboot_s - 1) * 1e9]
    assert np.mean([t in kept for t in before.index if t in recorded]) > 0.9
    synced_s = reboot_s + 0.6 + 0.5  # the new STM32's reset pulse (stm32_resync_ms), + 0.5 s
    later = truth[truth["exposure_ns"] > synced_s * 1e9]
    share = np.mean([t in kept for t in later.index if t in recorded])
    assert after > 50 and share > 0.9, (after, share)


def test_a_recording_made_without_the_emulators_time_scale_is_flagged_and_resync_says_which(
    tmp_path: Path, emulator_factory: list[Emulator]
) -> None:
    """The ~25-30 % of frames unmatched "in a periodic pattern": an emulator at
    --time-scale K recorded without ``--meta emulator.time_scale=K``. The matcher then runs at
    1x, every segment's tick→host line is 1/K off nominal and refused as implausible, and the
    frames at each ~1 s segment's ends come out inconsistent. The recorder now logs it, resync
    refuses to guess (exit 2, the scale to pass), and with the scale every frame matches."""
    emulator = start_emulator(tmp_path, "--time-scale", "4", "--seed", "5")
    emulator_factory.append(emulator)
    out = tmp_path / "sessions"
    recorder = start_recorder(emulator, out, "--name", "noscale", "--duration", "6")
    assert recorder.wait(timeout=180) == 0, recorder.stderr.read() if recorder.stderr else ""
    assert emulator.stop() == 0, emulator.log_tail()
    mcap = out / "noscale.mcap"
    assert inspect_json(mcap)["anomalies"].get("collector log: sync", 0) >= 1
    with mcap.open("rb") as stream:
        logs = [
            Log.FromString(m.data).message
            for _, _, m in make_reader(stream).iter_messages(topics=[topics.COLLECTOR_LOG])
        ]
    # ~4x: the emulator may slip behind its schedule on a loaded box
    assert any(line.startswith("sync: the STM32 tick runs ") for line in logs), logs
    refused = subprocess.run(
        [DRONET, "resync", str(mcap), "-o", str(tmp_path / "r1.mcap")],
        capture_output=True, text=True, timeout=120, check=False,
    )  # fmt: skip
    assert refused.returncode == 2, refused.stderr
    assert "pass --time-scale " in refused.stderr and "time scale 1 implies" in refused.stderr
    assert not (tmp_path / "r1.mcap").exists()
    done = subprocess.run(
        [DRONET, "resync", str(mcap), "-o", str(tmp_path / "r4.mcap"), "--time-scale", "4"],
        capture_output=True, text=True, timeout=120, check=False,
    )  # fmt: skip
    assert done.returncode == 0, done.stderr
    matches, _meta = read_matches(tmp_path / "r4.mcap")
    assert len(matches) > 30
    assert sum(m.matched for m in matches) >= 0.95 * len(matches)
