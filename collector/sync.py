"""Pure. Synchronising camera frames with the STM32 state stream on the GPIO tick clock.

Every image gets the drone's state at its *estimated exposure time* (``/sync/match``,
``schemas/json/SyncMatch.json``). The anchor, pulp-dronet's ``dataset_post_processing.py``, takes
``argmin |state_tick − image_tick|`` per image: a 15 ms quantum, no gap limit, blind to epochs and
to the trailer tick being latched *after* encoding. Here, per epoch:

1. ticks are unwrapped and split into epochs causally (:mod:`collector.sync_clock`);
2. each segment of ticks gets a robust local tick→host line, which places every log sample and
   frame inside its tick from its host receive time, and snaps log samples onto their block's
   10 ms STM32 schedule (:mod:`collector.sync_segment`);
3. the image latency (latch − exposure) is estimated from the recording by aligning horizontal
   image motion with the yaw change (:mod:`collector.sync_latency`), or configured;
4. each exposure is matched to the nearest state within ``max_gap_ns``
   (:mod:`collector.sync_match`); continuous values are interpolated, discrete ones are taken
   from the nearest sample.

One engine serves both uses: the recorder pushes messages as they arrive and polls (bounded
buffers; a message is emitted once the data it depends on is in), ``synchronise`` pushes a whole
recording and finishes. Every estimate depends only on a bounded window of the data, never on
arrival timing, so both give identical matches (``tests/collector/test_sync_online.py``).
"""

from __future__ import annotations

import bisect
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from enum import IntEnum

import numpy as np
from numpy.typing import NDArray

from collector.errors import SyncError
from collector.sync_clock import ClockLine, EpochRule, EpochTracker, fit_plausible_line
from collector.sync_exposure import AeModel, ExposureTracker, anchor_offset, exposure_ns
from collector.sync_latency import (
    LatencyEstimate,
    LatencySource,
    StreamLine,
    estimate_latency,
    fit_stream_line,
)
from collector.sync_match import SyncMatch, interpolate_at, match_nearest
from collector.sync_segment import SegmentInput, place_segment, window_line
from schemas.wire import LOG_TICK_MODULUS, TICK_PERIOD_NS, LogBlockSpec

I64 = NDArray[np.int64]
F64 = NDArray[np.float64]

RANGE_VAR = "range.front"
STATUS_VAR = "mRange.rangeStatusFront"
YAW_CMD_VAR = "ctrltarget.yaw"
CTRL_YAW_VAR = "controller.yawRate"
POSE_VARS = ("stateEstimate.x", "stateEstimate.y", "stateEstimate.z", "stateEstimate.yaw")
_EPOCH_AXIS_NS = 10**15  # separates epochs on one axis for the latency fit (11.6 days)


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
    # AE loop (collector.sync_exposure), or fixed for a drone with a set exposure.
    ae: AeModel = field(default_factory=AeModel)
    exposure_ns: int | None = None
    stream_chunk_bytes: int = 785  # mean non-final chunk (765–1024 B, mostly 770–800)
    stream_overhead_bytes: int = 308  # header (306 B) + footer in CameraFrame.size_bytes
    stream_min_frames: int = 20  # frames with a measured span needed to use them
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
    anchor_ticks: int = 640  # tick 0's host time: one line over the epoch's first ~10 s
    hold_host_ns: int = 2_000_000_000  # how long (host ns) the camera may lag the radio online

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

    def to_metadata(self) -> dict[str, str]:
        return {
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
        }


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


@dataclass(frozen=True, slots=True)
class SyncResult:
    matches: tuple[SyncMatch, ...]
    summary: SyncSummary
    engine: SyncEngine  # finished; ``refined_series`` gives the placed state times


def synchronise(frames: FrameTable, states: Sequence[StateTable], config: SyncConfig) -> SyncResult:
    """Offline: match every frame of a recording (the same engine as online, fed at once)."""
    engine = SyncEngine([t.spec for t in states], config)
    blocks = np.concatenate(
        [np.full(t.tick_raw.size, i, dtype=np.int64) for i, t in enumerate(states)]
        or [np.zeros(0, dtype=np.int64)]
    )
    hosts = np.concatenate([t.host_ns for t in states] or [np.zeros(0, dtype=np.int64)])
    rows = np.concatenate(
        [np.arange(t.tick_raw.size, dtype=np.int64) for t in states]
        or [np.zeros(0, dtype=np.int64)]
    )
    names = [t.spec.variables for t in states]
    columns = [
        [np.asarray(t.values[v], dtype=np.float64) for v in t.spec.variables] for t in states
    ]
    for i in np.lexsort((blocks, hosts)):
        b, r = int(blocks[i]), int(rows[i])
        table = states[b]
        values = tuple(float(col[r]) for col in columns[b])
        engine.push_state_values(b, int(table.tick_raw[r]), int(table.host_ns[r]), values)
    del names
    for j in range(frames.seq.size):
        engine.push_frame(
            int(frames.seq[j]),
            int(frames.tick[j]),
            int(frames.host_ns[j]),
            float(frames.shift_px[j]),
            bool(frames.ok[j]),
            first_byte_ns=-1 if frames.first_byte_ns is None else int(frames.first_byte_ns[j]),
            size_bytes=0 if frames.size_bytes is None else int(frames.size_bytes[j]),
            mean_linear=math.nan if frames.mean_linear is None else float(frames.mean_linear[j]),
        )
    matches = engine.finish()
    return SyncResult(tuple(matches), engine.summary(), engine)


class _Status(IntEnum):
    PENDING = 0  # waiting for its state epoch to be known
    WAITING = 1  # assigned to an epoch, waiting for its segment
    PLACED = 2
    UNPLACED = 3  # no usable epoch: emitted unmatched


@dataclass(slots=True)
class _Frame:
    rank: int
    seq: int
    tick: int
    host_ns: int
    shift_px: float
    ok: bool
    camera_epoch: int
    status: _Status = _Status.PENDING
    state_epoch: int = -1
    latch_ns: float = math.nan
    consistent: bool = False
    span_ns: float = math.nan  # first entropy bytes → last bytes, device ns (NaN: unknown)
    entropy_bytes: float = math.nan  # JPEG size minus header and footer (NaN: unknown)
    ae_log: float = math.nan  # relative log exposure from the AE reconstruction


@dataclass(slots=True)
class _Epoch:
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
    frames: list[_Frame] = field(default_factory=list)  # WAITING frames by (tick, rank)
    placed_frames: list[_Frame] = field(default_factory=list)  # for the segment windows
    refined: dict[int, list[tuple[int, int, int]]] = field(default_factory=dict)  # (t, tick, uid)


class SyncEngine:
    """Online matcher with bounded buffers; ``synchronise`` is this engine fed at once."""

    def __init__(self, blocks: Sequence[LogBlockSpec], config: SyncConfig) -> None:
        self.config = config
        self.blocks = tuple(blocks)
        self._block_index = {spec.name: i for i, spec in enumerate(self.blocks)}
        self._periods = tuple(spec.period_ms * 1_000_000 for spec in self.blocks)
        self._var_block: dict[str, tuple[int, int]] = {}
        for b, spec in enumerate(self.blocks):
            for col, name in enumerate(spec.variables):
                self._var_block.setdefault(name, (b, col))
        if RANGE_VAR not in self._var_block:
            names = [spec.name for spec in self.blocks]
            raise SyncError(
                f"no log block carries {RANGE_VAR!r} (blocks {names!r}); "
                "record with the default log blocks (schemas.wire.LOG_BLOCKS)"
            )
        self._primary = self._var_block[RANGE_VAR][0]
        self._state_epochs = EpochTracker(config.epoch_rule(LOG_TICK_MODULUS))
        self._camera_epochs = EpochTracker(config.epoch_rule(None))
        self._epochs: dict[int, _Epoch] = {}
        self._epoch_starts: list[tuple[int, int]] = []  # (first host, epoch)
        self._frames: dict[int, _Frame] = {}
        self._next_rank = 0
        self._assign_cursor = 0
        self._emit_cursor = 0
        self._calib_cursor = 0
        self._calib_pairs: list[tuple[float, float, float, int]] = []  # prev latch, latch, shift, e
        self._latency: LatencyEstimate | None = None
        self._stream_line: StreamLine | None = None
        self._exposure = ExposureTracker(config.ae)
        self._ae_offset = math.log(config.ae.typical_ns)
        if config.latency_ns is not None:
            self._latency = LatencyEstimate(
                config.latency_ns, LatencySource.CONFIGURED, math.nan, 0, math.nan
            )
        self._values: dict[int, tuple[float, ...]] = {}
        self._uid = 0
        self._dedup: dict[tuple[int, int, tuple[float, ...]], None] = {}
        self._dedup_floor = 0
        self._state_watermark = -(2**62)
        self._frame_watermark = -(2**62)
        self._dropped = 0
        self._stats_period: list[float] = []
        self._stats_jitter: list[float] = []
        self._stats_fjitter: list[float] = []
        self._snapped = 0
        self._placed_samples = 0
        self._camera_epoch_count = 0
        self._matched = 0
        self._emitted = 0
        self._finishing = False

    # ------------------------------------------------------------------------------ input
    def push_state(
        self, block: str, tick_raw: int, host_ns: int, values: Mapping[str, float]
    ) -> None:
        """One log packet of block ``block`` (``values`` by full TOC name)."""
        b = self._block_index.get(block)
        if b is None:
            return  # a block the matcher was not told about carries nothing it needs
        spec = self.blocks[b]
        row = tuple(float(values.get(name, math.nan)) for name in spec.variables)
        self.push_state_values(b, tick_raw, host_ns, row)

    def push_state_values(
        self, block: int, tick_raw: int, host_ns: int, row: tuple[float, ...]
    ) -> None:
        self._state_watermark = max(self._state_watermark, host_ns)
        previous_epoch = self._state_epochs.epoch
        tick, epoch, accepted = self._state_epochs.push(tick_raw, host_ns)
        if not accepted:
            self._dropped += 1
            return
        if epoch != previous_epoch:
            self._open_epoch(epoch, host_ns, tick)
        key = (block, tick, row)
        if key in self._dedup:  # a radio duplicate: same block, tick and values
            self._dropped += 1
            return
        self._dedup[key] = None
        if len(self._dedup) > 4096:
            floor = self._state_epochs.max_tick - self.config.reorder_ticks - 2
            self._dedup = {k: None for k in self._dedup if k[1] >= floor}
        ep = self._epochs[epoch]
        uid = self._uid
        self._uid += 1
        self._values[uid] = row
        ep.pend.append((tick, host_ns, block, uid))
        ep.arrival_host.append(host_ns)
        ep.arrival_tick.append(tick)
        ep.max_tick = max(ep.max_tick, tick)

    def push_frame(
        self,
        seq: int,
        tick: int,
        host_ns: int,
        shift_px: float,
        ok: bool,
        *,
        first_byte_ns: int = -1,
        size_bytes: int = 0,
        mean_linear: float = math.nan,
    ) -> None:
        """One camera frame (``tick`` −1 or ``ok`` False: it cannot be matched).

        ``first_byte_ns``: host time of its first entropy bytes (−1: unknown), ``size_bytes``
        the JPEG's size: together they give the frame's stream-span latency; ``mean_linear``
        (:func:`collector.sync_exposure.linear_mean` of the decoded image) its exposure.
        """
        self._frame_watermark = max(self._frame_watermark, host_ns)
        ok = ok and tick > 0
        camera_epoch = max(self._camera_epochs.epoch, 0)
        if ok:
            _, camera_epoch, _ = self._camera_epochs.push(tick, host_ns)
        frame = _Frame(self._next_rank, seq, tick, host_ns, shift_px, ok, camera_epoch)
        frame.ae_log = self._exposure.push(seq, mean_linear)
        entropy = size_bytes - self.config.stream_overhead_bytes
        if ok and entropy > 0:  # (the recorder hands its matcher decodable JPEGs only)
            frame.entropy_bytes = float(entropy)
            if 0 < first_byte_ns < host_ns:
                frame.span_ns = self.config.time_scale * (host_ns - first_byte_ns)
        self._frames[frame.rank] = frame
        self._next_rank += 1

    def _stream_latency(self, frame: _Frame) -> float:
        """Latch − mid-exposure of a frame from the stream line and its exposure (device ns)."""
        cfg = self.config
        line = self._stream_line
        assert line is not None
        encode = line.intercept_ns + line.slope_ns_per_byte * (
            frame.entropy_bytes + cfg.stream_chunk_bytes
        )
        latency = cfg.stream_fixed_ns + encode + self._exposure_of(frame) / 2
        return min(max(latency, 0.0), float(cfg.latency_max_ns))

    def _exposure_of(self, frame: _Frame) -> float:
        if self.config.exposure_ns is not None:
            return float(self.config.exposure_ns)
        return exposure_ns(frame.ae_log, self._ae_offset, self.config.ae)

    def _open_epoch(self, epoch: int, host_ns: int, tick: int) -> None:
        for ep in self._epochs.values():
            ep.closed = True
        first = (tick - self.config.reorder_ticks) // self.config.segment_ticks
        self._epochs[epoch] = _Epoch(epoch, host_ns, first, tick, tick, next_segment=first)
        self._epoch_starts.append((host_ns, epoch))

    # ------------------------------------------------------------------------------ output
    def poll(self) -> list[SyncMatch]:
        """Matches that became final since the last call, in frame order."""
        self._assign_frames()
        for ep in list(self._epochs.values()):
            self._run_segments(ep)
        self._calibrate()
        out = self._emit()
        if not self._finishing:
            self._prune()
        return out

    def finish(self) -> list[SyncMatch]:
        """Everything still buffered (the end of the recording)."""
        self._finishing = True
        for ep in self._epochs.values():
            ep.closed = True
        return self.poll()

    # ------------------------------------------------------------------------------ stages
    def _assign_frames(self) -> None:
        cfg = self.config
        while self._assign_cursor < self._next_rank:
            frame = self._frames[self._assign_cursor]
            if not self._finishing and frame.host_ns > self._state_watermark:
                return
            self._assign_cursor += 1
            epoch = -1
            for first_host, e in self._epoch_starts:
                if first_host <= frame.host_ns:
                    epoch = e
            frame.state_epoch = epoch
            if not frame.ok or epoch < 0:
                frame.status = _Status.UNPLACED
                continue
            ep = self._epochs[epoch]
            hosts = ep.arrival_host
            i = max(bisect.bisect_right(hosts, frame.host_ns) - 1, 0)
            elapsed = (frame.host_ns - hosts[i]) * cfg.time_scale / cfg.nominal_tick_ns
            expected = ep.arrival_tick[i] + elapsed
            if abs(frame.tick - expected) > cfg.window_ticks or frame.tick < (
                ep.first_segment * cfg.segment_ticks
            ):
                frame.status = _Status.UNPLACED
                continue
            frame.status = _Status.WAITING
            bisect.insort(ep.frames, frame, key=lambda f: (f.tick, f.rank))

    def _consolidate(self, ep: _Epoch) -> None:
        if not ep.pend:
            return
        add = np.asarray(ep.pend, dtype=np.int64).reshape(-1, 4)
        ep.pend.clear()
        tick = np.concatenate([ep.tick, add[:, 0]])
        host = np.concatenate([ep.host, add[:, 1]])
        block = np.concatenate([ep.block, add[:, 2]])
        uid = np.concatenate([ep.uid, add[:, 3]])
        order = np.lexsort((uid, block, host, tick))
        ep.tick, ep.host, ep.block, ep.uid = tick[order], host[order], block[order], uid[order]

    def _run_segments(self, ep: _Epoch) -> None:
        cfg = self.config
        s, w = cfg.segment_ticks, cfg.window_ticks
        self._consolidate(ep)
        if ep.anchor is None:
            # Extrapolating one 4 s window to tick 0 costs ~2 ms per 300 ticks of slope noise
            # (the 15 ms quantum is in the residuals); a 10 s line pins it to ~0.2 ms.
            end = ep.first_tick + cfg.anchor_ticks
            if not ep.closed and ep.max_tick < end + cfg.reorder_ticks:
                return
            z = int(np.searchsorted(ep.tick, end, "left"))
            if z < 8:
                z = ep.tick.size
            if z == 0:
                self._close_frames(ep)
                return
            line = fit_plausible_line(
                ep.tick[:z],
                ep.host[:z] - ep.first_host_ns,
                nominal_slope_ns=cfg.nominal_tick_ns / cfg.time_scale,
                max_drift_ppm=cfg.max_drift_ppm,
            )
            ep.anchor = line.intercept_ns
        while True:
            k = ep.next_segment
            lo_tick, hi_tick = k * s, (k + 1) * s
            if ep.closed and lo_tick > ep.max_tick:
                self._close_frames(ep)
                return
            if not ep.closed and ep.max_tick < hi_tick + w + cfg.reorder_ticks:
                return
            a = int(np.searchsorted(ep.tick, lo_tick - w, "left"))
            z = int(np.searchsorted(ep.tick, hi_tick + w, "left"))
            win_frames = [f for f in ep.placed_frames if lo_tick - w <= f.tick < lo_tick]
            split = bisect.bisect_left(ep.frames, hi_tick, key=lambda f: f.tick)
            core_frames = ep.frames[:split]
            window = win_frames + core_frames
            inp = SegmentInput(
                core_lo_tick=lo_tick,
                core_hi_tick=hi_tick,
                tick=ep.tick[a:z],
                host_ns=ep.host[a:z] - ep.first_host_ns,  # small numbers: float64 keeps ns
                block=ep.block[a:z],
                block_period_ns=self._periods,
                frame_tick=np.asarray([f.tick for f in window], dtype=np.int64),
                frame_host_ns=np.asarray([f.host_ns for f in window], dtype=np.int64)
                - ep.first_host_ns,
                anchor_host_ns=ep.anchor,
                previous_line=ep.last_line,
                time_scale=cfg.time_scale,
                nominal_tick_ns=cfg.nominal_tick_ns,
                consistency_ticks=cfg.consistency_ticks,
                max_late_ticks=cfg.max_delay_ticks,
                max_drift_ppm=cfg.max_drift_ppm,
            )
            if not self._frames_ready(inp, hi_tick, ep.first_host_ns):
                return
            res = place_segment(inp)
            ep.anchor, ep.last_line = res.anchor_host_ns, res.line
            ep.next_segment = k + 1
            uids = ep.uid[a:z][res.core_samples]
            ticks = ep.tick[a:z][res.core_samples]
            blocks = ep.block[a:z][res.core_samples]
            t_ns = np.rint(res.sample_t_ns).astype(np.int64)
            for b in range(len(self.blocks)):
                sel = blocks == b
                rows = list(
                    zip(t_ns[sel].tolist(), ticks[sel].tolist(), uids[sel].tolist(), strict=True)
                )
                ep.refined.setdefault(b, []).extend(rows)
            self._snapped += int(res.snapped.sum())
            self._placed_samples += int(res.core_samples.sum())
            if res.line.samples >= 8:
                self._stats_period.append(res.period_ns)
                self._stats_jitter.append(res.sample_jitter_ns)
                if math.isfinite(res.frame_jitter_ns):
                    self._stats_fjitter.append(res.frame_jitter_ns)
            for frame, latch, ok in zip(
                core_frames, res.frame_latch_ns.tolist(), res.frame_consistent.tolist(), strict=True
            ):
                frame.status, frame.latch_ns, frame.consistent = _Status.PLACED, latch, bool(ok)
                ep.placed_frames.append(frame)
            del ep.frames[:split]
            ep.placed_frames = [f for f in ep.placed_frames if f.tick >= hi_tick - w]

    def _frames_ready(self, inp: SegmentInput, hi_tick: int, origin_ns: int) -> bool:
        """Whether every frame that could be consistent with this segment has arrived."""
        if self._finishing:
            return True
        line = window_line(inp)
        slack = (max(self.config.consistency_ticks, self.config.max_delay_ticks) + 0.5) * (
            line.slope_ns
        )
        bound = origin_ns + line.intercept_ns + line.slope_ns * hi_tick + slack
        if self._state_watermark < bound:
            return False
        return (
            self._frame_watermark >= bound
            or self._state_watermark >= bound + self.config.hold_host_ns
        )

    def _close_frames(self, ep: _Epoch) -> None:
        for frame in ep.frames:
            frame.status = _Status.UNPLACED
        ep.frames = []

    def _decided(self, frame: _Frame, extra_ticks: int) -> bool:
        if frame.status == _Status.UNPLACED:
            return True
        if frame.status != _Status.PLACED:
            return False
        ep = self._epochs[frame.state_epoch]
        done = ep.closed and ep.next_segment * self.config.segment_ticks > ep.max_tick
        return done or ep.next_segment * self.config.segment_ticks > frame.tick + extra_ticks

    def _calibrate(self) -> None:
        cfg = self.config
        if self._latency is not None:
            return
        limit = cfg.latency_window_frames
        while self._calib_cursor < min(self._next_rank, limit):
            frame = self._frames[self._calib_cursor]
            if not self._decided(frame, 2) and not self._finishing:
                return
            prev = self._frames.get(frame.rank - 1)
            if prev is not None and self._pair_turns(prev, frame):
                self._calib_pairs.append(
                    (prev.latch_ns, frame.latch_ns, frame.shift_px, frame.state_epoch)
                )
            self._calib_cursor += 1
            if len(self._calib_pairs) >= cfg.latency_pairs:
                break
        if (
            len(self._calib_pairs) >= cfg.latency_pairs
            or self._calib_cursor >= limit
            or self._finishing
        ):
            self._latency = self._fit_latency()

    def _pair_turns(self, prev: _Frame, frame: _Frame) -> bool:
        cfg = self.config
        return (
            prev.status == _Status.PLACED
            and frame.status == _Status.PLACED
            and prev.consistent
            and frame.consistent
            and prev.state_epoch == frame.state_epoch
            and 0 < frame.tick - prev.tick <= cfg.max_pair_ticks
            and math.isfinite(frame.shift_px)
            and abs(frame.shift_px) >= cfg.min_shift_px
        )

    def _fit_latency(self) -> LatencyEstimate:
        """Image motion when confident, else the frames' stream spans, else the prior."""
        image = self._fit_image_latency()
        if image.source is LatencySource.ESTIMATED:
            return image
        window = [
            f
            for rank in range(min(self._calib_cursor, self._next_rank))
            if (f := self._frames.get(rank)) is not None
        ]
        line = fit_stream_line(
            np.asarray([f.entropy_bytes for f in window], dtype=np.float64),
            np.asarray([f.span_ns for f in window], dtype=np.float64),
            min_frames=self.config.stream_min_frames,
        )
        if line is None:
            return image
        self._stream_line = line
        self._ae_offset = anchor_offset(
            np.asarray([f.ae_log for f in window], dtype=np.float64), self.config.ae
        )
        sized = [f for f in window if math.isfinite(f.entropy_bytes)]
        values = np.asarray([self._stream_latency(f) for f in sized], dtype=np.float64)
        return LatencyEstimate(
            round(float(np.median(values))),
            LatencySource.STREAM,
            image.r2,
            line.frames,
            math.nan,
            float(np.percentile(values, 2.5)),
            float(np.percentile(values, 97.5)),
        )

    def _frame_latency(self, frame: _Frame) -> float:
        assert self._latency is not None
        if self._latency.source is LatencySource.STREAM and math.isfinite(frame.entropy_bytes):
            return self._stream_latency(frame)
        return float(self._latency.latency_ns)

    def _fit_image_latency(self) -> LatencyEstimate:
        cfg = self.config
        yaw_var = self._var_block.get(POSE_VARS[3])
        if yaw_var is None or not self._calib_pairs:
            return LatencyEstimate(
                cfg.prior_latency_ns,
                LatencySource.PRIOR,
                math.nan,
                len(self._calib_pairs),
                math.nan,
            )
        b, col = yaw_var
        t_parts, y_parts = [], []
        for ep in self._epochs.values():
            rows = sorted(ep.refined.get(b, []))
            if rows:
                t_parts.append(
                    np.asarray([r[0] for r in rows], dtype=np.float64) + ep.index * _EPOCH_AXIS_NS
                )
                y_parts.append(
                    np.asarray([self._values[r[2]][col] for r in rows], dtype=np.float64)
                )
        if not t_parts:
            return LatencyEstimate(
                cfg.prior_latency_ns,
                LatencySource.PRIOR,
                math.nan,
                len(self._calib_pairs),
                math.nan,
            )
        pairs = np.asarray(self._calib_pairs, dtype=np.float64)
        axis = pairs[:, 3] * _EPOCH_AXIS_NS
        return estimate_latency(
            pairs[:, 0] + axis,
            pairs[:, 1] + axis,
            pairs[:, 2],
            np.concatenate(t_parts),
            np.concatenate(y_parts),
            max_latency_ns=cfg.latency_max_ns,
            step_ns=cfg.latency_step_ns,
            prior_ns=cfg.prior_latency_ns,
            min_pairs=cfg.latency_min_pairs,
            min_r2=cfg.latency_min_r2,
            max_ci_ns=cfg.latency_max_ci_ns,
        )

    def _emit(self) -> list[SyncMatch]:
        if self._latency is None:
            return []
        gap_ticks = -(-self.config.max_gap_ns // self.config.nominal_tick_ns) + 2
        ready: list[_Frame] = []
        while self._emit_cursor < self._next_rank:
            frame = self._frames[self._emit_cursor]
            if not self._finishing and not self._decided(frame, gap_ticks):
                break
            ready.append(frame)
            self._emit_cursor += 1
        if not ready:
            return []
        return self._match(ready)

    def _match(self, ready: list[_Frame]) -> list[SyncMatch]:
        assert self._latency is not None
        cfg = self.config
        nominal = cfg.nominal_tick_ns
        result: dict[int, SyncMatch] = {}
        by_epoch: dict[int, list[_Frame]] = {}
        for frame in ready:
            if frame.status == _Status.PLACED and frame.consistent:
                by_epoch.setdefault(frame.state_epoch, []).append(frame)
            else:
                # Not placed on a state clock: the nominal tick is all we know.
                t_e = max(frame.tick, 0) * nominal + nominal / 2 - self._frame_latency(frame)
                result[frame.rank] = SyncMatch(
                    frame.seq, frame.tick, frame.camera_epoch, False, round(t_e), frame.host_ns
                )
        for epoch, frames in by_epoch.items():
            for frame, match in zip(
                frames, self._match_epoch(self._epochs[epoch], frames), strict=True
            ):
                result[frame.rank] = match
        out = [result[f.rank] for f in ready]
        self._emitted += len(out)
        self._matched += sum(m.matched for m in out)
        return out

    def _block_series(self, ep: _Epoch, b: int) -> tuple[I64, I64, I64]:
        rows = sorted(ep.refined.get(b, []))
        arr = np.asarray(rows, dtype=np.int64).reshape(-1, 3)
        return arr[:, 0], arr[:, 1], arr[:, 2]

    def _column(self, uids: I64, var: str) -> F64:
        _, col = self._var_block[var]
        return np.asarray([self._values[u][col] for u in uids.tolist()], dtype=np.float64)

    def _match_epoch(self, ep: _Epoch, frames: list[_Frame]) -> list[SyncMatch]:
        cfg = self.config
        gap = cfg.max_gap_ns
        latency = np.asarray([self._frame_latency(f) for f in frames], dtype=np.float64)
        t_e = np.rint(np.asarray([f.latch_ns for f in frames]) - latency).astype(np.int64)
        t_p, tick_p, uid_p = self._block_series(ep, self._primary)
        idx = match_nearest(t_e, t_p, gap)
        found = idx >= 0
        near = np.where(found, idx, 0)
        series: dict[str, F64] = {}
        for var in (RANGE_VAR, STATUS_VAR):
            series[var] = self._column(uid_p[near], var) if t_p.size else np.full(t_e.size, np.nan)
        for var in (YAW_CMD_VAR, CTRL_YAW_VAR, *POSE_VARS):
            if var not in self._var_block:
                series[var] = np.full(t_e.size, np.nan)
                continue
            b, _ = self._var_block[var]
            t_b, _, uid_b = self._block_series(ep, b)
            values = self._column(uid_b, var)
            series[var] = interpolate_at(t_e, t_b, values, gap, angle_deg=var == POSE_VARS[3])
        out = []
        for j, frame in enumerate(frames):
            if not found[j]:
                out.append(
                    SyncMatch(
                        frame.seq, frame.tick, frame.camera_epoch, False, int(t_e[j]), frame.host_ns
                    )
                )
                continue
            t_state = int(t_p[idx[j]])
            out.append(
                SyncMatch(
                    frame_seq=frame.seq,
                    frame_tick=frame.tick,
                    epoch=frame.camera_epoch,
                    matched=True,
                    t_exposure_ns=int(t_e[j]),
                    host_receive_ns=frame.host_ns,
                    t_state_ns=t_state,
                    residual_ns=t_state - int(t_e[j]),
                    state_tick=int(tick_p[idx[j]]),
                    range_mm=_int_or_none(series[RANGE_VAR][j]),
                    range_status=_int_or_none(series[STATUS_VAR][j]),
                    yaw_rate_cmd_dps=_float_or_none(series[YAW_CMD_VAR][j]),
                    controller_yaw_rate_dps=_float_or_none(series[CTRL_YAW_VAR][j]),
                    x_m=_float_or_none(series[POSE_VARS[0]][j]),
                    y_m=_float_or_none(series[POSE_VARS[1]][j]),
                    z_m=_float_or_none(series[POSE_VARS[2]][j]),
                    yaw_deg=_float_or_none(series[POSE_VARS[3]][j]),
                )
            )
        return out

    def _prune(self) -> None:
        """Drop what no future match can need (the bounded-buffer part of being online)."""
        cfg = self.config
        latency = cfg.latency_max_ns
        if self._latency is not None and self._latency.source is not LatencySource.STREAM:
            latency = self._latency.latency_ns  # per-frame stream latencies: at most the max
        pending = [self._frames[r] for r in range(self._emit_cursor, self._next_rank)]
        for ep in self._epochs.values():
            if ep.last_line is None or ep.anchor is None:
                continue
            start_tick = ep.next_segment * cfg.segment_ticks - cfg.window_ticks
            line = ep.last_line
            oldest = cfg.time_scale * (line.intercept_ns + line.slope_ns * start_tick - ep.anchor)
            for f in pending:
                if f.state_epoch == ep.index and f.status == _Status.PLACED:
                    oldest = min(oldest, f.latch_ns)
            floor = oldest - latency - cfg.max_gap_ns - 4 * cfg.nominal_tick_ns
            if self._latency is None:
                # the latency fit reads the whole calibration window (bounded by
                # latency_window_frames): pruning it would change its float sums
                floor = -math.inf
            for b, rows in ep.refined.items():
                if rows and rows[0][0] < floor:
                    for r in rows:
                        if r[0] < floor:
                            self._values.pop(r[2], None)
                    ep.refined[b] = [r for r in rows if r[0] >= floor]
            if len(ep.arrival_host) > 8192:
                del ep.arrival_host[:-4096]
                del ep.arrival_tick[:-4096]
            drop = int(np.searchsorted(ep.tick, start_tick, "left"))
            if drop:
                ep.tick, ep.host = ep.tick[drop:], ep.host[drop:]
                ep.block, ep.uid = ep.block[drop:], ep.uid[drop:]
        for rank in [rank for rank in self._frames if rank < self._emit_cursor - 1]:
            del self._frames[rank]

    # ------------------------------------------------------------------------------ report
    def summary(self) -> SyncSummary:
        cfg = self.config
        latency = self._latency or LatencyEstimate(
            cfg.prior_latency_ns, LatencySource.PRIOR, math.nan, 0, math.nan
        )
        period = float(np.median(self._stats_period)) if self._stats_period else math.nan
        return SyncSummary(
            tick_period_ns=period,
            drift_ppm=(period / cfg.nominal_tick_ns - 1.0) * 1e6,
            sample_jitter_ns=float(np.median(self._stats_jitter))
            if self._stats_jitter
            else math.nan,
            frame_jitter_ns=float(np.median(self._stats_fjitter))
            if self._stats_fjitter
            else math.nan,
            latency=latency,
            state_epochs=len(self._epoch_starts),
            camera_epochs=max(self._camera_epochs.epoch + 1, 0),
            frames=self._emitted,
            matched=self._matched,
            snapped_fraction=self._snapped / self._placed_samples if self._placed_samples else 0.0,
            dropped_states=self._dropped,
        )

    def refined_series(self, block: str) -> tuple[I64, I64, I64]:
        """(epoch, device ns, tick) of one block's placed samples still buffered (all, offline)."""
        b = self._block_index[block]
        parts = []
        for ep in self._epochs.values():
            t, tick, _ = self._block_series(ep, b)
            parts.append((np.full(t.size, ep.index, dtype=np.int64), t, tick))
        if not parts:
            empty = np.zeros(0, dtype=np.int64)
            return empty, empty, empty
        return (
            np.concatenate([p[0] for p in parts]),
            np.concatenate([p[1] for p in parts]),
            np.concatenate([p[2] for p in parts]),
        )

    def buffered(self) -> int:
        """How many messages the engine holds (for tests of boundedness)."""
        samples = sum(ep.tick.size + len(ep.pend) for ep in self._epochs.values())
        refined = sum(len(r) for ep in self._epochs.values() for r in ep.refined.values())
        return samples + refined + len(self._frames)


def _int_or_none(value: float) -> int | None:
    return round(value) if math.isfinite(value) else None


def _float_or_none(value: float) -> float | None:
    return float(value) if math.isfinite(value) else None
