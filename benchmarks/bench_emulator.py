"""Benchmark the emulator's pure core on one core: render+encode frames/s, log samples/s, and the
real-time factor of a whole simulated flight (world + ToF + camera at 10 frame/s + JPEG + the
three default log blocks). CPU time (``time.process_time_ns``), so a busy machine inflates the
figures less than wall time would.

    .venv/bin/python benchmarks/bench_emulator.py [--scenario u-turn] [--seconds 20]
"""

from __future__ import annotations

import argparse
import time

from firmware_stubs.crtp import Stm32
from firmware_stubs.drone import Drone
from firmware_stubs.faults import Faults
from firmware_stubs.gap8 import Gap8, Gap8Config
from firmware_stubs.jpeg import encode_gap8
from schemas.wire import LOG_BLOCKS, LOG_TOC, LOG_TYPE_IDS

STEP_NS = 1_000_000  # advance simulated time 1 ms at a time, as a busy event loop would


def _start_blocks(stm32: Stm32) -> None:
    ids = {v.full_name: i for i, v in enumerate(LOG_TOC)}
    for block_id, spec in enumerate(LOG_BLOCKS, start=1):
        body = bytearray([6, block_id])
        for name in spec.variables:
            t = LOG_TYPE_IDS[LOG_TOC[ids[name]].log_type]
            body += bytes([t | t << 4]) + ids[name].to_bytes(2, "little")
        stm32.handle(b"\x5d" + bytes(body), ("127.0.0.1", 1), 0, 0)
        stm32.handle(bytes([0x5D, 3, block_id, spec.period_ms // 10]), ("127.0.0.1", 1), 0, 0)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenario", default="u-turn")
    parser.add_argument("--seconds", type=float, default=20.0, help="simulated seconds")
    args = parser.parse_args()

    drone = Drone(args.scenario, 0, Faults())
    gap8 = Gap8(drone, Gap8Config())
    stm32 = Stm32(drone)
    _start_blocks(stm32)
    sim_ns = int(args.seconds * 1e9)
    frames = samples = 0
    t0 = time.process_time_ns()
    for t in range(0, sim_ns, STEP_NS):
        frames += sum(1 for w in gap8.pop_due(t) if w.truth is not None)
        samples += len(stm32.due_log_packets(t))
    whole_s = (time.process_time_ns() - t0) * 1e-9

    # render + encode alone, at poses of the flight just flown
    n = 100
    t0 = time.process_time_ns()
    for k in range(n):
        t_ns = k * 100_000_000
        capture = drone.camera.capture(drone.pose_at(t_ns), t_ns, 10_000 + k)
        encode_gap8(capture.image)
    render_s = (time.process_time_ns() - t0) * 1e-9

    # log sampling alone (the world is already stepped)
    stm32_only = Stm32(drone)
    _start_blocks(stm32_only)
    t0 = time.process_time_ns()
    n_samples = len(stm32_only.due_log_packets(sim_ns))
    log_s = (time.process_time_ns() - t0) * 1e-9

    print(f"scenario {args.scenario}, {args.seconds:g} simulated s")
    print(f"render+encode      {n / render_s:8.1f} frames/s  ({render_s / n * 1e3:.2f} ms/frame)")
    print(f"log sampling       {n_samples / log_s:8.0f} samples/s")
    print(
        f"whole emulator     {args.seconds / whole_s:8.1f}x real time on one core "
        f"({frames} frames, {samples} log samples in {whole_s:.2f} s CPU)"
    )


if __name__ == "__main__":
    main()
