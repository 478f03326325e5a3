"""``dronet-collect emulate`` with the picture work taken out, for the recorder headroom benchmark.

    .venv/bin/python benchmarks/_replay_emulate.py [any `emulate` option]...

The real emulator (firmware_stubs: the same event loop, CRTP/UDP STM32, log blocks, GAP8/NINA
TCP stream, GPIO ticks, truth files) except that the camera renders only its first
``POOL_FRAMES`` frames; later frames reuse those pictures and their JPEG encodings in turn
(frame ``seq`` shows picture ``seq % POOL_FRAMES``), rendered before the servers listen.
Everything else per frame is computed as usual: exposure schedule, chunking, trailer tick,
truth row with the JPEG's CRC-32. The flight (100 Hz physics steps) and the ToF's true ranges
(20 Hz ray casts) of the first ``PRECOMPUTE_WALL_S`` wall seconds are computed before the
servers listen too: both are deterministic (own RNG streams, cached by time), so the log values
are the same, only computed earlier; they cost ~10 ms of CPU per simulated second, a third of
what the emulator spends per simulated second with a recorder attached. Rendering plus
encoding costs ~5 ms per frame, so unmodified `emulate` saturates near 10x on one idle core
(benchmarks/bench_emulator.py): this lets the benchmark drive the *recorder* past that.
"""

from __future__ import annotations

import os
import sys
import time
from typing import Any

import firmware_stubs.gap8
from firmware_stubs.cli import app
from firmware_stubs.config import EmulatorConfig
from firmware_stubs.jpeg import encode_gap8
from firmware_stubs.server import Emulator
from firmware_stubs.world.camera import Camera, Capture
from firmware_stubs.world.tof import TOF_PERIOD_NS

POOL_FRAMES = 40
# covers a recorder's start-up and a benchmark window (the headroom benchmark sets it)
PRECOMPUTE_WALL_S = float(os.environ.get("BENCH_REPLAY_PRECOMPUTE_WALL_S", "12"))

_original_capture = Camera.capture
_pool: list[Capture] = []
_encoded: dict[int, Any] = {}


def _capture(self: Camera, pose: Any, t_ns: int, frame_seq: int) -> Capture:
    if len(_pool) < POOL_FRAMES:
        capture = _original_capture(self, pose, t_ns, frame_seq)
        _pool.append(capture)
        return capture
    return _pool[frame_seq % POOL_FRAMES]


def _encode(image: Any) -> Any:
    key = id(image)
    if key not in _encoded:  # pool images stay referenced, so their ids stay unique
        _encoded[key] = encode_gap8(image)
    return _encoded[key]


_original_init = Emulator.__init__


def _init(self: Emulator, config: EmulatorConfig) -> None:
    """Render and encode the pool before the servers listen (at 20x, rendering 40 frames on a
    busy box took longer than their schedule: the emulator fell seconds behind and sent a
    fraction of the frames), then start simulated time afresh."""
    _original_init(self, config)
    period_ns = round(1e9 / config.fps)
    camera = self.drone.camera
    for seq in range(POOL_FRAMES):
        t_ns = (seq + 1) * period_ns
        _encode(_capture(camera, self.drone.pose_at(t_ns), t_ns, seq).image)
    sim_s = PRECOMPUTE_WALL_S * config.time_scale
    if config.duration_s is not None:
        sim_s = min(sim_s, config.duration_s)
    horizon_ns = int(sim_s * 1e9)
    self.drone.flight.state_at(horizon_ns)  # steps on and keeps every state
    true_range = self.drone.tof._truth  # the drone's ray cast at a ToF update time
    ranges = {t: true_range(t) for t in range(0, horizon_ns + 1, TOF_PERIOD_NS)}
    self.drone.tof._truth = lambda t: ranges[t] if t in ranges else true_range(t)
    self._mono0 = time.monotonic_ns()  # simulated time starts now


Emulator.__init__ = _init  # type: ignore[method-assign]
Camera.capture = _capture  # type: ignore[method-assign]
firmware_stubs.gap8.encode_gap8 = _encode  # type: ignore[attr-defined, assignment, unused-ignore]

if __name__ == "__main__":
    app(args=sys.argv[1:], prog_name="emulate")
