"""Throughput of `dronet-collect build` (frames/s) against a cv2 decode+encode bound.

Input: 8 contract acquisitions of 250 frames (tests/fixtures/mcap_factory: real JPEGs, 100 Hz
log blocks, every channel). The build runs with 1 and with 2 worker processes (default config:
label, balance, split, one augmented copy per training frame, Parquet + manifest + card). The
bound, in the same process: for every original frame in memory, cv2.imdecode + cv2.imencode of a
200x200 crop, i.e. the image work alone that an augmenting build cannot avoid, with no MCAP
reading, labelling or Parquet writing.

    .venv/bin/python benchmarks/bench_build.py
"""

from __future__ import annotations

import os
import resource
import shutil
import sys
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from labeling.build.config import BuildConfig  # noqa: E402
from labeling.build.pipeline import build_dataset  # noqa: E402
from labeling.recordings.jpegs import iter_jpegs  # noqa: E402
from labeling.recordings.load import load_acquisition  # noqa: E402
from tests.fixtures.mcap_factory import write_session  # noqa: E402

N_ACQUISITIONS = 8
N_FRAMES = 250


def cpu_s() -> float:
    """CPU seconds of this process and of its waited-for children (the build's workers)."""
    own = resource.getrusage(resource.RUSAGE_SELF)
    kids = resource.getrusage(resource.RUSAGE_CHILDREN)
    return own.ru_utime + own.ru_stime + kids.ru_utime + kids.ru_stime


def bound_fps(sessions: Path) -> tuple[float, int, float]:
    jpegs: list[bytes] = []
    for path in sorted(sessions.glob("*.mcap")):
        acq = load_acquisition(path)
        log_times = dict(zip(acq.frames["frame_seq"], acq.frames["host_receive_ns"], strict=True))
        jpegs += [jpeg for _, jpeg in iter_jpegs(path, log_times)]
    start, start_cpu = time.perf_counter_ns(), time.process_time()
    for jpeg in jpegs:
        image = cv2.imdecode(np.frombuffer(jpeg, np.uint8), cv2.IMREAD_GRAYSCALE)
        assert image is not None
        ok, _ = cv2.imencode(".jpg", np.ascontiguousarray(image[44:244, 62:262]))
        assert ok
    seconds = (time.perf_counter_ns() - start) / 1e9
    return len(jpegs) / seconds, len(jpegs), (time.process_time() - start_cpu) / len(jpegs)


def main() -> None:
    cv2.setNumThreads(1)
    with tempfile.TemporaryDirectory() as tmp:
        sessions = Path(tmp) / "sessions"
        write_session(sessions, N_ACQUISITIONS, n_frames=N_FRAMES)
        n_in = N_ACQUISITIONS * N_FRAMES
        size_mb = sum(p.stat().st_size for p in sessions.glob("*.mcap")) / 1e6
        rows = []
        for workers in (1, 2):
            out = Path(tmp) / f"ds{workers}"
            start, start_cpu = time.perf_counter_ns(), cpu_s()
            outcome = build_dataset(
                sessions, out, BuildConfig(), workers=workers, show_progress=False
            )
            seconds = (time.perf_counter_ns() - start) / 1e9
            cpu_ms = (cpu_s() - start_cpu) / n_in * 1e3
            n_rows = len(outcome.rows)
            rows.append(
                (f"build, {workers} worker(s)", n_in / seconds, n_rows / seconds, seconds, cpu_ms)
            )
            shutil.rmtree(out)
        fps, n, bound_cpu = bound_fps(sessions)
        rows.append(
            (
                "bound: cv2 imdecode+imencode only, 1 core",
                fps,
                float("nan"),
                n / fps,
                bound_cpu * 1e3,
            )
        )
    print(
        f"input: {N_ACQUISITIONS} acquisitions x {N_FRAMES} frames = {n_in} frames, "
        f"{size_mb:.1f} MB MCAP; {os.cpu_count()} cores"
    )
    print(
        f"{'':46s} {'frames in/s':>12s} {'rows out/s':>11s} {'seconds':>8s} "
        f"{'CPU ms/frame in':>16s}"
    )
    for name, fps_in, rows_out, seconds, cpu_ms in rows:
        print(f"{name:46s} {fps_in:12.0f} {rows_out:11.0f} {seconds:8.2f} {cpu_ms:16.3f}")
    self_mb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    print(f"peak RSS of this process (1-worker build runs in it): {self_mb:.0f} MB")
    print(
        f"build (2 workers) reaches {rows[1][1] / rows[2][1]:.0%} of the single-core decode+encode "
        "bound (the rest: MCAP parsing, labelling, Parquet, process start-up)"
    )
    print(
        f"CPU (all processes, load-robust): 2-worker build {rows[1][4]:.3f} ms per input frame "
        f"against {rows[2][4]:.3f} ms for the bound: with two free cores the build would reach "
        f"at most {2 * rows[2][4] / rows[1][4]:.0%} of it (load average {os.getloadavg()[0]:.1f})"
    )


if __name__ == "__main__":
    main()
