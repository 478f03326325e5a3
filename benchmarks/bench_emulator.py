"""Benchmark the emulator's pure core on one core: render+encode frames/s, log samples/s, and the
real-time factor of a whole simulated flight (world + ToF + camera at 10 frame/s + JPEG + the
three default log blocks). CPU time (``time.process_time_ns``), so a busy machine inflates the
figures less than wall time would.

    .venv/bin/python benchmarks/bench_emulator.py [--scenario u-turn] [--seconds 20]
        [--e2e-time-scale 10 (default; 0 skips)]

``--e2e-time-scale K`` also runs the real emulator process at K× with a TCP camera client and a
UDP client that starts the three default log blocks, and reports whether it kept up: frames and
log packets received against the simulated duration, and how far delivery lagged behind the
simulated clock (p99, wall ms).
"""

from __future__ import annotations

import argparse
import re
import resource
import socket
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq

from firmware_stubs.faults import Faults
from firmware_stubs.gap8 import Gap8, Gap8Config
from firmware_stubs.jpeg import encode_gap8
from firmware_stubs.stm32 import Stm32
from firmware_stubs.world.drone import Drone
from schemas.wire import LOG_BLOCKS, LOG_TOC, LOG_TYPE_IDS

STEP_NS = 1_000_000  # advance simulated time 1 ms at a time, as a busy event loop would


def _start_blocks(stm32: Stm32) -> None:
    for block_id, spec in enumerate(LOG_BLOCKS, start=1):
        stm32.handle(_create_request(block_id, spec.variables), ("127.0.0.1", 1), 0, 0)
        stm32.handle(bytes([0x5D, 3, block_id, spec.period_ms // 10]), ("127.0.0.1", 1), 0, 0)


def _e2e(scenario: str, time_scale: float, sim_seconds: float) -> None:
    base = resource.getrusage(resource.RUSAGE_CHILDREN)
    subprocess.run([sys.executable, "-m", "firmware_stubs", "--list-scenarios"],
                   check=True, capture_output=True)  # fmt: skip
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    import_s = (before.ru_utime + before.ru_stime) - (base.ru_utime + base.ru_stime)
    with tempfile.TemporaryDirectory() as tmp:
        proc = subprocess.Popen(
            [sys.executable, "-m", "firmware_stubs", "--scenario", scenario, "--time-scale",
             str(time_scale), "--radio-port", "0", "--camera-port", "0", "--truth", tmp],
            stdout=subprocess.PIPE, text=True,
        )  # fmt: skip
        assert proc.stdout is not None
        line = proc.stdout.readline()
        ready = re.search(r"udp://127.0.0.1:(\d+) camera=tcp://127.0.0.1:(\d+)", line)
        if ready is None:
            raise SystemExit(f"no readiness line: {line!r}")
        udp_port, tcp_port = int(ready.group(1)), int(ready.group(2))
        wall_s = sim_seconds / time_scale
        camera_bytes = [0]

        def read_camera() -> None:
            with socket.create_connection(("127.0.0.1", tcp_port)) as sock:
                sock.settimeout(0.5)
                end = time.monotonic() + wall_s
                while time.monotonic() < end:
                    try:
                        camera_bytes[0] += len(sock.recv(65536))
                    except TimeoutError:
                        continue

        reader = threading.Thread(target=read_camera)
        reader.start()
        arrivals: list[tuple[int, int]] = []
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
            sock.connect(("127.0.0.1", udp_port))
            sock.settimeout(0.5)
            for block_id, spec in enumerate(LOG_BLOCKS, start=1):
                sock.send(_create_request(block_id, spec.variables))
                sock.recv(64)
                sock.send(bytes([0x5D, 3, block_id, spec.period_ms // 10]))
                sock.recv(64)
            t0 = time.monotonic_ns()
            end = time.monotonic() + wall_s
            last_ping = 0.0
            while time.monotonic() < end:
                try:
                    data = sock.recv(64)
                except TimeoutError:
                    continue
                if data[:1] == b"\x52":
                    arrivals.append((time.monotonic_ns() - t0, int.from_bytes(data[2:5], "little")))
                if time.monotonic() - last_ping > 0.1:
                    sock.send(b"\xfc\x00")
                    last_ping = time.monotonic()
        reader.join()
        proc.terminate()
        proc.wait(timeout=30)
        samples = pq.read_table(Path(tmp) / "samples.parquet").column("true_ns").to_numpy()
        simulated_s = float(samples.max()) * 1e-9 if len(samples) else 0.0
        frames_sent = pq.read_table(Path(tmp) / "frames.parquet").num_rows
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu_s = (after.ru_utime + after.ru_stime) - (before.ru_utime + before.ru_stime)
    expected = sim_seconds * sum(1000 / s.period_ms for s in LOG_BLOCKS)
    wall = np.array([a for a, _ in arrivals], dtype=np.float64) * 1e-9
    ticks = np.array([t for _, t in arrivals], dtype=np.float64)
    sim = ticks * 15.0412e-3 / time_scale  # wall seconds at which that tick was due
    lag = (wall - sim) - np.median(wall - sim)
    print(
        f"e2e at {time_scale:g}x    sent {len(samples)} log packets and {frames_sent} frames; the "
        f"client got {len(arrivals)} / {expected:.0f} log packets, "
        f"{camera_bytes[0] / 1e3:.0f} kB of camera stream in {wall_s:.1f} s wall; "
        f"delivery lag p99 {np.percentile(lag, 99) * 1e3:.1f} ms wall"
    )
    work_s = max(cpu_s - import_s, 1e-9)
    print(
        f"e2e process CPU  {work_s:.2f} s (after {import_s:.2f} s of imports) for "
        f"{simulated_s:.1f} simulated s = {simulated_s / work_s:.1f}x real time on one core"
    )


def _create_request(block_id: int, variables: tuple[str, ...]) -> bytes:
    ids = {v.full_name: i for i, v in enumerate(LOG_TOC)}
    body = bytearray([0x5D, 6, block_id])
    for name in variables:
        t = LOG_TYPE_IDS[LOG_TOC[ids[name]].log_type]
        body += bytes([t | t << 4]) + ids[name].to_bytes(2, "little")
    return bytes(body)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenario", default="u-turn")
    parser.add_argument("--seconds", type=float, default=20.0, help="simulated seconds")
    parser.add_argument(
        "--e2e-time-scale", type=float, default=10.0, help="run the real process at K× (0: skip)"
    )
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
    if args.e2e_time_scale > 0:
        _e2e(args.scenario, args.e2e_time_scale, args.seconds)


if __name__ == "__main__":
    main()
