"""End to end on Bitcraze's CPX stream: ``emulate`` and ``record --camera-protocol cpx``.

Judged against the emulator's truth by JPEG CRC: every intact frame is kept, none damaged passes.
"""

from __future__ import annotations

import json
import subprocess
import time
import zlib
from pathlib import Path

import pandas as pd
import pytest
from foxglove_schemas_protobuf.CompressedImage_pb2 import CompressedImage
from mcap.reader import NonSeekingReader, make_reader

from schemas import topics
from tests.collector.conftest import (
    DRONET,
    Emulator,
    assert_foxglove_reads_everything,
    flying,
    inspect_json,
    land,
    read_as_foxglove,
    start_emulator,
    start_recorder,
    wait_until_recording,
)
from tests.collector.test_mcap_io import EXPECTED_CHANNELS

pytestmark = pytest.mark.slow
FLIGHT_S = 15
IN_FLIGHT_NS = 500_000_000  # frames the emulator finished sending this close to its stop
CPX = ("--camera-protocol", "cpx")


def _messages(path: Path) -> dict[str, list[bytes]]:
    found: dict[str, list[bytes]] = {}
    with path.open("rb") as stream:
        for _s, channel, message in NonSeekingReader(stream, validate_crcs=True).iter_messages():
            found.setdefault(channel.topic, []).append(message.data)
    return found


def _fly(tmp: Path, *faults: str) -> tuple[Path, Emulator]:
    emulator = start_emulator(tmp, "--seed", "4", "--start-on-connect", *CPX, *faults)
    recorder = start_recorder(emulator, tmp / "sessions", "--name", "cpx", *CPX)
    with flying(emulator, recorder):
        wait_until_recording(recorder, tmp / "sessions" / "cpx.mcap.part")
        time.sleep(FLIGHT_S)
        _out, err = land(emulator, recorder)
    assert recorder.returncode == 0, err
    return tmp / "sessions" / "cpx.mcap", emulator


def _image_crcs(messages: dict[str, list[bytes]]) -> list[int]:
    return [zlib.crc32(CompressedImage.FromString(d).data) for d in messages[topics.CAMERA_IMAGE]]


@pytest.fixture(scope="module")
def clean(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Emulator]:
    return _fly(tmp_path_factory.mktemp("cpx-clean"))


def test_every_intact_frame_is_kept_and_nothing_else(clean: tuple[Path, Emulator]) -> None:
    path, emulator = clean
    messages = _messages(path)
    truth = pd.read_parquet(emulator.truth / "frames.parquet")
    assert len(truth) >= (FLIGHT_S - 3) * 10
    kept = _image_crcs(messages)
    assert set(kept) <= set(truth["jpeg_crc32"])  # every image one the emulator sent intact
    missing = truth[~truth["jpeg_crc32"].isin(kept)]
    end_ns = int(truth["latch_ns"].max())
    assert (missing["latch_ns"] >= end_ns - IN_FLIGHT_NS).all(), missing[["seq", "latch_ns"]]
    frames = [json.loads(d) for d in messages[topics.CAMERA_FRAME]]
    assert all("tick" not in f for f in frames)  # a CPX frame has no tick
    assert all(f["status"] == "ok" for f in frames[:-1])


def test_the_same_topics_as_a_pulp_recording_and_foxglove_reads_them(
    clean: tuple[Path, Emulator], node_reader: list[str]
) -> None:
    path, _emulator = clean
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
        metadata = {m.name: dict(m.metadata) for m in reader.iter_metadata()}
    assert channels == EXPECTED_CHANNELS
    assert metadata["collector"]["camera_stream"] == "cpx"
    counts = {topic: len(found) for topic, found in _messages(path).items()}
    assert_foxglove_reads_everything(read_as_foxglove(node_reader, path), counts)
    found = inspect_json(path)
    assert found["anomalies"] == {}, found["anomalies"]


def test_cut_shifted_and_reconnected_frames_never_pass_as_intact(tmp_path: Path) -> None:
    path, emulator = _fly(
        tmp_path,
        "--fault",
        "cpx_buffer_bytes=4150",  # about one frame in three is cut, the next one shifted
        "--fault",
        "cpx_lost_empty=1",
        "--fault",
        "tcp_close_s=6",  # the NINA drops the client mid-frame; the recorder reconnects
    )
    messages = _messages(path)
    truth = pd.read_parquet(emulator.truth / "frames.parquet")
    injected = json.loads((emulator.truth / "faults.json").read_text())
    assert injected.get("frames_cpx_buffer_full", 0) >= 5, injected
    kept = _image_crcs(messages)
    assert set(kept) <= set(truth["jpeg_crc32"])
    missing = truth[~truth["jpeg_crc32"].isin(kept)]
    end_ns = int(truth["latch_ns"].max())
    assert (missing["latch_ns"] >= end_ns - IN_FLIGHT_NS).all(), missing[["seq", "latch_ns"]]
    statuses = [json.loads(d)["status"] for d in messages[topics.CAMERA_FRAME]]
    damaged = injected["frames_cpx_buffer_full"] + injected.get("frames_cpx_shifted", 0)
    assert statuses.count("truncated") + statuses.count("undecodable") >= damaged
    assert int(metadata_stats(path)["camera_connects"]) == 2


def metadata_stats(path: Path) -> dict[str, str]:
    with path.open("rb") as stream:
        reader = make_reader(stream)
        return next(dict(m.metadata) for m in reader.iter_metadata() if m.name == "recording_stats")


def test_a_bad_camera_protocol_is_one_line_and_exit_2(tmp_path: Path) -> None:
    proc = subprocess.run(
        [DRONET, "record", "--camera-protocol", "wifi", "--out", str(tmp_path / "out")],
        capture_output=True,
        text=True,
        timeout=120,
        check=False,
    )
    assert proc.returncode == 2
    assert "bad --camera-protocol 'wifi'" in proc.stderr and proc.stderr.count("\n") == 1
    assert not (tmp_path / "out").exists()
