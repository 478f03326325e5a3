"""Shared by the benchmarks: real emulated flights (``dronet-collect emulate`` + ``record``
processes on loopback, ephemeral ports), the recording compared against the emulator's truth,
CPU time of a process from /proc, and result files.

Not a benchmark itself (run_all.py runs ``bench_*.py`` only).
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
import zlib
from collections import Counter
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pyarrow.parquet as pq
from foxglove_schemas_protobuf.CompressedImage_pb2 import CompressedImage
from mcap.reader import make_reader

from dronet_collect import flights as emulated
from schemas import topics

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "benchmarks" / "results"
CACHE = ROOT / "benchmarks" / "cache"  # gitignored: generated recordings, built datasets
DRONET = str(Path(sys.executable).with_name("dronet-collect"))
REPLAY_EMULATE = ROOT / "benchmarks" / "_replay_emulate.py"
CLK_TCK = os.sysconf("SC_CLK_TCK")
PAPER_FPS = 10.0  # PULP-Dronet v3: camera frames per second
PAPER_SAMPLE_HZ = 100.0  # PULP-Dronet v3: state log rate


def cpu_seconds(pid: int) -> float:
    """User + system CPU seconds of a live process (all its threads), from /proc/PID/stat."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / CLK_TCK  # utime, stime (fields 14, 15)


@dataclass
class Flight:
    """One emulator process and one recorder process connected to it."""

    emulator: subprocess.Popen[str]
    recorder: subprocess.Popen[str]
    mcap: Path
    truth: Path


def start_flight(
    out: Path,
    name: str,
    emulate_args: list[str],
    record_args: list[str],
    *,
    replay: bool = False,
) -> Flight:
    """Start ``emulate`` (ephemeral ports, truth under ``out``) and ``record`` into ``out``;
    return once the recorder has both links up (its ``.mcap.part`` exists). ``replay``: the
    emulator of ``_replay_emulate.py`` (pictures rendered once, then reused)."""
    out.mkdir(parents=True, exist_ok=True)
    program = [sys.executable, str(REPLAY_EMULATE)] if replay else None
    emulator = emulated.start_emulator(
        emulate_args, out / f"{name}.truth", out / f"{name}.emulator.log", program=program
    )
    recorder_log = out / f"{name}.recorder.log"
    recorder = emulated.start_recorder(emulator, out, ["--name", name, *record_args], recorder_log)
    try:
        emulated.wait_until_recording(recorder, out / f"{name}.mcap.part")
    except emulated.EmulatedFlightError as error:
        emulated.kill_all(emulator.proc, recorder)
        raise RuntimeError(f"{error}: {recorder_log.read_text()[-1000:]}") from None
    return Flight(emulator.proc, recorder, out / f"{name}.mcap", emulator.truth)


def stop_flight(flight: Flight, grace_s: float = 2.0) -> None:
    """SIGINT the emulator (it writes its truth), give the recorder ``grace_s`` to drain its
    sockets, then SIGINT the recorder (it finishes the MCAP). Kills what does not exit."""
    codes = [emulated.stop_process(flight.emulator, 60.0)]
    time.sleep(grace_s)
    codes.append(emulated.stop_process(flight.recorder, 120.0))
    for name, code in zip(("emulator", "recorder"), codes, strict=True):
        if code != 0:
            log = flight.mcap.with_name(f"{flight.mcap.stem}.{name}.log")
            raise RuntimeError(f"{name} exited with {code}: {log.read_text()[-1000:]}")


@dataclass(frozen=True)
class Comparison:
    """The recording against the emulator's truth (what it sent)."""

    frames_sent: int
    frames_kept: int  # sent frames whose exact JPEG (CRC-32) is in /camera/image
    samples_sent: int
    samples_kept: int  # sent LOGDATA packets whose (tick & 0xFFFFFF) is in a log-block topic
    sim_span_s: float  # simulated time between the first and the last frame sent

    @property
    def all_kept(self) -> bool:
        return self.frames_kept == self.frames_sent and self.samples_kept == self.samples_sent


def compare(flight: Flight) -> Comparison:
    frames = pq.read_table(flight.truth / "frames.parquet", columns=["jpeg_crc32", "exposure_ns"])
    samples = pq.read_table(flight.truth / "samples.parquet", columns=["tick"])
    crcs: Counter[int] = Counter()
    ticks: Counter[int] = Counter()
    with flight.mcap.open("rb") as stream:
        reader = make_reader(stream)
        for _, channel, message in reader.iter_messages():
            if channel.topic == topics.CAMERA_IMAGE:
                image = CompressedImage()
                image.ParseFromString(message.data)
                crcs[zlib.crc32(image.data)] += 1
            elif (
                channel.topic.startswith(topics.STM32_PREFIX) and channel.topic != topics.STM32_POSE
            ):
                ticks[int(json.loads(message.data)["tick_raw"])] += 1
    sent_crcs = Counter(int(c) for c in frames.column("jpeg_crc32").to_pylist())
    sent_ticks = Counter(int(t) & 0xFFFFFF for t in samples.column("tick").to_pylist())
    exposure = frames.column("exposure_ns").to_pylist()
    return Comparison(
        frames_sent=frames.num_rows,
        frames_kept=sum((sent_crcs & crcs).values()),
        samples_sent=samples.num_rows,
        samples_kept=sum((sent_ticks & ticks).values()),
        sim_span_s=(max(exposure) - min(exposure)) / 1e9 if exposure else 0.0,
    )


def write_result(name: str, data: dict[str, Any]) -> Path:
    """``benchmarks/results/<name>.json`` (atomically)."""
    RESULTS.mkdir(parents=True, exist_ok=True)
    path = RESULTS / f"{name}.json"
    tmp = path.with_name(path.name + ".part")
    tmp.write_text(json.dumps(data, indent=2) + "\n")
    tmp.replace(path)
    return path
