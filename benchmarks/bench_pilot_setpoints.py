"""Setpoints on the wire: how steady the pilot loop's 100 Hz is, and what it costs the recorder.

For each time scale K the emulator (above 1x the benchmarks' replay emulator, which renders its
pictures once) and the real recorder run as processes; a UDP relay in
front of the emulator stamps every datagram the recorder's cflib sends (the wire, as the drone's
radio would see it). The recorder flies ``--pilot autopilot`` for ``WALL_S`` wall seconds after
it starts writing; the hover setpoints' intervals are reported against the nominal 10 ms / K.
Same run, same K, baseline: the recorder without a pilot; both are judged on the emulator's
truth (frames and log samples kept) and the recorder process's CPU per simulated second.

    .venv/bin/python benchmarks/bench_pilot_setpoints.py [--quick]
"""

from __future__ import annotations

import dataclasses
import json
import os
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

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from dronet_collect.flights import (
    EmulatorProcess,
    start_emulator,
    start_recorder,
    stop_process,
    wait_until_recording,
)
from tests.collector.pilot.udp_capture import UdpCapture

REPLAY = Path(__file__).with_name("_replay_emulate.py")
WALL_S = 20.0
SCALES = (1, 4)
MODULUS = 1 << 24
TICKS_PER_S = os.sysconf("SC_CLK_TCK")


def _cpu_s(pid: int) -> float:
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / TICKS_PER_S  # utime + stime


def _kept(truth: Path, mcap: Path) -> tuple[float, float]:
    frames = pd.read_parquet(truth / "frames.parquet")
    samples = pd.read_parquet(truth / "samples.parquet")
    images: Counter[int] = Counter()
    got: Counter[tuple[int, float]] = Counter()
    with mcap.open("rb") as stream:
        for _s, channel, message in make_reader(stream).iter_messages():
            if channel.topic == "/camera/image":
                images[zlib.crc32(CompressedImage.FromString(message.data).data)] += 1
            elif channel.topic == "/stm32/range":
                body = json.loads(message.data)
                got[(body["tick_raw"], round(float(body["range"]["front"]), 3))] += 1
    truth_images = Counter(frames["jpeg_crc32"].astype(np.int64).tolist())
    rows = samples[samples["range.front"].notna()]
    truth_samples = Counter(
        zip(
            (rows["tick"].to_numpy(np.int64) % MODULUS).tolist(),
            np.round(rows["range.front"].to_numpy(float), 3).tolist(),
            strict=True,
        )
    )
    return (
        sum((truth_images & images).values()) / max(1, len(frames)),
        sum((truth_samples & got).values()) / max(1, len(rows)),
    )


def _run(scale: int, pilot: bool, tmp: Path, wall_s: float) -> dict[str, float]:
    tag = f"s{scale}{'p' if pilot else 'n'}"
    # above 1x the replay emulator (pictures rendered once): the recorder is measured, not
    # the renderer, which alone cannot keep 4x on a shared 2-core box
    program = [sys.executable, str(REPLAY)] if scale > 1 else None
    os.environ["BENCH_REPLAY_PRECOMPUTE_WALL_S"] = f"{wall_s + 20.0:g}"
    emulator = start_emulator(
        ["--time-scale", str(scale), "--seed", "1", "--scenario", "corridor-straight"],
        tmp / f"truth-{tag}",
        tmp / f"emulator-{tag}.log",
        program=program,
    )
    port = int(emulator.radio_uri.rsplit(":", 1)[1])
    relay = UdpCapture(("127.0.0.1", port))
    through: EmulatorProcess = dataclasses.replace(emulator, radio_uri=relay.uri)
    out = tmp / tag
    args = ["--name", "b", "--meta", f"emulator.time_scale={scale}"]
    if pilot:
        args += ["--pilot", "autopilot"]
    recorder = start_recorder(through, out, args, tmp / f"recorder-{tag}.log")
    try:
        wait_until_recording(recorder, out / "b.mcap.part")
        cpu0, t0 = _cpu_s(recorder.pid), time.monotonic()
        time.sleep(wall_s)
        cpu1, t1 = _cpu_s(recorder.pid), time.monotonic()
    finally:
        emulator.stop(120)  # first, so every packet it sent reached the recorder (its truth)
        time.sleep(0.3)
        stop_process(recorder, 120)
        relay.close()
    commands = relay.commands()
    hover = np.array([c.t_ns for c in commands if c.kind == "hover"], dtype=np.int64)
    intervals_ms = np.diff(hover) / 1e6 if hover.size > 1 else np.zeros(0)
    frames_kept, samples_kept = _kept(emulator.truth, out / "b.mcap")
    return {
        "setpoints": float(hover.size),
        "p50_ms": float(np.percentile(intervals_ms, 50)) if intervals_ms.size else float("nan"),
        "p99_ms": float(np.percentile(intervals_ms, 99)) if intervals_ms.size else float("nan"),
        "max_ms": float(intervals_ms.max()) if intervals_ms.size else float("nan"),
        "cpu_per_sim_s": (cpu1 - cpu0) / ((t1 - t0) * scale),
        "frames_kept": frames_kept,
        "samples_kept": samples_kept,
    }


def main(quick: bool) -> None:
    wall_s = 4.0 if quick else WALL_S
    load0 = os.getloadavg()[0]
    with tempfile.TemporaryDirectory() as tmp:
        results = {
            (scale, pilot): _run(scale, pilot, Path(tmp), wall_s)
            for scale in SCALES
            for pilot in (True, False)
        }
    print(
        f"{wall_s:g} wall s per run after the recording starts; corridor-straight; "
        f"{os.cpu_count()} cores; load average {load0:.1f} -> {os.getloadavg()[0]:.1f}"
    )
    print("hover setpoints on the wire (a UDP relay before the emulator), --pilot autopilot")
    head = f"{'time scale':>10} {'nominal ms':>10} {'sent':>6} {'p50 ms':>8} {'p99 ms':>8}"
    print(f"{head} {'max ms':>8}")
    for scale in SCALES:
        r = results[(scale, True)]
        print(
            f"{scale:>10} {10 / scale:>10.2f} {r['setpoints']:>6.0f} {r['p50_ms']:>8.2f} "
            f"{r['p99_ms']:>8.2f} {r['max_ms']:>8.2f}"
        )
    print("recorder with the pilot loop against without it (same run)")
    print(
        f"{'time scale':>10} {'pilot':>6} {'frames kept':>12} {'samples kept':>13} "
        f"{'recorder CPU s / sim s':>23}"
    )
    for (scale, pilot), r in results.items():
        print(
            f"{scale:>10} {'yes' if pilot else 'no':>6} {100 * r['frames_kept']:>11.2f}% "
            f"{100 * r['samples_kept']:>12.2f}% {r['cpu_per_sim_s']:>23.3f}"
        )


if __name__ == "__main__":
    main("--quick" in sys.argv[1:])
