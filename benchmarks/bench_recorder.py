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
import tempfile
import time
import zlib
from collections import Counter
from pathlib import Path

import numpy as np
import pandas as pd
from foxglove_schemas_protobuf.CompressedImage_pb2 import CompressedImage
from mcap.reader import make_reader

from dronet_collect.flights import (
    start_emulator,
    start_recorder,
    stop_process,
    wait_until_recording,
)

WALL_S = 6.0
SCALES = (1, 2, 4)
MODULUS = 1 << 24


def _run(scale: int, tmp: Path) -> dict[str, float]:
    out = tmp / f"s{scale}"
    emulator = start_emulator(
        ["--time-scale", str(scale), "--seed", "1"], tmp / f"truth{scale}", tmp / f"e{scale}.log"
    )
    truth = emulator.truth
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    recorder = start_recorder(
        emulator, out, ["--name", "b", "--meta", f"emulator.time_scale={scale}"], tmp / "r.log"
    )
    wait_until_recording(recorder, out / "b.mcap.part")
    time.sleep(WALL_S)
    emulator.stop(120)
    time.sleep(0.3)
    stop_process(recorder, 120)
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
