"""The recorder's per-frame camera work in CPU time (load-robust: ``time.process_time``).

Emulator frames (u-turn and office-turns, GAP8 layout) as the NINA streams them, read in 64 KiB
``recv``s, through the two per-frame steps of ``record``:

* ``StreamDecoder.feed`` (camera-decode thread): framing, the Huffman walk of every
  frame (``collector/camera/_jpegscan.c``) and the "does it decode" check at 1/8 scale.
  Baseline, same run:
  the same decoder with the walk of ``check.scan_entropy_py`` (the Python reference) and
  a full-size decode check (the previous recorder).
* ``ImageMotion.shift_px`` (the online matcher, writing thread): decode, column profile and mean
  linear intensity. Baseline, same run: the same steps in float64 numpy.

    .venv/bin/python benchmarks/bench_recorder_camera.py
"""

from __future__ import annotations

import math
import sys
import time
from collections.abc import Callable
from pathlib import Path

import cv2
import numpy as np

import collector.camera.frame as camera_frame
import collector.camera.stream as camera_stream
from collector.camera.check import scan_entropy_py
from collector.sync.exposure import linear_mean
from collector.sync.image_motion import ImageMotion, profile_shift_px
from firmware_stubs.faults import Faults
from firmware_stubs.jpeg import encode_gap8
from firmware_stubs.world.drone import Drone
from schemas.wire import NinaOrder

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from tests.collector.gap8_stream import stream_writes

FRAMES_PER_SCENARIO = 40
REPEAT = 5
PAPER_X20_FPS = 200  # 20x the paper's 10 frame/s


def _frames() -> list[bytes]:
    jpegs = []
    for scenario in ("u-turn", "office-turns"):
        drone = Drone(scenario, 1, Faults())
        for i in range(FRAMES_PER_SCENARIO):
            t_ns = 500_000_000 + i * 1_000_000_000
            capture = drone.camera.capture(drone.pose_at(t_ns), t_ns, i)
            jpegs.append(encode_gap8(capture.image).to_jpeg())
    return jpegs


def _full_size_decodes(jpeg: bytes, width: int, height: int) -> bool:
    image = cv2.imdecode(np.frombuffer(jpeg, dtype=np.uint8), cv2.IMREAD_UNCHANGED)
    return image is not None and image.shape[:2] == (height, width)


def _decode_ms(reads: list[bytes], validate: Callable[[bytes, int, int], bool]) -> float:
    decoder = camera_stream.StreamDecoder(validate)
    t0 = time.process_time()
    frames = []
    for k, data in enumerate(reads):
        frames += decoder.feed(data, k)
    cpu = time.process_time() - t0
    assert all(f.status is camera_frame.FrameStatus.OK for f in frames), decoder.counters
    return cpu / len(frames) * 1e3


class _Float64Motion:
    """The baseline ImageMotion: full decode, float64 numpy profile, bincount mean."""

    def __init__(self) -> None:
        self._previous: np.ndarray | None = None

    def shift_px(self, jpeg: bytes) -> float:
        gray = np.asarray(
            cv2.imdecode(np.frombuffer(jpeg, dtype=np.uint8), cv2.IMREAD_GRAYSCALE), np.uint8
        )
        linear_mean(gray)
        img = np.asarray(gray, dtype=np.float64)
        profile = np.abs(np.diff(img, axis=1)).mean(axis=0)
        profile = np.concatenate([profile, profile[-1:]])
        previous, self._previous = self._previous, profile
        return math.nan if previous is None else profile_shift_px(previous, profile)


def _motion_ms(jpegs: list[bytes], shift: Callable[[bytes], float]) -> float:
    t0 = time.process_time()
    for jpeg in jpegs:
        shift(jpeg)
    return (time.process_time() - t0) / len(jpegs) * 1e3


def main() -> None:
    jpegs = _frames()
    stream = b"".join(
        stream_writes(
            jpegs * REPEAT, [1000 + 7 * i for i in range(len(jpegs) * REPEAT)], NinaOrder.A
        )
    )
    reads = [stream[i : i + 65536] for i in range(0, len(stream), 65536)]
    ours_decode = _decode_ms(reads, camera_frame.jpeg_decodes)
    names = camera_stream.__dict__  # the decoder with the Python walk
    walk_c, names["scan_entropy"] = names["scan_entropy"], scan_entropy_py
    try:
        base_decode = _decode_ms(reads, _full_size_decodes)
    finally:
        names["scan_entropy"] = walk_c
    frames = jpegs * 2
    ours_motion = _motion_ms(frames, ImageMotion().shift_px)
    base_motion = _motion_ms(frames, _Float64Motion().shift_px)
    size = sum(map(len, jpegs)) // len(jpegs)
    print(
        f"## Recorder camera work per frame: {len(jpegs)} emulator frames (mean {size:,} B), "
        "CPU time (process_time)"
    )
    print()
    print(
        "| step | ours ms/frame | baseline ms/frame | ratio "
        f"| ours at {PAPER_X20_FPS} frame/s (20x) |"
    )
    print("|---|---:|---:|---:|---:|")
    for name, ours, base in (
        ("StreamDecoder.feed (walk in C + 1/8 decode check)", ours_decode, base_decode),
        ("ImageMotion.shift_px (8-bit/float32 OpenCV)", ours_motion, base_motion),
        ("both", ours_decode + ours_motion, base_decode + base_motion),
    ):
        share = ours * PAPER_X20_FPS / 10
        print(
            f"| {name} | {ours:.3f} | {base:.3f} | {base / ours:.1f}x | {share:.0f} % of a core |"
        )


if __name__ == "__main__":
    main()
