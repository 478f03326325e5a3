"""The recorder end to end: how much of what the emulator sent lands in the MCAP, how fast.

For each time scale K the real emulator and the real recorder run as processes (cflib over UDP,
TCP camera, the online matcher on); after the recorder's ``.part`` file appears, the flight goes
on for ``WALL_S`` seconds (K × that in simulated time), then both are stopped with SIGINT. The
emulator's truth files are the baseline: the fraction of its frames (by JPEG CRC) and log
samples (by tick and value) found in the file, and the recorder's CPU seconds per simulated
second.

    .venv/bin/python benchmarks/bench_recorder.py
"""

from __future__ import annotations

import json
import os
import resource
import signal
import subprocess
import sys
import tempfile
import time
import zlib
from collections import Counter
from pathlib import Path

import numpy as np
import pandas as pd
from foxglove_schemas_protobuf.CompressedImage_pb2 import CompressedImage
from mcap.reader import make_reader

DRONET = str(Path(sys.executable).with_name("dronet-collect"))
WALL_S = 6.0
SCALES = (1, 2, 4)
MODULUS = 1 << 24


def _run(scale: int, tmp: Path) -> dict[str, float]:
    truth = tmp / f"truth{scale}"
    emulator = subprocess.Popen(
        [
            DRONET,
            "emulate",
            "--radio-port",
            "0",
            "--camera-port",
            "0",
            "--time-scale",
            str(scale),
            "--truth",
            str(truth),
            "--seed",
            "1",
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.DEVNULL,
        text=True,
    )
    assert emulator.stdout is not None
    fields = dict(p.split("=", 1) for p in emulator.stdout.readline().split()[2:])
    out = tmp / f"s{scale}"
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    recorder = subprocess.Popen(
        [
            DRONET,
            "record",
            "--radio",
            fields["radio"],
            "--camera",
            fields["camera"],
            "--out",
            str(out),
            "--name",
            "b",
            "--meta",
            f"emulator.time_scale={scale}",
        ],
        stdout=subprocess.DEVNULL,
    )
    while not (out / "b.mcap.part").exists():
        if recorder.poll() is not None:
            emulator.kill()
            raise SystemExit(f"the recorder exited with {recorder.returncode}")
        time.sleep(0.05)
    time.sleep(WALL_S)
    emulator.send_signal(signal.SIGINT)
    emulator.wait(120)
    time.sleep(0.3)
    recorder.send_signal(signal.SIGINT)
    recorder.wait(120)
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu_s = (after.ru_utime + after.ru_stime) - (before.ru_utime + before.ru_stime)  # both
    frames = pd.read_parquet(truth / "frames.parquet")
    samples = pd.read_parquet(truth / "samples.parquet")
    images: Counter[int] = Counter()
    got_samples: Counter[tuple[int, float]] = Counter()
    with (out / "b.mcap").open("rb") as stream:
        for _s, channel, message in make_reader(stream).iter_messages():
            if channel.topic == "/camera/image":
                images[zlib.crc32(CompressedImage.FromString(message.data).data)] += 1
            elif channel.topic == "/stm32/range":
                body = json.loads(message.data)
                got_samples[(body["tick_raw"], round(float(body["range"]["front"]), 3))] += 1
    truth_images = Counter(frames["jpeg_crc32"].astype(np.int64).tolist())
    rows = samples[samples["range.front"].notna()]
    truth_samples = Counter(
        zip(
            (rows["tick"].to_numpy(np.int64) % MODULUS).tolist(),
            np.round(rows["range.front"].to_numpy(float), 3).tolist(),
            strict=True,
        )
    )
    sim_s = WALL_S * scale
    return {
        "frames": len(frames),
        "frames_kept": sum((truth_images & images).values()) / max(1, len(frames)),
        "samples": len(rows),
        "samples_kept": sum((truth_samples & got_samples).values()) / max(1, len(rows)),
        "cpu_s_per_sim_s": cpu_s / sim_s,  # emulator + recorder processes together
    }


def main() -> None:
    with tempfile.TemporaryDirectory() as tmp:
        results = {scale: _run(scale, Path(tmp)) for scale in SCALES}
    print(
        f"{WALL_S:g} s of wall clock per run; 2 processes (emulator + recorder), "
        f"{os.cpu_count()} cores"
    )
    print(
        f"{'time scale':>10} {'frames':>7} {'kept':>7} {'range samples':>14} {'kept':>7} "
        f"{'CPU s / sim s':>14}"
    )
    for scale, r in results.items():
        print(
            f"{scale:>10} {r['frames']:>7.0f} {100 * r['frames_kept']:>6.2f}% "
            f"{r['samples']:>14.0f} {100 * r['samples_kept']:>6.2f}% {r['cpu_s_per_sim_s']:>14.3f}"
        )


if __name__ == "__main__":
    main()
