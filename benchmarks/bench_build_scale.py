"""Build at the paper's scale: ~66 000 frames over 301 acquisitions through ``dronet-collect build``
(2 worker processes, default config) in <= 2 minutes, and its throughput against the JPEG codec
bound of the same frames measured in the same run.

The input is generated once and cached under ``benchmarks/cache/`` (gitignored):

1. ``dronet-collect demo --acquisitions 9 --duration 22 --time-scale 2`` records 9 emulated
   flights (one per demo scenario, ~220 frames each) through the real emulator, sockets and
   recorder (``benchmarks/cache/seed-demo/sessions``);
2. those recordings are *replicated* into 301 acquisitions (``benchmarks/cache/paper/sessions``):
   acquisition ``i`` is a hard link (a copy where links are impossible) of seed ``i % 9`` under
   a new name, i.e. a new acquisition id (= file stem). Same bytes, so the replicas carry the
   same frames and labels: the split, balance and augmentation still treat them as 301 flights.

Bound (same run, one core): ``cv2.imdecode`` of every original JPEG + ``cv2.imencode`` of a
200x200 crop, timed on the 9 unique recordings and scaled by each one's replica count (the
replicas are the same bytes). It is timed right before and right after the build and the two
are averaged (both printed), so a machine whose load changes during the run moves the bound
with the build. The CPU time of the 2-worker build itself (every process: ``RUSAGE_CHILDREN``
around the CLI run) per input frame is set against the bound's CPU time (``process_time``). A
last row gives CPU time per input frame (a 1-worker build of 36 replicas in
this process against the bound, both by ``time.process_time``): what the build costs, which a
shared machine's load moves much less than the wall-time ratio. Build throughput = input
frames / build wall time, compared with that bound on 1 core and on 2 (the build runs 2
processes). bench_build.py (the build stage's own benchmark) measures the same ratio on small
synthetic inputs.

    .venv/bin/python benchmarks/bench_build_scale.py            # ~3 min the first time
    .venv/bin/python benchmarks/bench_build_scale.py --quick    # smoke: 12 acquisitions
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import shutil
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

import cv2
import numpy as np
from _flights import CACHE, DRONET, write_result

from labeling.build.config import BuildConfig
from labeling.build.pipeline import build_dataset
from labeling.recordings.jpegs import iter_jpegs
from labeling.recordings.load import load_acquisition

N_ACQUISITIONS = 301
N_SEEDS = 9
SEED_DURATION_S = 22.0  # x 10 frame/s x 301 ~ 66 000 frames
SEED_TIME_SCALE = 2.0  # the demo's 4x loses frames when the machine is busy (emulator-bound)
TARGET_S = 120.0
TARGET_RATIO = 0.7
CPU_SAMPLE = 36  # acquisitions of the CPU-time figure (a 1-worker build in this process)
SEED_DIR = CACHE / "seed-demo"


def seed_recordings() -> list[Path]:
    """The 9 recordings of emulated flights, made once by ``dronet-collect demo``."""
    sessions = SEED_DIR / "sessions"
    found = sorted(sessions.glob("*.mcap")) if sessions.is_dir() else []
    if len(found) < N_SEEDS:
        print(f"generating {N_SEEDS} seed flights with `dronet-collect demo` ...", file=sys.stderr)
        subprocess.run(
            [
                DRONET,
                "demo",
                "--out",
                str(SEED_DIR),
                "--acquisitions",
                str(N_SEEDS),
                "--duration",
                f"{SEED_DURATION_S:g}",
                "--time-scale",
                f"{SEED_TIME_SCALE:g}",
            ],
            check=True,
            stdout=subprocess.DEVNULL,
        )
        found = sorted(sessions.glob("*.mcap"))
    return found


def replicate(seeds: list[Path], n: int) -> tuple[Path, list[int]]:
    """``n`` acquisitions under ``benchmarks/cache/paper-<n>/sessions`` (hard links to seeds)."""
    sessions = CACHE / f"paper-{n}" / "sessions"
    sessions.mkdir(parents=True, exist_ok=True)
    counts = [0] * len(seeds)
    for i in range(n):
        seed = seeds[i % len(seeds)]
        counts[i % len(seeds)] += 1
        target = sessions / f"paper-{i:03d}-{seed.stem}.mcap"
        if not target.exists():
            try:
                os.link(seed, target)
            except OSError:
                shutil.copyfile(seed, target)
    return sessions, counts


def bound_seconds(
    seeds: list[Path], counts: list[int], clock: Callable[[], float] = time.perf_counter
) -> tuple[float, int]:
    """Single-core cv2 decode + 200x200 encode time of every frame of the replicated set."""
    cv2.setNumThreads(1)
    total_s, total_frames = 0.0, 0
    for seed, count in zip(seeds, counts, strict=True):
        acq = load_acquisition(seed)
        log_times = dict(zip(acq.frames["frame_seq"], acq.frames["host_receive_ns"], strict=True))
        jpegs = [jpeg for _, jpeg in iter_jpegs(seed, log_times)]
        start = clock()
        for jpeg in jpegs:
            image = cv2.imdecode(np.frombuffer(jpeg, np.uint8), cv2.IMREAD_GRAYSCALE)
            assert image is not None
            ok, _ = cv2.imencode(".jpg", np.ascontiguousarray(image[22:222, 62:262]))
            assert ok
        total_s += (clock() - start) * count
        total_frames += len(jpegs) * count
    return total_s, total_frames


def children_cpu_s() -> float:
    usage = resource.getrusage(resource.RUSAGE_CHILDREN)
    return usage.ru_utime + usage.ru_stime


def cpu_per_frame(seeds: list[Path]) -> tuple[float, float, int]:
    """(build, bound) CPU seconds per input frame on CPU_SAMPLE replicas: the build with 1
    worker in this process, timed by ``time.process_time``, which a busy machine inflates far
    less than wall time; the same frames' codec bound by the same clock."""
    sessions, counts = replicate(seeds, CPU_SAMPLE)
    with tempfile.TemporaryDirectory(dir=CACHE, prefix="build-cpu-") as tmp:
        start = time.process_time()
        build_dataset(sessions, Path(tmp) / "ds", BuildConfig(), workers=1, show_progress=False)
        build_cpu = time.process_time() - start
        manifest = json.loads((Path(tmp) / "ds" / "manifest.json").read_text())
    frames = sum(int(entry["frames_recorded"]) for entry in manifest["inputs"])
    bound_cpu, bound_frames = bound_seconds(seeds, counts, time.process_time)
    return build_cpu / frames, bound_cpu / bound_frames, frames


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="smoke run: 12 acquisitions")
    args = parser.parse_args()
    n = 12 if args.quick else N_ACQUISITIONS
    seeds = seed_recordings()[:N_SEEDS]
    sessions, counts = replicate(seeds, n)
    size_gb = sum(p.stat().st_size for p in sessions.glob("*.mcap")) / 1e9
    before_s, _ = bound_seconds(seeds, counts)
    with tempfile.TemporaryDirectory(dir=CACHE, prefix="build-") as tmp:
        out = Path(tmp) / "dataset"
        start, start_cpu = time.perf_counter(), children_cpu_s()
        proc = subprocess.run(
            [DRONET, "build", str(sessions), "--out", str(out), "--workers", "2"],
            capture_output=True,
            text=True,
            check=False,
            env={**os.environ, "COLUMNS": "110"},
        )
        build_s = time.perf_counter() - start
        build_cpu_s = children_cpu_s() - start_cpu  # the CLI, its 2 workers: every process
        if proc.returncode != 0:
            raise SystemExit(f"build failed: {proc.stderr[-2000:]}")
        manifest = json.loads((out / "manifest.json").read_text())
    frames_in = sum(int(entry["frames_recorded"]) for entry in manifest["inputs"])
    rows_out = sum(int(c["total"]) for c in manifest["counts"].values())
    after_s, bound_frames = bound_seconds(seeds, counts)
    bound_s = (before_s + after_s) / 2
    build_fps = frames_in / build_s
    bound_fps = bound_frames / bound_s
    print(
        f"## Build at paper scale: {len(manifest['inputs'])} acquisitions ({N_SEEDS} emulated "
        f"flights replicated under new ids), {frames_in:,} frames, {size_gb:.2f} GB MCAP"
    )
    print()
    print("| figure | value | baseline (same run) | ratio | target |")
    print("|---|---:|---:|---:|---:|")
    print(
        f"| `build --workers 2` wall time | {build_s:.1f} s ({rows_out:,} rows out) | | "
        f"{build_s / TARGET_S:.2f} of the budget | <= {TARGET_S:g} s |"
    )
    print(
        f"| build throughput, 2 processes | {build_fps:,.0f} frames/s | cv2 imdecode+imencode "
        f"bound, 1 core: {bound_fps:,.0f} frames/s (before the build "
        f"{bound_frames / before_s:,.0f}, after {bound_frames / after_s:,.0f}) "
        f"| {build_fps / bound_fps:.2f}x | >= {TARGET_RATIO:g}x |"
    )
    print(
        f"| | | same bound, 2 cores (ideal): {2 * bound_fps:,.0f} frames/s "
        f"| {build_fps / (2 * bound_fps):.2f}x | |"
    )
    bound_cpu_all, _ = bound_seconds(seeds, counts, time.process_time)
    per_frame = build_cpu_s / frames_in
    print(
        f"| CPU per input frame, this `build --workers 2` (all its processes, user + sys) | "
        f"{per_frame * 1e3:.3f} ms | codec bound (`process_time`): "
        f"{bound_cpu_all / bound_frames * 1e3:.3f} ms | "
        f"{bound_cpu_all / bound_frames / per_frame:.2f}x (2 free cores: at most "
        f"{2 * bound_cpu_all / bound_frames / per_frame:.2f}x) | |"
    )
    if args.quick:
        return
    build_cpu, bound_cpu, cpu_frames = cpu_per_frame(seeds)
    print(
        f"| CPU per input frame, build with 1 worker ({CPU_SAMPLE} acquisitions, "
        f"{cpu_frames:,} frames, `process_time`) | {build_cpu * 1e3:.3f} ms | codec bound: "
        f"{bound_cpu * 1e3:.3f} ms | {bound_cpu / build_cpu:.2f}x (2 processes at most "
        f"{2 * bound_cpu / build_cpu:.2f}x) | |"
    )
    write_result(
        "build_scale",
        {
            "acquisitions": len(manifest["inputs"]),
            "seed_flights": N_SEEDS,
            "frames_in": frames_in,
            "rows_out": rows_out,
            "mcap_gb": size_gb,
            "build_s": build_s,
            "build_frames_per_s": build_fps,
            "bound_frames_per_s_1core": bound_fps,
            "bound_frames_per_s_before": bound_frames / before_s,
            "bound_frames_per_s_after": bound_frames / after_s,
            "ratio_1core": build_fps / bound_fps,
            "ratio_2core": build_fps / (2 * bound_fps),
            "cpu_ms_per_frame_build_1worker": build_cpu * 1e3,
            "cpu_ms_per_frame_build_2workers": per_frame * 1e3,
            "cpu_ms_per_frame_bound": bound_cpu * 1e3,
        },
    )


if __name__ == "__main__":
    main()
