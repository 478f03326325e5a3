"""Pure. Camera frames matched to the STM32 state at their estimated exposure (``/sync/match``): the
orchestration (:class:`SyncEngine`, :func:`synchronise`) of clock, latency and match stages."""

from __future__ import annotations

import bisect
import math
from collections.abc import Mapping, Sequence

import numpy as np

from collector.errors import SyncError
from collector.sync.calibrate import EPOCH_AXIS_NS, LatencyModel
from collector.sync.clock import EpochTracker
from collector.sync.epoch import EpochClock, ReadCheck, consolidate
from collector.sync.exposure import ExposureTracker
from collector.sync.latency import LatencyEstimate, LatencySource
from collector.sync.match import SyncMatch, block_series, match_epoch
from collector.sync.model import (
    F64,
    I64,
    POSE_VARS,
    RANGE_VAR,
    EpochState,
    FrameState,
    Placement,
    SyncConfig,
    SyncSummary,
)
from collector.sync.reboot import decide, offset_ready
from schemas.wire import LOG_TICK_MODULUS, LogBlockSpec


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
        self._epochs: dict[int, EpochState] = {}
        self._epoch_starts: list[tuple[int, int]] = []  # (first host, epoch)
        self._frames: dict[int, FrameState] = {}
        self._next_rank = 0
        self._assign_cursor = 0
        self._emit_cursor = 0
        self._clock = EpochClock(config, self._periods)
        self._latency = LatencyModel(config)
        self._exposure = ExposureTracker(config.ae)
        self._reads = ReadCheck()
        self._values: dict[int, tuple[float, ...]] = {}
        self._uid = 0
        self._dedup: dict[tuple[int, int, tuple[float, ...]], None] = {}
        self._dedup_floor = 0
        self._state_watermark = -(2**62)
        self._frame_watermark = -(2**62)
        self._dropped = 0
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
        tick, epoch, accepted = self._state_epochs.push(tick_raw, host_ns)
        if not accepted:
            self._dropped += 1
            return
        if epoch not in self._epochs:  # its first tick (a tick 0 may have begun it)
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
        (:func:`collector.sync.exposure.linear_mean` of the decoded image) its exposure.
        """
        self._frame_watermark = max(self._frame_watermark, host_ns)
        ok = ok and tick > 0
        camera_epoch = max(self._camera_epochs.epoch, 0)
        if ok:
            _, camera_epoch, _ = self._camera_epochs.push(tick, host_ns)
        frame = FrameState(self._next_rank, seq, tick, host_ns, shift_px, ok, camera_epoch)
        frame.ae_log = self._exposure.push(tick if ok else -1, mean_linear)
        entropy = size_bytes - self.config.stream_overhead_bytes
        if ok and entropy > 0:  # (the recorder hands its matcher decodable JPEGs only)
            frame.entropy_bytes = float(entropy)
            if 0 < first_byte_ns < host_ns:
                frame.span_ns = self.config.time_scale * (host_ns - first_byte_ns)
            if 0 < first_byte_ns <= host_ns:
                span = self.config.time_scale * (host_ns - first_byte_ns)
                frame.late_read = self._reads.late(frame.entropy_bytes, span)
        self._frames[frame.rank] = frame
        self._next_rank += 1

    def _open_epoch(self, epoch: int, host_ns: int, tick: int) -> None:
        for ep in self._epochs.values():
            ep.closed = True
        first = (tick - self.config.reorder_ticks) // self.config.segment_ticks
        self._epochs[epoch] = EpochState(
            epoch, host_ns, first, tick, tick, next_segment=first, offset=0 if epoch == 0 else None
        )
        self._epoch_starts.append((host_ns, epoch))

    # ------------------------------------------------------------------------------ output
    def poll(self) -> list[SyncMatch]:
        """Matches that became final since the last call, in frame order."""
        self._assign_frames()
        while True:
            for ep in list(self._epochs.values()):
                self._clock.run(
                    ep,
                    finishing=self._finishing,
                    state_watermark=self._state_watermark,
                    frame_watermark=self._frame_watermark,
                )
            if not self._decide_offsets():
                break
        self._latency.calibrate(
            self._frames,
            self._next_rank,
            lambda frame: self._decided(frame, 2),
            self._finishing,
            self._yaw_series,
        )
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
                frame.placement = Placement.UNPLACED
                frame.reason = "no tick (damaged frame)" if not frame.ok else "before the state log"
                continue
            ep = self._epochs[epoch]
            hosts = ep.arrival_host
            i = max(bisect.bisect_right(hosts, frame.host_ns) - 1, 0)
            elapsed = (frame.host_ns - hosts[i]) * self.config.time_scale
            frame.coarse_tick = ep.arrival_tick[i] + elapsed / self.config.nominal_tick_ns
            if not ep.offset_decided:
                frame.placement = Placement.OFFSET
                ep.offset_frames.append(frame)
                continue
            self._place_on(ep, frame)

    def _place_on(self, ep: EpochState, frame: FrameState) -> None:
        """Queue a frame for its segment on ``ep``'s counter, or say why it cannot be."""
        cfg = self.config
        frame.placement = Placement.UNPLACED
        if ep.offset is None:
            refused = ep.decision.describe() if ep.decision is not None else "unknown"
            frame.reason = f"STM32 reboot: counter offset {refused}"
            return
        frame.clock_tick = frame.tick - ep.offset
        if abs(frame.clock_tick - frame.coarse_tick) > cfg.window_ticks:
            frame.reason = "its tick disagrees with the STM32 clock"
            return
        if frame.clock_tick < ep.first_segment * cfg.segment_ticks:
            frame.reason = "before the first tick of its STM32 epoch"
            return
        if frame.clock_tick < ep.next_segment * cfg.segment_ticks:
            # Its segment was placed before it arrived (online only: the camera lagged the
            # radio by more than the hold, e.g. a decoder behind): unmatched, as offline
            # cannot be equalled.
            frame.reason = "arrived after its segment was placed"
            return
        frame.placement = Placement.WAITING
        bisect.insort(ep.frames, frame, key=lambda f: (f.clock_tick, f.rank))

    def _decide_offsets(self) -> bool:
        """Decide the counter offset of the next epochs whose data is in; True if any was."""
        done = True  # every earlier epoch placed: the reference phases are final
        progress = False
        for index in sorted(self._epochs):
            ep = self._epochs[index]
            if not ep.offset_decided:
                if not done or not offset_ready(ep, self.config, self._no_more_frames(index)):
                    return progress
                consolidate(ep)
                ep.decision = decide(ep, np.asarray(self._clock.reference), self.config)
                ep.offset = ep.decision.offset
                for frame in ep.offset_frames:
                    self._place_on(ep, frame)
                ep.offset_frames = []
                progress = True
            done = done and ep.closed and ep.next_segment * self.config.segment_ticks > ep.max_tick
        return progress

    def _no_more_frames(self, index: int) -> bool:
        """Whether every frame of epoch ``index`` has been assigned."""
        if self._finishing:
            return True
        later = [host for host, e in self._epoch_starts if e > index]
        if not later:
            return False
        end = min(later)
        hold = self.config.hold_host_ns
        return self._frame_watermark >= end or self._state_watermark >= end + hold

    def _decided(self, frame: FrameState, extra_ticks: int) -> bool:
        if frame.placement == Placement.UNPLACED:
            return True
        if frame.placement != Placement.PLACED:
            return False
        ep = self._epochs[frame.state_epoch]
        done = ep.closed and ep.next_segment * self.config.segment_ticks > ep.max_tick
        return done or ep.next_segment * self.config.segment_ticks > frame.clock_tick + extra_ticks

    def _yaw_series(self) -> tuple[F64, F64] | None:
        """The placed pose-yaw samples of every epoch on one axis (for the latency fit)."""
        yaw_var = self._var_block.get(POSE_VARS[3])
        if yaw_var is None:
            return None
        b, col = yaw_var
        t_parts, y_parts = [], []
        for ep in self._epochs.values():
            rows = sorted(ep.refined.get(b, []))
            if rows:
                t_parts.append(
                    np.asarray([r[0] for r in rows], dtype=np.float64) + ep.index * EPOCH_AXIS_NS
                )
                y_parts.append(
                    np.asarray([self._values[r[2]][col] for r in rows], dtype=np.float64)
                )
        if not t_parts:
            return None
        return np.concatenate(t_parts), np.concatenate(y_parts)

    def _emit(self) -> list[SyncMatch]:
        if not self._latency.frozen:
            return []
        gap_ticks = -(-self.config.max_gap_ns // self.config.nominal_tick_ns) + 2
        ready: list[FrameState] = []
        while self._emit_cursor < self._next_rank:
            frame = self._frames[self._emit_cursor]
            if not self._finishing and not self._decided(frame, gap_ticks):
                break
            ready.append(frame)
            self._emit_cursor += 1
        if not ready:
            return []
        return self._match(ready)

    def _match(self, ready: list[FrameState]) -> list[SyncMatch]:
        cfg = self.config
        nominal = cfg.nominal_tick_ns
        result: dict[int, SyncMatch] = {}
        by_epoch: dict[int, list[FrameState]] = {}
        for frame in ready:
            if frame.placement == Placement.PLACED and frame.consistent:
                by_epoch.setdefault(frame.state_epoch, []).append(frame)
            else:
                # Not placed on a state clock: the nominal tick is all we know.
                t_e = (
                    max(frame.tick, 0) * nominal + nominal / 2 - self._latency.frame_latency(frame)
                )
                placed = frame.placement == Placement.PLACED
                result[frame.rank] = SyncMatch(
                    frame.seq,
                    frame.tick,
                    frame.camera_epoch,
                    False,
                    round(t_e),
                    frame.host_ns,
                    state_epoch=frame.state_epoch if frame.state_epoch >= 0 else None,
                    reason="its host time disagrees with its tick" if placed else frame.reason,
                )
        for epoch, frames in by_epoch.items():
            matches = match_epoch(
                self._epochs[epoch],
                frames,
                np.asarray([self._latency.frame_latency(f) for f in frames], dtype=np.float64),
                primary_block=self._primary,
                var_block=self._var_block,
                values=self._values,
                max_gap_ns=cfg.max_gap_ns,
            )
            for frame, match in zip(frames, matches, strict=True):
                result[frame.rank] = match
        out = [result[f.rank] for f in ready]
        self._emitted += len(out)
        self._matched += sum(m.matched for m in out)
        return out

    def _prune(self) -> None:
        """Drop what no future match can need (the bounded-buffer part of being online)."""
        cfg = self.config
        latency = self._latency.max_latency_ns()
        pending = [self._frames[r] for r in range(self._emit_cursor, self._next_rank)]
        for ep in self._epochs.values():
            if ep.last_line is None or ep.anchor is None:
                continue
            start_tick = ep.next_segment * cfg.segment_ticks - cfg.window_ticks
            line = ep.last_line
            oldest = cfg.time_scale * (line.intercept_ns + line.slope_ns * start_tick - ep.anchor)
            for f in pending:
                if f.state_epoch == ep.index and f.placement == Placement.PLACED:
                    oldest = min(oldest, f.latch_ns)
            floor = oldest - latency - cfg.max_gap_ns - 4 * cfg.nominal_tick_ns
            if not self._latency.frozen:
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
        latency = self._latency.estimate or LatencyEstimate(
            cfg.prior_latency_ns, LatencySource.PRIOR, math.nan, 0, math.nan
        )
        clock = self._clock
        period = float(np.median(clock.stats_period)) if clock.stats_period else math.nan
        return SyncSummary(
            tick_period_ns=period,
            drift_ppm=(period / cfg.nominal_tick_ns - 1.0) * 1e6,
            sample_jitter_ns=float(np.median(clock.stats_jitter))
            if clock.stats_jitter
            else math.nan,
            frame_jitter_ns=float(np.median(clock.stats_fjitter))
            if clock.stats_fjitter
            else math.nan,
            latency=latency,
            state_epochs=len(self._epoch_starts),
            camera_epochs=max(self._camera_epochs.epoch + 1, 0),
            frames=self._emitted,
            matched=self._matched,
            snapped_fraction=clock.snapped / clock.placed_samples if clock.placed_samples else 0.0,
            dropped_states=self._dropped,
            offsets=tuple(
                (ep.index, ep.decision.describe())
                for ep in self._epochs.values()
                if ep.decision is not None
            ),
        )

    def refined_series(self, block: str) -> tuple[I64, I64, I64]:
        """(epoch, device ns, tick) of one block's placed samples still buffered (all, offline)."""
        b = self._block_index[block]
        parts = []
        for ep in self._epochs.values():
            t, tick, _ = block_series(ep, b)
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
