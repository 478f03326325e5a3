"""Crashes: ``kill -9`` of the recorder at random moments, and of the emulator mid-flight.

* Recorder: LANES emulators (time-scale 1) side by side, each serving its share of KILLS
  recorders one after the other; each is killed with SIGKILL at a random moment (seed printed,
  reproducible); ``recover`` of its
  ``.mcap.part`` must keep every frame and every log sample the emulator sent to it more than
  2 s before the kill.
* Emulator: killed with SIGKILL mid-flight and restarted on the same ports. The recorder keeps
  running, logs the loss on ``/collector/log``, reconnects both links when the drone comes back
  and goes on writing the SAME acquisition (same file): the restarted drone's clocks start again
  at 0, which the file shows as a new epoch (camera and STM32), never as one continuous clock.
"""

from __future__ import annotations

import json
import signal
import socket
import subprocess
import time
import zlib
from collections import Counter
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import cast

import numpy as np
import pandas as pd
import pytest
from foxglove_schemas_protobuf.CompressedImage_pb2 import CompressedImage
from foxglove_schemas_protobuf.Log_pb2 import Log
from mcap.reader import make_reader

from collector.recover import recover_file
from schemas import topics
from schemas.wire import LOG_BLOCKS, LOG_TICK_MODULUS
from tests.collector.conftest import (
    DRONET,
    Emulator,
    start_emulator,
    start_recorder,
    wait_until_recording,
)
from tests.collector.test_record_emulated import (
    BLOCK_KEY,
    coverage,
    image_keys,
    read_messages,
    sample_keys,
    truth_sample_keys,
)

KILLS = 10  # real SIGKILLs per run, on LANES emulators at once
LANES = 2  # each emulator serves KILLS // LANES recorders one after the other
KILL_AFTER_S = (2.8, 4.8)  # a kill this long after the .part appeared (0.8-2.8 s of old frames)
MIN_OLD_FRAMES = 2  # per kill, frames sent > 2 s before it (not vacuous); 10 fps
LOSS_BOUND_NS = 2_000_000_000
SLACK_NS = 200_000_000  # truth time counts from the reset pulse, boot_ms after process start


def _stop_all(*procs: subprocess.Popen[str]) -> None:
    for proc in procs:
        if proc.poll() is None:
            proc.kill()
            proc.wait(30)


def _keys_of(rows: pd.DataFrame, block: str) -> list[tuple[int, float]]:
    """The (raw tick, value) key of every truth row, in row order (as truth_sample_keys)."""
    ticks = rows["tick"].to_numpy(np.int64) % LOG_TICK_MODULUS
    values = np.round(rows[BLOCK_KEY[block]].to_numpy(float), 3)
    return list(zip(ticks.tolist(), values.tolist(), strict=True))


def _recover(part: Path, out: Path) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [DRONET, "recover", str(part), "-o", str(out)],
        capture_output=True,
        text=True,
        timeout=120,
        check=False,
    )


def _lost_old_frames(
    frames: pd.DataFrame, recovered: Path, killed_wall_ns: int, emulator: Emulator
) -> tuple[int, int, int]:
    """(frames sent to this recorder > 2 s before the kill, of which missing, samples missing)."""
    messages = read_messages(recovered)
    images = image_keys(messages)
    horizon_ns = killed_wall_ns - emulator.started_wall_ns - LOSS_BOUND_NS - SLACK_NS
    crcs = frames["jpeg_crc32"].astype(np.int64)
    mine = frames[crcs.isin(list(images))]
    if mine.empty:
        return 0, 0, 0
    # this recorder's frames: from the first one it wrote up to the horizon
    window = frames[
        (frames["latch_ns"] >= mine["latch_ns"].min()) & (frames["latch_ns"] < horizon_ns)
    ]
    missing = Counter(window["jpeg_crc32"].astype(np.int64).tolist()) - images
    return len(window), sum(missing.values()), 0


def _kill_lane(
    root: Path, lane: int, moments: list[float]
) -> list[tuple[int, Path, int, Emulator]]:
    """One emulator; one recorder per moment, each SIGKILLed that long after its .part appeared."""
    emulator = start_emulator(root / f"lane{lane}", "--seed", str(9 + lane))
    kills: list[tuple[int, Path, int, Emulator]] = []  # (index, part, killed wall ns, emulator)
    try:
        for j, after_s in enumerate(moments):
            i = lane + LANES * j
            recorder = start_recorder(emulator, root / "sessions", "--name", f"k{i}")
            part = root / "sessions" / f"k{i}.mcap.part"
            try:
                wait_until_recording(recorder, part)
                time.sleep(after_s)
                recorder.send_signal(signal.SIGKILL)
                kills.append((i, part, time.time_ns(), emulator))
                recorder.wait(30)
            finally:
                _stop_all(recorder)
        assert emulator.stop() == 0, emulator.log_tail()
    finally:
        _stop_all(emulator.proc)
    return kills


def _check_kill(
    root: Path, i: int, part: Path, killed_ns: int, emulator: Emulator
) -> tuple[int, int, int]:
    """(frames sent > 2 s before the kill, of which missing, images recovered); asserts."""
    assert part.exists() and not part.with_suffix("").exists()
    out = root / f"recovered-{i}.mcap"
    proc = _recover(part, out)
    assert proc.returncode in (0, 3), proc.stdout + proc.stderr
    frames = pd.read_parquet(emulator.truth / "frames.parquet")
    samples = pd.read_parquet(emulator.truth / "samples.parquet")
    _judge_matches_and_losses(root, i, part, out, frames, samples)
    sent_old, missing, _ = _lost_old_frames(frames, out, killed_ns, emulator)
    assert sent_old >= MIN_OLD_FRAMES, (i, sent_old)  # not vacuous
    assert missing == 0, (i, sent_old, missing)
    horizon_ns = killed_ns - emulator.started_wall_ns - LOSS_BOUND_NS - SLACK_NS
    messages = read_messages(out)
    for spec in LOG_BLOCKS:
        got = sample_keys(messages, spec.name)
        rows_of_block = samples[samples[BLOCK_KEY[spec.name]].notna()]
        keys = _keys_of(rows_of_block, spec.name)
        # this recorder's samples: from the first one it wrote up to the horizon
        first_ns = rows_of_block["true_ns"][[k in got for k in keys]].min()
        window = rows_of_block[
            (rows_of_block["true_ns"] >= first_ns) & (rows_of_block["true_ns"] < horizon_ns)
        ]
        truth = truth_sample_keys(window, spec.name)
        assert sum(truth.values()) > 0, (i, spec.name)
        assert coverage(truth, got) == 1.0, (i, spec.name)
    return sent_old, missing, len(messages[topics.CAMERA_IMAGE])


def _by_seq(path: Path) -> dict[str, dict[int, bytes]]:
    """Per topic: message sequence -> data (CRCs validated)."""
    found: dict[str, dict[int, bytes]] = {}
    with path.open("rb") as stream:
        for _s, channel, message in make_reader(stream, validate_crcs=True).iter_messages():
            found.setdefault(channel.topic, {})[message.sequence] = message.data
    return found


def _judge_matches_and_losses(
    root: Path, i: int, part: Path, out: Path, frames: pd.DataFrame, samples: pd.DataFrame
) -> None:
    """The recovered file's /sync/match covers every kept frame and is resync's; what the
    loss report says is lost, plus each topic's tail, is what the emulator sent and the file
    lacks."""
    report = recover_file(part, root / f"again-{i}.mcap")  # the report of the same recovery
    kept = _by_seq(out)
    camera = {seq: json.loads(d) for seq, d in kept[topics.CAMERA_FRAME].items()}
    resynced = root / f"resync-{i}.mcap"
    done = subprocess.run(
        [DRONET, "resync", str(out), "-o", str(resynced)],
        capture_output=True, text=True, timeout=300, check=False,
    )  # fmt: skip
    if "not recomputed" in report.sync:  # resync refuses the file too, for the same reason
        # (an emulator catching up on a loaded box: its ticks ran faster than its time scale)
        assert done.returncode == 2 and done.stderr.strip().split("': ", 1)[-1] in report.sync
        return
    matches = [json.loads(d) for d in kept[topics.SYNC_MATCH].values()]
    assert sorted(m["frame_seq"] for m in matches) == sorted(camera), i
    assert done.returncode == 0, done.stderr
    again = [json.loads(d) for d in _by_seq(resynced)[topics.SYNC_MATCH].values()]
    assert sorted(again, key=lambda m: m["frame_seq"]) == sorted(
        matches, key=lambda m: m["frame_seq"]
    ), i
    losses = {t.topic: t for t in report.losses}
    # images: the truth's frames from this recorder's first on, that the file has no image of
    crcs = {
        zlib.crc32(CompressedImage.FromString(d).data) for d in kept[topics.CAMERA_IMAGE].values()
    }
    mine = frames[frames["latch_ns"] >= frames[frames["jpeg_crc32"].isin(crcs)]["latch_ns"].min()]
    missing = set(mine[~mine["jpeg_crc32"].isin(crcs)]["tick"].tolist())
    last_tick = max(f["tick"] for f in camera.values())
    reported = {camera[s]["tick"] for s in losses[topics.CAMERA_IMAGE].lost_seq}
    tail = {t for t in missing if t > last_tick}
    assert missing == reported | tail and not reported & tail, (i, missing, reported, tail)
    assert losses[topics.CAMERA_FRAME].lost == 0
    # log blocks: a sample this recorder got no copy of, sent before its last kept one, is
    # reported; one sent after it is the tail, even in the same tick (two 100 Hz samples share
    # a 15 ms tick, so "up to the last kept tick" counted a tail sample as lost inside)
    for spec in LOG_BLOCKS:
        topic = topics.log_block_topic(spec.name)
        body = [json.loads(d) for d in kept[topic].values()]
        got = {
            (
                b["tick_raw"],
                round(
                    float(
                        b[BLOCK_KEY[spec.name].split(".")[0]][BLOCK_KEY[spec.name].split(".")[1]]
                    ),
                    3,
                ),
            )
            for b in body
        }
        rows = samples[samples[BLOCK_KEY[spec.name]].notna()]
        keys = _keys_of(rows, spec.name)
        present = np.array([k in got for k in keys])
        first_ns = rows["true_ns"][present].min()
        last_ns = rows["true_ns"][present].max()
        inside = (rows["true_ns"] >= first_ns) & (rows["true_ns"] <= last_ns) & ~present
        assert int(inside.sum()) == losses[topic].lost, (i, spec.name, rows["tick"][inside])


@pytest.mark.slow
def test_kill_9_of_the_recorder_at_random_moments_loses_at_most_2_s(tmp_path: Path) -> None:
    """KILLS recorders, LANES emulators at a time (~40 s wall): each recorder start costs ~1.5 s
    (imports; the cflib connect to the emulator takes ~50 ms), so lanes run side by side."""
    seed = cast(int, np.random.SeedSequence().entropy) % 2**32
    moments = np.random.default_rng(seed).uniform(*KILL_AFTER_S, KILLS).round(2).tolist()
    print(f"kill -9 moments (s after the .part appeared): {moments} (seed {seed})")
    with ThreadPoolExecutor(LANES) as pool:
        lanes = pool.map(
            lambda lane: _kill_lane(tmp_path, lane, moments[lane::LANES]), range(LANES)
        )
        kills = sorted(k for lane in lanes for k in lane)
        assert len(kills) == KILLS
        rows = list(pool.map(lambda k: (k[0], *_check_kill(tmp_path, *k)), kills))
    print("kill  at_s  frames_sent>2s_before  missing  images_recovered")
    for i, sent_old, missing, images in rows:
        print(f"{i}  {moments[i]}  {sent_old}  {missing}  {images}")
    assert sum(r[1] for r in rows) >= KILLS * 5, rows


def _free_port(kind: int) -> int:
    with socket.socket(socket.AF_INET, kind) as probe:
        probe.bind(("127.0.0.1", 0))
        port: int = probe.getsockname()[1]
        return port


@pytest.mark.slow
def test_kill_9_of_the_emulator_the_recorder_logs_it_and_resumes_in_the_same_file(
    tmp_path: Path,
) -> None:
    ports = ["--radio-port", str(_free_port(socket.SOCK_DGRAM))]
    ports += ["--camera-port", str(_free_port(socket.SOCK_STREAM))]

    def emulate(run: str, seed: str) -> Emulator:
        # start_emulator passes port 0 first; the later --radio-port/--camera-port win
        return start_emulator(tmp_path / run, "--time-scale", "2", "--seed", seed, *ports)

    first = emulate("first", "3")
    recorder = start_recorder(first, tmp_path / "sessions", "--name", "resumed")
    second: Emulator | None = None
    try:
        wait_until_recording(recorder, tmp_path / "sessions" / "resumed.mcap.part")
        time.sleep(3)
        first.proc.send_signal(signal.SIGKILL)
        first.proc.wait(30)
        time.sleep(2)  # the drone is gone for a while
        assert recorder.poll() is None, "the recorder must survive the drone's death"
        second = emulate("second", "4")
        time.sleep(8)  # reconnect (backoff <= 2 s, cflib handshake) and record a few seconds
        assert second.stop() == 0, second.log_tail()
        time.sleep(0.5)
        recorder.send_signal(signal.SIGINT)
        _out, err = recorder.communicate(timeout=60)
    finally:
        _stop_all(recorder, first.proc, *([second.proc] if second else []))
    assert recorder.returncode == 0, err
    path = tmp_path / "sessions" / "resumed.mcap"
    messages = read_messages(path)  # a valid, finished file (CRCs checked)
    logs = [Log.FromString(d).message for _t, d in messages[topics.COLLECTOR_LOG]]
    assert any(m.startswith("disconnect: radio") for m in logs), logs
    assert any("camera" in m and "disconnect" in m for m in logs), logs
    assert sum(m.startswith("connect: radio") for m in logs) >= 2, logs
    assert second is not None
    frames = pd.read_parquet(second.truth / "frames.parquet")
    truth_images = Counter(frames["jpeg_crc32"].astype(np.int64).tolist())
    images = image_keys(messages)
    # the restarted drone's frames are in the same file (most: the reconnect takes a moment)
    assert sum((truth_images & images).values()) >= 0.5 * len(frames), (len(frames), logs)
    camera = [json.loads(d) for _t, d in messages[topics.CAMERA_FRAME]]
    assert max(f["epoch"] for f in camera) >= 1  # the GAP8 tick went back: a new camera epoch
    ranges = [json.loads(d) for _t, d in messages["/stm32/range"]]
    assert max(s["epoch"] for s in ranges) >= 1  # the STM32 tick too
