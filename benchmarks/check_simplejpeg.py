"""Does a strict libjpeg-turbo decode (simplejpeg) judge camera frames like the Huffman walk?

Not a product dependency: ``.venv/bin/pip install simplejpeg`` first, then
``.venv/bin/python benchmarks/check_simplejpeg.py [N]``. Prints each case's verdicts (walk
result, strict decode raises or not) and the CPU per emulator frame of each check.
"""

from __future__ import annotations

import collections
import sys
import time
from collections.abc import Callable
from pathlib import Path

import cv2
import hypothesis.strategies as st
import numpy as np
import simplejpeg
from hypothesis import HealthCheck, Phase, given, settings

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from collector.camera.check import ScanResult, scan_entropy
from collector.camera.frame import jpeg_decodes
from firmware_stubs.faults import Faults
from firmware_stubs.jpeg import encode_gap8
from firmware_stubs.world.drone import Drone
from tests.collector import test_jpeg_check_walk as walk_cases

N = int(sys.argv[1]) if len(sys.argv) > 1 else 300
TABLE: collections.Counter[tuple[str, str, str]] = collections.Counter()
FIRST: dict[tuple[str, str, str], str] = {}
SETTINGS = settings(
    max_examples=N,
    derandomize=True,
    deadline=None,
    database=None,
    suppress_health_check=list(HealthCheck),
    phases=[Phase.generate],
)


def _strict(jpeg: bytes) -> str | None:
    """None when the strict decode succeeds, else its message."""
    try:
        simplejpeg.decode_jpeg(jpeg, colorspace="GRAY", strict=True)
    except ValueError as err:
        return str(err)[:60]
    return None


def classify(case: str, header: bytes, entropy: bytes) -> None:
    walk = scan_entropy(header, entropy)
    error = _strict(header + entropy + b"\xff\xd9")
    key = (case, walk.value, "decodes" if error is None else "raises")
    TABLE[key] += 1
    if (walk is ScanResult.COMPLETE) != (error is None):
        FIRST.setdefault(key, f"{len(entropy)} B: {error or 'decoded'}")


@SETTINGS
@given(image=walk_cases.encoded_images())
def _intact(image: tuple[bytes, bytes]) -> None:
    classify("libjpeg intact", *image)


@SETTINGS
@given(image=walk_cases.encoded_images(), a=st.integers(0, 1 << 16), b=st.integers(0, 1 << 16))
def _sliced(image: tuple[bytes, bytes], a: int, b: int) -> None:
    header, entropy = image
    start, stop = sorted((a % (len(entropy) + 1), b % (len(entropy) + 1)))
    classify("libjpeg slice", header, entropy[start:stop])


@SETTINGS
@given(image=walk_cases.encoded_images(), edits=walk_cases.EDITS, repeat=st.integers(1, 3))
def _damaged(image: tuple[bytes, bytes], edits: list[tuple[int, int, int]], repeat: int) -> None:
    header, entropy = image
    classify("libjpeg damaged/merged", header, walk_cases._damage(entropy * repeat, edits))


@SETTINGS
@given(image=walk_cases.encoded_images(), data=st.binary(max_size=4096))
def _random(image: tuple[bytes, bytes], data: bytes) -> None:
    classify("libjpeg tables, random stuffed bytes", image[0], data.replace(b"\xff", b"\xff\x00"))


def _gap8_frames(n: int) -> list[tuple[bytes, bytes]]:
    drone = Drone("u-turn", 3, Faults())
    frames = []
    for i in range(n):
        t_ns = 1_000_000_000 + i * 300_000_000
        encoded = encode_gap8(drone.camera.capture(drone.pose_at(t_ns), t_ns, i).image)
        frames.append((encoded.header, encoded.entropy))
    return frames


def _cpu_ms(jpegs: list[bytes], check: Callable[[bytes], object], reps: int = 20) -> float:
    start = time.process_time()
    for _ in range(reps):
        for jpeg in jpegs:
            check(jpeg)
    return (time.process_time() - start) / (reps * len(jpegs)) * 1e3


def main() -> None:
    for run in (_intact, _sliced, _damaged, _random):
        run()
    frames = _gap8_frames(40)
    for i, (header, entropy) in enumerate(frames):
        following = frames[(i + 1) % len(frames)][1]
        classify("gap8 intact", header, entropy)
        classify("gap8 cut at 60 %", header, entropy[: len(entropy) * 6 // 10])
        for cut in (1, 2, 3, 5, 9):
            classify("gap8 last bytes cut", header, entropy[:-cut])
        classify("gap8 fragment (joined 765 B in)", header, entropy[765:])
        classify("gap8 two frames merged", header, entropy + following)
        classify("gap8 + 4 B of the next frame", header, entropy + following[:4])
        classify("gap8 + its tick trailer", header, entropy + (1234567).to_bytes(8, "little"))
    print("| case | walk | strict decode | n |\n|---|---|---|---:|")
    for (case, walk, strict), n in sorted(TABLE.items()):
        print(f"| {case} | {walk} | {strict} | {n} |")
    print("\nverdicts that differ (first of each kind):")
    for key, example in FIRST.items():
        print(f"  {key}: {example}")
    header = frames[0][0]
    jpegs = [h + e + b"\xff\xd9" for h, e in frames]
    walk_ms = _cpu_ms(jpegs, lambda j: scan_entropy(header, j[len(header) : -2]))
    eighth = _cpu_ms(jpegs, lambda j: jpeg_decodes(j, 324, 244))
    full = _cpu_ms(jpegs, lambda j: cv2.imdecode(np.frombuffer(j, np.uint8), cv2.IMREAD_GRAYSCALE))
    strict_ms = _cpu_ms(jpegs, lambda j: simplejpeg.decode_jpeg(j, colorspace="GRAY", strict=True))
    print(
        f"\nCPU ms per emulator frame: C walk {walk_ms:.3f}, 1/8 decode {eighth:.3f}, "
        f"full OpenCV decode {full:.3f}, simplejpeg strict decode {strict_ms:.3f}"
    )


if __name__ == "__main__":
    main()
