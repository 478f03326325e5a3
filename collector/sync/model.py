"""Pure. The sync stage's data: ``SyncConfig`` (device ns unless named otherwise), the input tables,
the summary, and the engine's per-frame and per-epoch buffers."""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from enum import IntEnum

import numpy as np
from numpy.typing import NDArray

from collector.sync.clock import ClockLine, EpochRule
from collector.sync.exposure import AeModel
from collector.sync.latency import LatencyEstimate
from collector.sync.offset import OffsetDecision, OffsetRule
from schemas.wire import TICK_PERIOD_NS, LogBlockSpec

# a frame and a sample each placed somewhere in their 15 ms tick: the bound, σ = P·√(2/12)
GPIO_TICK_UNCERTAINTY_NS = round(TICK_PERIOD_NS * math.sqrt(2 / 12))

I64 = NDArray[np.int64]
F64 = NDArray[np.float64]

RANGE_VAR = "range.front"
STATUS_VAR = "mRange.rangeStatusFront"
YAW_CMD_VAR = "ctrltarget.yaw"
CTRL_YAW_VAR = "controller.yawRate"
POSE_VARS = ("stateEstimate.x", "stateEstimate.y", "stateEstimate.z", "stateEstimate.yaw")


@dataclass(frozen=True, slots=True)
class SyncConfig:
    """How frames are matched; every duration in device ns unless named otherwise."""

    max_gap_ns: int = 30_000_000  # no state within 30 ms (3 lost 100 Hz samples): unmatched
    latency_ns: int | None = (
        None  # None: estimate from the recording; set it for a calibrated drone
    )
    prior_latency_ns: int = 40_000_000  # used when the recording has too little turning
    latency_max_ns: int = 250_000_000  # latency search range [0, max]
    latency_step_ns: int = 1_000_000
    latency_pairs: int = 400  # turning frame pairs the latency is fitted on (the first ones)
    latency_window_frames: int = 1500  # ...found among the first frames (150 s at 10 frame/s)
    latency_min_pairs: int = 40
    latency_min_r2: float = 0.3
    latency_max_ci_ns: int = 10_000_000  # a wider 2-sigma interval (±5 ms): the prior
    # Stream-span latency (used when the image-motion fit declines): the GAP8 sends each chunk as
    # it is coded and latches the tick after the last one, so first chunk → latch is measured on
    # the host. A robust line span = a + b·entropy bytes over the calibration window gives each
    # frame latency = fixed + a + b·(bytes + one chunk): the first chunk's own coding time is the
    # one chunk the span misses. The fixed part is readout (8 ms, Himax HM01B0 at QVGA) − NINA
    # forwarding the final packet (~0.4 ms); half the frame's exposure is added to it.
    stream_fixed_ns: int = 7_600_000
    # The exposure (not on the wire): reconstructed from image brightness through the camera's
    # AE loop (collector.sync.exposure), or fixed for a drone with a set exposure.
    ae: AeModel = field(default_factory=AeModel)
    exposure_ns: int | None = None
    stream_chunk_bytes: int = 785  # mean non-final chunk (765–1024 B, mostly 770–800)
    stream_overhead_bytes: int = 308  # header (306 B) + footer in CameraFrame.size_bytes
    stream_min_frames: int = 20  # frames with a measured span needed to use them
    stream_plausible_ns: tuple[int, int] = (15_000_000, 60_000_000)  # else the spans are junk
    min_shift_px: float = 1.5  # a pair turns if the image moved at least this much
    max_pair_ticks: int = 20  # pairs further apart (dropped frames) are not used
    time_scale: float = 1.0  # device ns per host ns (the emulator's --time-scale K)
    nominal_tick_ns: int = TICK_PERIOD_NS
    segment_ticks: int = 64  # ≈ 1 s segments of the clock model
    window_ticks: int = 128  # each segment is fitted on ±2 s of samples
    reorder_ticks: int = 32  # a tick this far behind is a late packet, further is a new epoch
    consistency_ticks: int = 8  # a frame whose host time disagrees more is not in this epoch
    max_delay_ticks: int = 100  # ...unless late by at most this (1.5 s: a stalled host)
    max_drift_ppm: float = 10_000.0  # a fitted tick rate beyond ±1 %: bursty arrivals, refit
    frame_late_fraction: float = 0.05  # frames read late by a busy host (placement prior)
    anchor_ticks: int = 640  # tick 0's host time: one line over the epoch's first ~10 s
    hold_host_ns: int = 2_000_000_000  # how long (host ns) the camera may lag the radio online
    offset: OffsetRule = field(default_factory=OffsetRule)  # GAP8 − STM32 after a reboot

    def epoch_rule(self, modulus: int | None) -> EpochRule:
        return EpochRule(
            reorder_ticks=self.reorder_ticks,
            nominal_tick_ns=self.nominal_tick_ns,
            time_scale=self.time_scale,
            modulus=modulus,
            max_delay_ticks=self.max_delay_ticks,
        )


@dataclass(frozen=True, slots=True)
class SyncSummary:
    """What the ``sync`` metadata record and ``inspect`` report about a recording's clock."""

    tick_period_ns: float
    drift_ppm: float  # (period / 15 ms − 1) · 1e6
    sample_jitter_ns: float  # median host jitter of log samples (device ns)
    frame_jitter_ns: float
    latency: LatencyEstimate
    state_epochs: int
    camera_epochs: int
    frames: int
    matched: int
    snapped_fraction: float  # log samples placed on their 10 ms schedule
    dropped_states: int  # pre-sync tick 0, late beyond the reorder window, duplicates
    offsets: tuple[tuple[int, str], ...] = ()  # (STM32 epoch, its counter offset) from epoch 1

    def to_metadata(self) -> dict[str, str]:
        return {
            "method": "gpio_tick",
            "uncertainty_p99_ms": f"{GPIO_TICK_UNCERTAINTY_NS / 1e6:.2f}",
            "tick_period_ns": f"{self.tick_period_ns:.1f}",
            "drift_ppm": f"{self.drift_ppm:.1f}",
            "sample_jitter_ns": f"{self.sample_jitter_ns:.0f}",
            "frame_jitter_ns": f"{self.frame_jitter_ns:.0f}",
            "latency_ns": str(self.latency.latency_ns),
            "latency_source": self.latency.source.value,
            "latency_r2": f"{self.latency.r2:.3f}",
            "latency_pairs": str(self.latency.pairs),
            "latency_ci_ns": f"{self.latency.ci_low_ns:.0f}..{self.latency.ci_high_ns:.0f}",
            "state_epochs": str(self.state_epochs),
            "camera_epochs": str(self.camera_epochs),
            "frames": str(self.frames),
            "matched": str(self.matched),
            "snapped_fraction": f"{self.snapped_fraction:.3f}",
            "dropped_states": str(self.dropped_states),
        } | {f"counter_offset_epoch_{epoch}": text for epoch, text in self.offsets}


@dataclass(frozen=True, slots=True)
class StateTable:
    """One log block of a recording, in arrival order; values by full TOC name."""

    spec: LogBlockSpec
    tick_raw: I64  # the 24-bit tick as received
    host_ns: I64
    values: Mapping[str, F64]


@dataclass(frozen=True, slots=True)
class FrameTable:
    """The camera frames of a recording, in arrival order."""

    seq: I64
    tick: I64  # u64 trailer tick
    host_ns: I64
    shift_px: F64  # horizontal image motion since the previous frame (NaN: unknown)
    ok: NDArray[np.bool_]  # decoded fine and its tick is trustworthy
    first_byte_ns: I64 | None = None  # host time of the first entropy bytes (−1: unknown)
    size_bytes: I64 | None = None  # CameraFrame.size_bytes
    mean_linear: F64 | None = None  # mean linear intensity of the decoded image (NaN: unknown)


class Placement(IntEnum):
    """Where the engine is in placing one camera frame on its state epoch's clock."""

    PENDING = 0  # waiting for its state epoch to be known
    WAITING = 1  # assigned to an epoch, waiting for its segment
    PLACED = 2
    UNPLACED = 3  # no usable epoch: emitted unmatched
    OFFSET = 4  # its STM32 epoch's counter offset is not decided yet


@dataclass(slots=True)
class FrameState:
    """One camera frame as the engine buffers it, from arrival until its match is emitted."""

    rank: int
    seq: int
    tick: int
    host_ns: int
    shift_px: float
    ok: bool
    camera_epoch: int
    placement: Placement = Placement.PENDING
    state_epoch: int = -1
    latch_ns: float = math.nan
    consistent: bool = False
    span_ns: float = math.nan  # first entropy bytes → last bytes, device ns (NaN: unknown)
    entropy_bytes: float = math.nan  # JPEG size minus header and footer (NaN: unknown)
    ae_log: float = math.nan  # relative log exposure from the AE reconstruction
    late_read: bool = False  # its chunks' host times say the host read it late (see sync.epoch)
    clock_tick: int = -1  # its tick on the STM32 epoch's counter (tick − the epoch's offset)
    coarse_tick: float = math.nan  # the STM32 tick its host time points at (nearest sample)
    reason: str = ""  # why it is unmatched


@dataclass(slots=True)
class EpochState:
    """The buffers of one STM32 epoch."""

    index: int
    first_host_ns: int
    first_segment: int
    max_tick: int
    first_tick: int
    closed: bool = False
    anchor: float | None = None
    last_line: ClockLine | None = None
    next_segment: int = 0
    # samples not yet consolidated / consolidated (sorted by tick, host, block)
    pend: list[tuple[int, int, int, int]] = field(default_factory=list)
    tick: I64 = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    host: I64 = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    block: I64 = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    uid: I64 = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    arrival_host: list[int] = field(default_factory=list)
    arrival_tick: list[int] = field(default_factory=list)
    frames: list[FrameState] = field(default_factory=list)  # WAITING frames by (tick, rank)
    placed_frames: list[FrameState] = field(default_factory=list)  # for the segment windows
    refined: dict[int, list[tuple[int, int, int]]] = field(default_factory=dict)  # (t, tick, uid)
    offset: int | None = 0  # GAP8 − STM32 tick (0 for the first epoch); None: unknown
    decision: OffsetDecision | None = None  # None: not decided yet (epochs after the first)
    offset_frames: list[FrameState] = field(default_factory=list)  # waiting for the decision

    @property
    def offset_decided(self) -> bool:
        return self.index == 0 or self.decision is not None
