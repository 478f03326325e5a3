"""A small simulated drone clock for the sync tests and benchmarks (not the emulator).

GAP8 edges ``e_k = e_{k-1} + 15 ms·(1 + ppm) + Exp(jitter)``; STM32 log blocks on their own
exact 10/50 ms schedules; frames every ~100 ms whose tick is latched ``latency`` after exposure;
host receive times = device time / time_scale + offset + positive delays. Faults: packet loss,
duplicates, adjacent reordering, an STM32 reboot (ticks read 0 for 3.6 s, then restart).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from collector.sync import FrameTable, StateTable
from schemas.wire import LOG_BLOCKS, LOG_TICK_MODULUS, TICK_PERIOD_NS

I64 = NDArray[np.int64]
F64 = NDArray[np.float64]
HOST_OFFSET_NS = 1_700_000_000_000_000_000
GAIN_PX_PER_DEG = -3.7


@dataclass(frozen=True, slots=True)
class SimConfig:
    duration_s: float = 60.0
    drift_ppm: float = 80.0
    jitter_mean_ns: float = 40_000.0
    latency_ns: float = 45_000_000.0
    latency_sd_ns: float = 1_000_000.0
    frame_period_ns: float = 100_000_000.0
    radio_delay_ns: float = 1_000_000.0  # mean of the exponential radio delay
    time_scale: float = 1.0
    loss: float = 0.0
    duplicates: float = 0.0
    reorder: float = 0.0
    frame_drop: float = 0.0
    reboot_at_s: float | None = None
    start_tick: int = 0
    stall_every_s: float | None = None  # the host stops reading its sockets this often...
    stall_ns: float = 600_000_000.0  # ...for this long (host ns), then takes the backlog at once


@dataclass(frozen=True, slots=True)
class SimRecording:
    frames: FrameTable
    states: tuple[StateTable, ...]
    frame_exposure_ns: F64  # truth, device ns since the first reset pulse
    sample_true_ns: tuple[F64, ...]  # per block, aligned with the table rows
    latency_ns: float


def yaw_deg(t_ns: F64) -> F64:
    t = np.asarray(t_ns, dtype=np.float64) * 1e-9
    out: F64 = 40 * np.sin(2 * np.pi * t / 7.0) + 25 * np.sin(2 * np.pi * t / 2.3 + 1.0)
    return out


def simulate(cfg: SimConfig, rng: np.random.Generator) -> SimRecording:
    duration_ns = cfg.duration_s * 1e9
    n_edges = int(duration_ns / TICK_PERIOD_NS * 1.1) + 10
    steps = TICK_PERIOD_NS * (1 + cfg.drift_ppm * 1e-6) + rng.exponential(
        cfg.jitter_mean_ns, n_edges
    )
    edges = np.concatenate([[0.0], np.cumsum(steps)])
    reboot_ns = None if cfg.reboot_at_s is None else cfg.reboot_at_s * 1e9
    sync_ns = None if reboot_ns is None else reboot_ns + 3.6e9

    def stm32_tick(t: F64) -> I64:
        n = np.searchsorted(edges, t, side="right") - 1
        tick = n + cfg.start_tick
        if reboot_ns is not None and sync_ns is not None:
            first = np.searchsorted(edges, sync_ns, side="right") - 1
            tick = np.where(t >= reboot_ns, np.where(t < sync_ns, 0, n - first), tick)
        return tick.astype(np.int64)

    def to_host(t: F64, delay: F64) -> I64:
        host = np.rint(t / cfg.time_scale + delay)
        if cfg.stall_every_s is not None:
            # A stalled host (GIL, a loaded box) reads its backlog in one burst at the stall's
            # end, 20 µs apart: arrivals are only ever delayed, by up to the stall.
            every = cfg.stall_every_s * 1e9
            start = np.floor(host / every) * every + every / 2
            inside = (host >= start) & (host < start + cfg.stall_ns)
            host = np.where(inside, start + cfg.stall_ns + (host - start) * 0.001, host)
        return (HOST_OFFSET_NS + host).astype(np.int64)

    states = []
    truths = []
    for spec in LOG_BLOCKS:
        period = spec.period_ms * 1e6
        phase = rng.uniform(0.5e6, period)
        t: F64 = (phase + period * np.arange(int(duration_ns // period) - 1)).astype(np.float64)
        keep = rng.random(t.size) >= cfg.loss
        t = t[keep]
        tick = stm32_tick(t)
        delay = rng.exponential(cfg.radio_delay_ns, t.size) / cfg.time_scale
        host = to_host(t, delay)
        dup = rng.random(t.size) < cfg.duplicates
        idx = np.sort(np.concatenate([np.arange(t.size), np.flatnonzero(dup)]))
        t, tick, host = t[idx], tick[idx], host[idx] + (np.diff(idx, prepend=-1) == 0) * 200_000
        order = np.arange(t.size)
        swap = np.flatnonzero(rng.random(t.size - 1) < cfg.reorder)
        for i in swap:
            order[i], order[i + 1] = order[i + 1], order[i]
        t, tick = t[order], tick[order]
        host = np.sort(host)  # arrival order: host stamps increase, ticks may step back
        values = {name: _value(name, t, rng) for name in spec.variables}
        states.append(StateTable(spec, tick % LOG_TICK_MODULUS, host, values))
        truths.append(t)

    exposure = np.arange(0.3e9, duration_ns - 0.5e9, cfg.frame_period_ns)
    exposure = exposure + rng.uniform(0, 2e6, exposure.size)
    exposure = exposure[rng.random(exposure.size) >= cfg.frame_drop]
    latency = cfg.latency_ns + rng.normal(0, cfg.latency_sd_ns, exposure.size)
    latch = exposure + latency
    tick = (np.searchsorted(edges, latch, side="right") - 1 + cfg.start_tick).astype(np.int64)
    host = to_host(latch, rng.exponential(300_000, exposure.size) / cfg.time_scale)
    shift = GAIN_PX_PER_DEG * np.diff(yaw_deg(exposure), prepend=np.nan)
    shift = shift + rng.normal(0, 0.3, exposure.size)
    frames = FrameTable(
        seq=np.arange(exposure.size, dtype=np.int64),
        tick=tick,
        host_ns=host,
        shift_px=shift,
        ok=np.ones(exposure.size, dtype=np.bool_),
    )
    return SimRecording(frames, tuple(states), exposure, tuple(truths), cfg.latency_ns)


def _value(name: str, t: F64, rng: np.random.Generator) -> F64:
    if name == "stateEstimate.yaw":
        return (yaw_deg(t) + 180) % 360 - 180
    if name == "ctrltarget.yaw":  # d(yaw)/dt in deg/s
        x = t * 1e-9
        rate = 40 * 2 * np.pi / 7.0 * np.cos(2 * np.pi * x / 7.0)
        return np.round(rate + 25 * 2 * np.pi / 2.3 * np.cos(2 * np.pi * x / 2.3 + 1.0), 1)
    if name == "range.front":
        return np.round(1500 + 1000 * np.sin(t * 1e-9)).astype(np.float64)
    if name == "mRange.rangeStatusFront":
        return (t * 1e-9 % 5 < 0.2).astype(np.float64) * 2
    return rng.normal(0, 1, t.size)


def test_simulator_ticks_follow_the_clock() -> None:
    rec = simulate(SimConfig(duration_s=5), np.random.default_rng(1))
    true_ns = rec.sample_true_ns[0]
    period = np.polyfit(rec.states[0].tick_raw.astype(np.float64), true_ns, 1)[0]
    assert abs(period / TICK_PERIOD_NS - 1 - (80e-6 + 40_000 / TICK_PERIOD_NS)) < 2e-3


def test_a_stalled_host_reading_bursts_keeps_one_epoch_and_the_tick_rate() -> None:
    # Every 3 s the host stops reading for 0.6 s, then takes the backlog at once (a loaded box):
    # arrivals late by up to 0.6 s in bursts. Once this gave 11 epochs, a bogus rate, and
    # frames unmatched; the lower-envelope epochs and the rate guard keep the clock.
    from collector.sync import SyncConfig, synchronise

    cfg = SimConfig(duration_s=30, stall_every_s=3.0, stall_ns=600_000_000)
    rec = simulate(cfg, np.random.default_rng(3))
    result = synchronise(rec.frames, rec.states, SyncConfig())
    summary = result.summary
    true_ppm = (TICK_PERIOD_NS * (1 + cfg.drift_ppm * 1e-6) + cfg.jitter_mean_ns) / TICK_PERIOD_NS
    assert abs(summary.drift_ppm - (true_ppm - 1) * 1e6) < 500
    assert summary.state_epochs == 1
    assert summary.camera_epochs == 1
    assert summary.matched >= 0.95 * rec.frames.seq.size
    got = np.asarray([m.t_exposure_ns for m in result.matches if m.matched], dtype=np.float64)
    true = rec.frame_exposure_ns[[m.frame_seq for m in result.matches if m.matched]]
    assert float(np.median(np.abs(got - true))) < 15 * 1e6  # degraded, but on the right tick
