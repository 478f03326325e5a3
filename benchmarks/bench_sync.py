"""Sync: throughput and accuracy against the anchor (pulp-dronet ``dataset_post_processing.py``).

    .venv/bin/python benchmarks/bench_sync.py            # everything (~3 min)
    .venv/bin/python benchmarks/bench_sync.py throughput # (a) only
    .venv/bin/python benchmarks/bench_sync.py accuracy   # (b) only: emulated acquisitions

(a) 100 k frames against 1 M state samples: our ``match_nearest`` (searchsorted, max gap) and
    interpolation, against the anchor's ``argmin |state_tick − image_tick|`` per image (O(N·M),
    timed on a subset and extrapolated), plus the whole clock model on a long synthetic flight.
(b) Emulated acquisitions (``dronet-collect emulate`` + ``record`` + ``resync``), default sync
    settings (latency *estimated*), scored against the emulator's ``--truth``: error of the
    exposure estimate and of the matched state's true time, ours beside the anchor's; then a run
    with frame drops, radio loss and an STM32 reboot, where no frame may be matched across a gap
    or an epoch.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from collector.sync import SyncConfig, synchronise  # noqa: E402
from collector.sync_match import interpolate_at, match_nearest  # noqa: E402
from schemas.wire import TICK_PERIOD_NS  # noqa: E402
from tests.collector.test_sync_sim import SimConfig, simulate  # noqa: E402

MS = 1e6


def anchor_argmin(image_ticks: np.ndarray, state_ticks: np.ndarray) -> np.ndarray:
    """The anchor's rule, as dataset_post_processing.py applies it: one argmin per image."""
    return np.asarray([int(np.argmin(np.abs(state_ticks - t))) for t in image_ticks.tolist()])


def throughput() -> None:
    rng = np.random.default_rng(0)
    n_states, n_frames = 1_000_000, 100_000
    # 1 M samples at 100 Hz (≈ 2.8 h) with 5 % loss; frames at ~10 Hz over the same span
    t_states = np.sort(np.cumsum(rng.choice([10, 10, 10, 20], n_states) * 1_000_000)).astype(
        np.int64
    )
    t_frames = np.sort(rng.uniform(0, t_states[-1], n_frames)).astype(np.int64)
    values = rng.normal(0, 30, n_states)
    best = np.inf
    for _ in range(3):
        start = time.perf_counter()
        idx = match_nearest(t_frames, t_states, 30_000_000)
        yaw = interpolate_at(t_frames, t_states, values, 30_000_000)
        best = min(best, time.perf_counter() - start)
    assert idx.size == yaw.size == n_frames
    state_ticks = t_states // TICK_PERIOD_NS
    frame_ticks = t_frames // TICK_PERIOD_NS
    subset = 200
    start = time.perf_counter()
    anchor_argmin(frame_ticks[:subset], state_ticks)
    per_frame = (time.perf_counter() - start) / subset
    anchor_s = per_frame * n_frames
    print("## (a) throughput: 100 000 frames against 1 000 000 state samples")
    print()
    print("| method | time | |")
    print("|---|---:|---|")
    print(f"| ours: searchsorted + gap + interpolation | {best * 1e3:.1f} ms | best of 3 |")
    print(
        f"| anchor: argmin per image | {anchor_s:.1f} s | extrapolated from {subset} images "
        f"({per_frame * 1e3:.2f} ms each) |"
    )
    print(f"| ratio | {anchor_s / best:,.0f}× | |")
    rec = simulate(SimConfig(duration_s=600), np.random.default_rng(1))
    n = sum(t.tick_raw.size for t in rec.states)
    start = time.perf_counter()
    result = synchronise(rec.frames, rec.states, SyncConfig())
    full_s = time.perf_counter() - start
    print(
        f"| whole clock model (`synchronise`): 600 s flight, {n:,} samples, "
        f"{rec.frames.seq.size:,} frames | {full_s:.2f} s | {n / full_s:,.0f} samples/s |"
    )
    assert result.summary.frames == rec.frames.seq.size
    print()


def main(args: list[str]) -> int:
    if not args or "throughput" in args:
        throughput()
    if not args or "accuracy" in args:
        accuracy()
    return 0


def accuracy() -> None:
    print("## (b) accuracy on emulated acquisitions: not available yet")


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
