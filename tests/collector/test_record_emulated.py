"""End to end: the real emulator process, the real recorder process, real cflib/UDP and TCP.

The emulator's ``--truth`` files say what it sent; the MCAP file must hold it.
"""

from __future__ import annotations

import io
import itertools
import json
import signal
import subprocess
import time
import zlib
from collections import Counter
from pathlib import Path
from typing import Any, TypeVar, cast

import cv2
import numpy as np
import pandas as pd
import pytest
from foxglove_schemas_protobuf.CompressedImage_pb2 import CompressedImage
from foxglove_schemas_protobuf.Log_pb2 import Log
from google.protobuf.descriptor_pb2 import FileDescriptorProto, FileDescriptorSet
from mcap.reader import NonSeekingReader, make_reader

from collector.recover import recover_file
from schemas import topics
from schemas.wire import LOG_BLOCKS, LOG_TICK_MODULUS
from tests.collector.conftest import (
    DRONET,
    Emulator,
    assert_foxglove_reads_everything,
    flying,
    inspect_json,
    land,
    read_as_foxglove,
    read_with_node,
    start_emulator,
    start_recorder,
    wait_until_recording,
)
from tests.collector.test_mcap_io import EXPECTED_CHANNELS

K = TypeVar("K")
FLIGHT_S = 20  # the figure: 20 s at time-scale 1
# which truth column identifies a block's rows (truth samples are one table for all blocks)
BLOCK_KEY = {spec.name: spec.variables[0] for spec in LOG_BLOCKS}


def read_messages(path: Path) -> dict[str, list[tuple[int, bytes]]]:
    """(log_time, data) per topic, read with every CRC validated (chunks and data section)."""
    found: dict[str, list[tuple[int, bytes]]] = {}
    with path.open("rb") as stream:
        for _schema, channel, message in NonSeekingReader(
            stream, validate_crcs=True
        ).iter_messages():
            found.setdefault(channel.topic, []).append((message.log_time, message.data))
    return found


def image_keys(messages: dict[str, list[tuple[int, bytes]]]) -> Counter[int]:
    return Counter(
        zlib.crc32(CompressedImage.FromString(d).data) for _t, d in messages[topics.CAMERA_IMAGE]
    )


def sample_keys(
    messages: dict[str, list[tuple[int, bytes]]], block: str
) -> Counter[tuple[int, float]]:
    group, name = BLOCK_KEY[block].split(".")
    keys: Counter[tuple[int, float]] = Counter()
    for _t, data in messages[topics.log_block_topic(block)]:
        body = json.loads(data)
        keys[(body["tick_raw"], round(float(body[group][name]), 3))] += 1
    return keys


def truth_sample_keys(samples: pd.DataFrame, block: str) -> Counter[tuple[int, float]]:
    column = BLOCK_KEY[block]
    rows = samples[samples[column].notna()]
    ticks = rows["tick"].to_numpy(np.int64) % LOG_TICK_MODULUS
    return Counter(
        zip(ticks.tolist(), np.round(rows[column].to_numpy(float), 3).tolist(), strict=True)
    )


def coverage(truth: Counter[K], got: Counter[K]) -> float:
    total = sum(truth.values())
    return sum((truth & got).values()) / total if total else 0.0


@pytest.fixture(scope="module")
def flight(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Emulator, str]:
    """20 s recorded at time-scale 1 (from when the recorder is up), then the emulator stops
    (SIGINT: it writes its truth) and the recorder gets SIGINT."""
    tmp = tmp_path_factory.mktemp("flight")
    emulator = start_emulator(tmp, "--seed", "3")
    recorder = start_recorder(
        emulator, tmp / "sessions", "--name", "flight", "--meta", "light=dark"
    )
    with flying(emulator, recorder):
        wait_until_recording(recorder, tmp / "sessions" / "flight.mcap.part")
        time.sleep(FLIGHT_S)
        out, err = land(emulator, recorder)
    assert recorder.returncode == 0, err
    return tmp / "sessions" / "flight.mcap", emulator, out


@pytest.mark.slow
def test_the_file_holds_99_percent_of_what_the_emulator_sent(
    flight: tuple[Path, Emulator, str],
) -> None:
    path, emulator, summary = flight
    assert path.exists() and not path.with_name("flight.mcap.part").exists()
    assert "wrote" in summary
    messages = read_messages(path)
    frames = pd.read_parquet(emulator.truth / "frames.parquet")
    assert len(frames) >= (FLIGHT_S - 2) * 10
    truth_images = Counter(frames["jpeg_crc32"].astype(np.int64).tolist())
    images = image_keys(messages)
    assert coverage(truth_images, images) >= 0.99, (
        len(frames),
        len(messages[topics.CAMERA_IMAGE]),
    )
    samples = pd.read_parquet(emulator.truth / "samples.parquet")
    for spec in LOG_BLOCKS:
        truth = truth_sample_keys(samples, spec.name)
        assert sum(truth.values()) >= (FLIGHT_S - 2) * 1000 // spec.period_ms, spec.name
        assert coverage(truth, sample_keys(messages, spec.name)) >= 0.99, spec.name


@pytest.mark.slow
def test_every_image_decodes_and_names_are_the_contract_s(
    flight: tuple[Path, Emulator, str],
) -> None:
    path, _emulator, _summary = flight
    for _t, data in read_messages(path)[topics.CAMERA_IMAGE]:
        image = cv2.imdecode(
            np.frombuffer(CompressedImage.FromString(data).data, np.uint8), cv2.IMREAD_UNCHANGED
        )
        assert image is not None and image.shape == (244, 324)
    with path.open("rb") as stream:
        reader = make_reader(stream, validate_crcs=True)
        summary = reader.get_summary()
        assert summary is not None
        channels = {
            c.topic: (
                summary.schemas[c.schema_id].name,
                summary.schemas[c.schema_id].encoding,
                c.message_encoding,
            )
            for c in summary.channels.values()
        }
        assert channels == EXPECTED_CHANNELS
        image_schema = next(
            s for s in summary.schemas.values() if s.name == "foxglove.CompressedImage"
        )
        shipped = FileDescriptorProto()
        CompressedImage.DESCRIPTOR.file.CopyToProto(shipped)
        assert shipped in FileDescriptorSet.FromString(image_schema.data).file
        metadata = {m.name: dict(m.metadata) for m in reader.iter_metadata()}
    assert metadata["acquisition"]["light"] == "dark"
    assert metadata["collector"]["radio_uri"].startswith("udp://127.0.0.1:")
    assert {"acquisition", "collector", "recording_stats"} <= set(metadata)


@pytest.mark.slow
def test_a_second_independent_reader_agrees(
    flight: tuple[Path, Emulator, str], node_reader: list[str]
) -> None:
    path, _emulator, _summary = flight
    doc = read_with_node(node_reader, path)
    python_counts = {topic: len(msgs) for topic, msgs in read_messages(path).items()}
    assert doc["streamed"] == python_counts
    assert doc["viaIndex"] == python_counts
    channels = {
        c["topic"]: (c["schemaName"], c["schemaEncoding"], c["messageEncoding"])
        for c in cast(list[dict[str, str]], doc["channels"])
    }
    assert channels == EXPECTED_CHANNELS
    metadata = cast(dict[str, dict[str, Any]], doc["metadata"])
    assert metadata["acquisition"]["light"] == "dark"
    # Foxglove's channel rules accept every channel, and no JSON number changes in JavaScript
    assert_foxglove_reads_everything(read_as_foxglove(node_reader, path), python_counts)


@pytest.mark.slow
def test_inspect_reports_the_rates(flight: tuple[Path, Emulator, str]) -> None:
    path, _emulator, _summary = flight
    rates = {t["topic"]: t["rate_hz"] for t in inspect_json(path)["topics"]}
    assert 8 <= rates[topics.CAMERA_IMAGE] <= 12
    assert 90 <= rates["/stm32/range"] <= 110


@pytest.mark.slow
def test_inspect_of_a_clean_flight_shows_no_anomaly(flight: tuple[Path, Emulator, str]) -> None:
    """The flight ends with the emulator stopping mid-frame, then the recorder: the frame in
    flight and the link-loss lines after the last data are the end of the streams."""
    path, _emulator, summary = flight
    found = inspect_json(path)
    assert found["anomalies"] == {}, found["anomalies"]
    cut = found["stream_end"].get("camera frame: truncated", 0)
    assert cut <= 1, found["stream_end"]
    # the recorder's stop summary says the same: no anomaly, the cut frame is the stream's end
    assert "anomalies 0 (truncated 0," in summary, summary
    assert ("stream end: 1 frame cut" in summary) == (cut == 1), summary
    camera = [json.loads(d) for _t, d in read_messages(path)[topics.CAMERA_FRAME]]
    assert all(f["status"] == "ok" for f in camera[:-1])  # at most the last one was cut


@pytest.mark.slow
def test_kill_9_then_recover_keeps_everything_older_than_2_s(
    tmp_path: Path, node_reader: list[str]
) -> None:
    seed = (
        cast(int, np.random.SeedSequence().entropy) % 2**32
    )  # random moment, reproducible from the log
    kill_after_s = float(np.random.default_rng(seed).uniform(3.0, 6.0))
    emulator = start_emulator(tmp_path, "--seed", "5")
    recorder = start_recorder(emulator, tmp_path / "sessions", "--name", "killed")
    part = tmp_path / "sessions" / "killed.mcap.part"
    with flying(emulator, recorder):
        wait_until_recording(recorder, part)
        time.sleep(kill_after_s)
        recorder.send_signal(signal.SIGKILL)
        killed_wall_ns = time.time_ns()
        recorder.wait(30)
        assert emulator.stop() == 0, emulator.log_tail()
    assert part.exists() and not (tmp_path / "sessions" / "killed.mcap").exists()
    out = tmp_path / "recovered.mcap"
    proc = subprocess.run(
        [DRONET, "recover", str(part), "-o", str(out)],
        capture_output=True,
        text=True,
        timeout=120,
        check=False,
    )
    assert proc.returncode == 3, proc.stdout + proc.stderr  # the unfinished chunk is lost
    messages = read_messages(out)
    counts = {topic: len(found) for topic, found in messages.items()}
    assert_foxglove_reads_everything(read_as_foxglove(node_reader, out), counts)
    # The emulator's clock started before its ready line: a truth time older than
    # (kill - ready - 2 s) was sent more than 2 s before the kill.
    # Truth times count from the reset pulse, boot_ms (100 ms) after the process started.
    horizon_ns = killed_wall_ns - emulator.started_wall_ns - 2_000_000_000 - 200_000_000
    frames = pd.read_parquet(emulator.truth / "frames.parquet")
    old = frames[frames["latch_ns"] < horizon_ns]
    assert len(old) >= 5, (seed, kill_after_s)  # not vacuous
    missing = Counter(old["jpeg_crc32"].astype(np.int64).tolist()) - image_keys(messages)
    assert not missing, (seed, kill_after_s, len(old))
    samples = pd.read_parquet(emulator.truth / "samples.parquet")
    old_samples = samples[samples["true_ns"] < horizon_ns]
    for spec in LOG_BLOCKS:
        truth = truth_sample_keys(old_samples, spec.name)
        assert coverage(truth, sample_keys(messages, spec.name)) == 1.0, (seed, spec.name)


@pytest.mark.slow
def test_sigterm_finishes_the_file_cleanly(tmp_path: Path) -> None:
    emulator = start_emulator(tmp_path, "--time-scale", "4", "--seed", "2")
    recorder = start_recorder(emulator, tmp_path / "sessions", "--name", "term")
    with flying(emulator, recorder):
        wait_until_recording(recorder, tmp_path / "sessions" / "term.mcap.part")
        time.sleep(2)
        recorder.send_signal(signal.SIGTERM)
        _out, err = recorder.communicate(timeout=60)
        assert emulator.stop() == 0, emulator.log_tail()
    assert recorder.returncode == 0, err
    path = tmp_path / "sessions" / "term.mcap"
    assert len(read_messages(path)[topics.CAMERA_IMAGE]) > 5
    report_out = tmp_path / "again.mcap"
    assert not recover_file(path, report_out).lost_anything  # complete: nothing to salvage
    assert io.BytesIO(path.read_bytes()).read(8) == b"\x89MCAP0\r\n"


@pytest.mark.slow
def test_faults_order_b_wrap_reboot_drops_merges_reconnect(tmp_path: Path) -> None:
    """NINA order B, the 24-bit wrap, an STM32 reboot (epoch), lost, duplicated and reordered
    packets, dropped frames, merged frames (4-B final chunk), split writes, a TCP drop."""
    # simulated s: the recorder connects within ~3-8 s on a loaded box, the 24-bit log tick
    # wraps at 12 s, the NINA drops the client at 13 s, the STM32 reboots at 15 s, end at 18 s
    faults = [
        "nina_order=B",
        f"tick_start={LOG_TICK_MODULUS - 12_000 // 15}",
        "stm32_reboot_s=15",
        "radio_loss=0.01",
        "radio_dup=0.01",
        "radio_reorder=0.02",
        "camera_drop=0.05",
        "final_4b=0.03",
        "tcp_split=0.3",
        "tcp_close_s=13",
    ]
    emulator = start_emulator(
        tmp_path, "--seed", "11", *[a for f in faults for a in ("--fault", f)]
    )
    recorder = start_recorder(emulator, tmp_path / "sessions", "--name", "faults")
    with flying(emulator, recorder):
        wait_until_recording(recorder, tmp_path / "sessions" / "faults.mcap.part")
        time.sleep(max(0.0, 18 - (time.monotonic() - emulator.started_s)))
        _out, err = land(emulator, recorder)
    assert recorder.returncode == 0, err
    path = tmp_path / "sessions" / "faults.mcap"
    messages = read_messages(path)
    frames = pd.read_parquet(emulator.truth / "frames.parquet")
    truth_images = Counter(frames["jpeg_crc32"].astype(np.int64).tolist())
    images = image_keys(messages)
    assert not images - truth_images  # every image written is one the GAP8 encoded
    camera = [json.loads(d) for _t, d in messages[topics.CAMERA_FRAME]]
    # every frame whose footer arrived shows order B; only a frame the TCP drop cut before its
    # footer (truncated) has no order to show
    orders = Counter(f.get("nina_order") for f in camera)
    assert set(orders) <= {"B", None} and orders["B"] > 0, orders
    assert all(f["status"] == "truncated" for f in camera if "nina_order" not in f)
    # a merged frame (the victim of a dropped 4-B final chunk) is flagged, never an image
    bad = [f for f in camera if f["status"] != "ok"]
    assert {f["status"] for f in bad} <= {"undecodable", "truncated"}  # truncated: the TCP drop
    assert coverage(Counter(frames["tick"].tolist()), Counter(f["tick"] for f in camera)) >= 0.99
    assert coverage(truth_images, images) >= 0.99 * (1 - len(bad) / len(frames))
    with path.open("rb") as stream:
        stats = {m.name: m.metadata for m in make_reader(stream).iter_metadata()}["recording_stats"]
    assert int(stats["gaps"]) > 0 and int(stats["order_b"]) == orders["B"]
    assert int(stats["merged"]) == sum(f["status"] == "undecodable" for f in bad)
    assert int(stats["camera_connects"]) >= 2  # reconnected after the NINA dropped it
    # the log tick: unwrapped across the wrap, a new epoch after the reboot
    samples = [json.loads(d) for _t, d in messages["/stm32/range"]]
    epochs = sorted({s["epoch"] for s in samples})
    assert epochs == [0, 1], epochs
    first = [s for s in samples if s["epoch"] == 0]
    ticks = [s["tick"] for s in first]
    assert all(b >= a - 64 for a, b in itertools.pairwise(ticks))  # late packets only
    assert max(ticks) > LOG_TICK_MODULUS > ticks[0]
    assert all(s["tick"] % LOG_TICK_MODULUS == s["tick_raw"] for s in samples)
    # raw tick 0: the wrap's own tick in epoch 0, and what the rebooted STM32 logs before its
    # sync pulse, which belongs to the boot that sent it (epoch 1), never to epoch 0
    zeros = Counter((s["epoch"], s["tick"]) for s in samples if s["tick_raw"] == 0)
    assert set(zeros) <= {(0, LOG_TICK_MODULUS), (1, 0)} and zeros[(1, 0)] > 10, zeros
    truth = pd.read_parquet(emulator.truth / "samples.parquet")
    truth_range = truth[truth["range.front"].notna()]
    assert coverage(truth_sample_keys(truth_range, "range"), sample_keys(messages, "range")) >= 0.98
    logs = [Log.FromString(d).message for _t, d in messages[topics.COLLECTOR_LOG]]
    assert any(m.startswith("epoch: STM32") for m in logs), logs
