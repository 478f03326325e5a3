"""Sync without a GPIO tick: a simulated back-to-back streamer and log stream against truth."""

from __future__ import annotations

import numpy as np

from collector.sync.host_clock import METHOD, robust_line, synchronise_host_clock
from collector.sync.model import FrameTable, StateTable, SyncConfig
from schemas.wire import LOG_BLOCKS, TICK_PERIOD_NS

RANGE = next(spec for spec in LOG_BLOCKS if "range.front" in spec.variables)
HOST0 = 1_700_000_000_000_000_000


def _flight(
    rng: np.random.Generator, seconds: float = 40.0, delay_ms: float = 0.5
) -> tuple[FrameTable, tuple[StateTable], np.ndarray]:
    """(frames, states, true mid-exposure device ns) of a simulated CPX flight."""
    period = TICK_PERIOD_NS * (1 + 80e-6)
    t_log = np.arange(0.0, seconds * 1e9, 10e6)  # 100 Hz on the STM32
    ticks = np.floor(t_log / period).astype(np.int64) + 1
    host_log = HOST0 + t_log + rng.exponential(delay_ms * 1e6, t_log.size)
    values = {v: np.zeros(t_log.size) for v in RANGE.variables}
    values["range.front"] = np.floor(t_log / 1e6)  # range = ms since start: the truth readable
    states = StateTable(RANGE, ticks % (1 << 24), host_log.astype(np.int64), values)
    exposures, firsts, recvs, sizes = [], [], [], []
    t = 50e6
    while t < seconds * 1e9 - 1e9:
        size = int(rng.integers(3800, 4600))
        exposures.append(t + 4e6)  # 8 ms exposure
        first = t + 8e6 + 8e6 + 3.2e6 * np.ceil(size / 1020) + 0.4e6
        end = first + 0.2e6 * (size // 1020 + 2)
        firsts.append(first + rng.exponential(delay_ms * 1e6))
        recvs.append(end + rng.exponential(delay_ms * 1e6))
        sizes.append(size + 308)
        t = end + 0.2e6
    n = len(exposures)
    frames = FrameTable(
        seq=np.arange(n, dtype=np.int64),
        tick=np.full(n, -1, dtype=np.int64),
        host_ns=(HOST0 + np.asarray(recvs)).astype(np.int64),
        shift_px=np.full(n, np.nan),
        ok=np.ones(n, dtype=np.bool_),
        first_byte_ns=(HOST0 + np.asarray(firsts)).astype(np.int64),
        size_bytes=np.asarray(sizes, dtype=np.int64),
        mean_linear=np.full(n, 0.4),
    )
    return frames, (states,), np.asarray(exposures)


def test_robust_line_ignores_outliers() -> None:
    x = np.arange(50, dtype=float)
    y = 3 + 2 * x
    y[[5, 17]] += 1000
    line = robust_line(x, y)
    assert line is not None and abs(line.slope - 2) < 1e-9 and abs(line.intercept - 3) < 1e-6


def test_every_frame_matched_within_a_few_ms_of_its_true_exposure() -> None:
    frames, states, truth = _flight(np.random.default_rng(1))
    result = synchronise_host_clock(frames, states, SyncConfig())
    matched = [m for m in result.matches if m.matched]
    assert len(matched) == len(result.matches) > 500
    assert all(m.method == METHOD and m.uncertainty_ns is not None for m in matched)
    # the matched range is the state's "ms since start": it says when the state was sampled
    true_ms = truth[[m.frame_seq for m in matched]] / 1e6
    error_ms = np.abs(np.asarray([m.range_mm for m in matched], dtype=float) - true_ms)
    assert np.percentile(error_ms, 50) <= 5 and np.percentile(error_ms, 99) <= 9
    assert result.metadata["method"] == METHOD
    # end of exposure -> first byte: readout 8 ms + encoding ~16 ms + two sends
    assert 20 < float(result.metadata["readout_encode_ms"].split()[0]) < 30


def test_frames_before_the_state_log_or_undecoded_are_unmatched_and_say_why() -> None:
    frames, states, _truth = _flight(np.random.default_rng(2), seconds=10)
    ok = frames.ok.copy()
    ok[5] = False
    frames = FrameTable(
        frames.seq, frames.tick, frames.host_ns, frames.shift_px, ok,
        frames.first_byte_ns, frames.size_bytes, frames.mean_linear,
    )  # fmt: skip
    result = synchronise_host_clock(frames, states, SyncConfig())
    assert not result.matches[5].matched and result.matches[5].reason == "frame not decoded"
