"""MCAP writer throughput: the recorder's sink vs a raw file write of the same bytes.

One simulated minute of a recording (10 frame/s QVGA JPEGs, 2 × 100 Hz + 20 Hz log blocks as
JSON, 100 Hz poses as protobuf) is written three ways into a temporary directory:

* raw: every message payload ``f.write``-n to a plain file (the floor: no framing, no zstd);
* sink, 0.5 s chunks: :class:`collector.mcap_sink.McapSink` as the recorder uses it (zstd chunks
  closed every 0.5 s of recording time, all indexes, CRCs);
* sink, size-only chunks: the same with 1 MiB chunks and no time bound (what a crash-unsafe
  writer would do).

Prints MB/s of payload and how many times faster than real time each is.

    .venv/bin/python benchmarks/bench_mcap_write.py
"""

from __future__ import annotations

import tempfile
import time
from collections.abc import Callable
from pathlib import Path

import cv2
import numpy as np
from foxglove_schemas_protobuf.CompressedImage_pb2 import CompressedImage
from foxglove_schemas_protobuf.FrameTransform_pb2 import FrameTransform

from collector import messages
from collector.matching import StateSample
from collector.mcap_sink import McapSink

SECONDS = 60
T0_NS = 1_800_000_000_000_000_000


def _jpegs(rng: np.random.Generator, n: int) -> list[bytes]:
    """Corridor-like gray images: a gradient, some edges, sensor noise (~10 KB each)."""
    y, x = np.mgrid[0:244, 0:324]
    out = []
    for i in range(n):
        base = 80 + 60 * np.sin((x + 7 * i) / 30.0) + 40 * (y / 244.0)
        image = np.clip(base + rng.normal(0, 6, base.shape), 0, 255).astype(np.uint8)
        ok, buf = cv2.imencode(".jpg", image, [cv2.IMWRITE_JPEG_QUALITY, 50])
        assert ok
        out.append(bytes(buf))
    return out


def _stream(rng: np.random.Generator) -> list[tuple[str, int, bytes]]:
    """(topic, host ns, payload) in time order."""
    jpegs = _jpegs(rng, 50)
    events: list[tuple[str, int, bytes]] = []
    for i in range(SECONDS * 10):
        t = T0_NS + i * 100_000_000
        events.append(("/camera/image", t, messages.compressed_image(jpegs[i % 50], t)))
    for k in range(SECONDS * 100):
        t = T0_NS + k * 10_000_000
        values = {
            "range.front": int(rng.integers(0, 4000)),
            "mRange.rangeStatusFront": 0,
            "controller.yawRate": float(rng.normal()),
            "ctrltarget.yaw": 0.0,
            "stateEstimateZ.rateYaw": 12,
        }
        sample = StateSample("range", k, k, 0, t, values)
        events.append(("/stm32/range", t, messages.log_block(sample)))
        state = StateSample("state", k, k, 0, t, {"stateEstimate.x": k * 0.01, "pm.vbat": 3.9})
        events.append(("/stm32/state", t, messages.log_block(state)))
        events.append(("/stm32/pose", t, messages.pose_transform(t, k * 0.01, 0.0, 0.5, 10.0)))
        if k % 5 == 0:
            attitude = StateSample("attitude", k, k, 0, t, {"stabilizer.roll": 0.1})
            events.append(("/stm32/attitude", t, messages.log_block(attitude)))
    events.sort(key=lambda e: e[1])
    return events


def _raw(path: Path, events: list[tuple[str, int, bytes]]) -> float:
    start = time.perf_counter()
    with path.open("wb") as f:
        for _topic, _t, data in events:
            f.write(data)
    return time.perf_counter() - start


def _sink(path: Path, events: list[tuple[str, int, bytes]], flush_interval_ns: int | None) -> float:
    clock = {"now": 0}
    start = time.perf_counter()
    with path.open("wb") as f:
        sink = McapSink(
            f,
            clock_ns=lambda: clock["now"],
            chunk_size_bytes=1024 * 1024,
            flush_interval_ns=flush_interval_ns or 10**18,
        )
        sink.add_protobuf_channel("/camera/image", CompressedImage)
        sink.add_protobuf_channel("/stm32/pose", FrameTransform)
        for block in ("range", "state", "attitude"):
            sink.add_json_channel(f"/stm32/{block}", f"dronet.LogBlock.{block}", b"{}")
        for topic, t, data in events:
            clock["now"] = t - T0_NS  # recording time drives the chunk age
            sink.write(topic, data, log_time_ns=t, publish_time_ns=t)
        sink.finish()
    return time.perf_counter() - start


def main() -> None:
    rng = np.random.default_rng(0)
    events = _stream(rng)
    payload_mb = sum(len(d) for _t, _n, d in events) / 1e6
    rows = []
    runs: tuple[tuple[str, Callable[[Path], float]], ...] = (
        ("raw file write", lambda p: _raw(p, events)),
        ("McapSink, 0.5 s chunks (recorder)", lambda p: _sink(p, events, 500_000_000)),
        ("McapSink, 1 MiB chunks only", lambda p: _sink(p, events, None)),
    )
    with tempfile.TemporaryDirectory() as tmp:
        for name, run in runs:
            path = Path(tmp) / "out.bin"
            best = min(run(path) for _ in range(3))
            rows.append((name, best, path.stat().st_size / 1e6))
    print(f"{len(events)} messages, {payload_mb:.1f} MB payload = {SECONDS} s of recording")
    print(f"{'writer':<36} {'s':>7} {'MB/s':>8} {'x real time':>12} {'file MB':>8}")
    for name, seconds, size_mb in rows:
        print(
            f"{name:<36} {seconds:7.3f} {payload_mb / seconds:8.1f} "
            f"{SECONDS / seconds:12.0f} {size_mb:8.2f}"
        )


if __name__ == "__main__":
    main()
