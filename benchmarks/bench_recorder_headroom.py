"""Recorder headroom: the highest emulator ``--time-scale`` at which ``dronet-collect record``
keeps 100 % of the frames and log samples for 30 s (wall), as a multiple of the paper's rates
(10 frame/s, 100 samples/s per state block; target >= 20x, i.e. 200 frame/s and 2 000
samples/s), and the recorder's CPU share at 1x.

Real processes on loopback: ``emulate --time-scale K`` (ephemeral ports, ``--truth``) and
``record``. The window starts when the recorder's ``.mcap.part`` appears (both links up) and
lasts ``--wall-s`` (30) wall s, i.e. 30·K simulated s (the replay emulator computes the flight
and ToF of that span before it listens: its own CPU would else be the limit); then the emulator
is stopped (it writes what it sent), the recorder gets 2 s to drain its sockets and is stopped.
"Kept" = every JPEG the emulator sent is in ``/camera/image`` byte for byte (CRC-32) and every
LOGDATA packet it sent is in a log-block topic (by 24-bit tick). Baseline, same run: what the
emulator delivered (its own limit at high K on this machine, reported beside each scale). CPU
share: /proc utime+stime of the recorder process (all threads) over a 15 s window at 1x, in %
of one core; and at every scale the recorder's CPU seconds per simulated second (the figure
that moves least with the machine's load: a loaded box stretches wall time, not the work per
sample).

    .venv/bin/python benchmarks/bench_recorder_headroom.py                 # full (~6 min)
    .venv/bin/python benchmarks/bench_recorder_headroom.py --quick         # smoke: 2 short runs
    .venv/bin/python benchmarks/bench_recorder_headroom.py --scales 10     # 1x and 10x only
    .venv/bin/python benchmarks/bench_recorder_headroom.py --wall-s 10     # 10 wall s per scale
    .venv/bin/python benchmarks/bench_recorder_headroom.py --wall-s 0      # 30 simulated s
"""

from __future__ import annotations

import argparse
import os
import shutil
import sys
import tempfile
import time
from dataclasses import asdict
from pathlib import Path
from typing import Any

from _flights import (
    PAPER_FPS,
    PAPER_SAMPLE_HZ,
    compare,
    cpu_seconds,
    start_flight,
    stop_flight,
    write_result,
)

TARGET_X = 20.0
SCENARIO = "u-turn"  # the emulator default: a corridor, a 180° turn, back
SCALES = (5, 10, 20, 30, 40)
WALL_S = 30.0  # the "keeps 100 % ... for 30 s": each scale is held 30 wall seconds


def fly(
    tmp: Path, scale: float, sim_s: float, name: str, *, replay: bool, wall_s: float | None = None
) -> dict[str, Any]:
    emulate = ["--time-scale", f"{scale:g}", "--scenario", SCENARIO]
    record = ["--meta", f"emulator.time_scale={scale:g}"]
    flight = start_flight(tmp, name, emulate, record, replay=replay)
    if wall_s is None:
        wall_s = sim_s / scale
    cpu0_rec, cpu0_emu = cpu_seconds(flight.recorder.pid), cpu_seconds(flight.emulator.pid)
    t0 = time.perf_counter()
    time.sleep(wall_s)
    cpu_rec = cpu_seconds(flight.recorder.pid) - cpu0_rec
    cpu_emu = cpu_seconds(flight.emulator.pid) - cpu0_emu
    elapsed = time.perf_counter() - t0
    stop_flight(flight)
    result = compare(flight)
    return {
        "time_scale": scale,
        "source": "replay" if replay else "emulate",
        "window_wall_s": elapsed,
        **asdict(result),
        "all_kept": result.all_kept,
        "emulator_delivered": result.frames_sent / elapsed / (PAPER_FPS * scale),
        "frames_per_s": result.frames_sent / elapsed,
        "samples_per_s": result.samples_sent / elapsed,
        "recorder_cpu_pct": 100 * cpu_rec / elapsed,
        # per simulated second actually flown (an emulator behind its schedule flies fewer)
        "recorder_cpu_s_per_sim_s": cpu_rec / (result.sim_span_s or elapsed * scale),
        "emulator_cpu_pct": 100 * cpu_emu / elapsed,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="smoke run: 3 s windows, 2 scales")
    parser.add_argument("--sim-s", type=float, default=30.0, help="simulated s per scale")
    parser.add_argument("--cpu-s", type=float, default=15.0, help="wall s of the 1x CPU window")
    parser.add_argument(
        "--wall-s",
        type=float,
        default=WALL_S,
        help=f"hold each scale for this many wall s (default {WALL_S:g}); 0: --sim-s simulated "
        "s instead (at 20x, 30 simulated s are 1.5 wall s, right after the recorder's start-up)",
    )
    parser.add_argument(
        "--scales",
        type=int,
        nargs="+",
        help=f"time-scales to fly (default {' '.join(map(str, SCALES))})",
    )
    args = parser.parse_args()
    scales: tuple[int, ...] = tuple(args.scales) if args.scales else SCALES
    sim_s, cpu_s = args.sim_s, args.cpu_s
    wall_s: float | None = args.wall_s or None
    if args.quick:
        sim_s, cpu_s, scales, wall_s = 3.0, 2.0, (10, 20), None
    # the replay emulator computes the flight and ToF of the whole window before it listens
    os.environ["BENCH_REPLAY_PRECOMPUTE_WALL_S"] = f"{(wall_s or 0.0) + 15.0:g}"
    tmp = Path(tempfile.mkdtemp(prefix="bench-headroom-"))
    try:
        one_x = fly(tmp, 1.0, cpu_s, "x1", replay=False)
        runs: list[dict[str, Any]] = []
        for scale in scales:
            try:
                runs.append(fly(tmp, float(scale), sim_s, f"x{scale}", replay=True, wall_s=wall_s))
            except RuntimeError as err:  # the links never came up, or a process failed
                runs.append({"time_scale": float(scale), "source": "replay", "error": str(err)})
                print(f"time-scale {scale}: {err}", file=sys.stderr)
                break
            if not runs[-1]["all_kept"]:
                break
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    passed = [r for r in runs if r.get("all_kept")]
    best = max((r["time_scale"] for r in passed), default=0.0)
    window = f"{wall_s:g} wall s" if wall_s else f"{sim_s:g} simulated s"
    print(
        f"## Recorder headroom: {window} per time-scale, {SCENARIO!r}; "
        f"paper rates {PAPER_FPS:g} frame/s, {PAPER_SAMPLE_HZ:g} samples/s per 100 Hz block"
    )
    print()
    print(
        "| time-scale | frames kept | samples kept | source rate / nominal (baseline) "
        "| frame/s | samples/s (3 blocks) | recorder CPU | recorder CPU s / sim s "
        "| emulator CPU |"
    )
    print("|---:|---:|---:|---:|---:|---:|---:|---:|---:|")
    for r in [one_x, *runs]:
        if "error" in r:
            print(
                f"| {r['time_scale']:g}x | links did not come up: {r['error'][:60]} | | | | | | | |"
            )
            continue
        print(
            f"| {r['time_scale']:g}x | {r['frames_kept']}/{r['frames_sent']} "
            f"| {r['samples_kept']}/{r['samples_sent']} | {r['emulator_delivered']:.0%} "
            f"| {r['frames_per_s']:.0f} | {r['samples_per_s']:.0f} "
            f"| {r['recorder_cpu_pct']:.0f} % | {r['recorder_cpu_s_per_sim_s']:.3f} "
            f"| {r['emulator_cpu_pct']:.0f} % |"
        )
    print()
    limit = "" if len(passed) < len(runs) else " (every scale tried passed: a lower bound)"
    emu_bound = [r for r in passed if r["emulator_delivered"] < 0.95]
    if emu_bound:
        limit += (
            f"; from {min(r['time_scale'] for r in emu_bound):g}x the emulator itself delivered "
            "< 95 % of the nominal frame rate (machine-bound), so the recorder kept everything sent"
        )
    print("| figure | value | target | ratio |")
    print("|---|---:|---:|---:|")
    print(
        f"| highest time-scale with 100 % kept | {best:g}x{limit} | >= {TARGET_X:g}x "
        f"| {best / TARGET_X:.1f}x |"
    )
    print(
        f"| recorder CPU at 1x ({cpu_s:g} s window) | {one_x['recorder_cpu_pct']:.1f} % of one "
        f"core | | |"
    )
    if args.quick or args.scales or args.wall_s != WALL_S:
        return  # a smoke run or a partial one leaves the last real results alone
    write_result(
        "recorder_headroom",
        {
            "wall_s": wall_s,
            "sim_s": sim_s,
            "cpu_window_s": cpu_s,
            "one_x": one_x,
            "runs": runs,
            "best_x": best,
        },
    )


if __name__ == "__main__":
    main()
