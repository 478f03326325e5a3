"""Pure. The sync engine's latency stage (latch − mid-exposure per frame): fitted once over a
bounded calibration window, then frozen, so online and offline agree; ``latency_ns`` bypasses it."""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping

import numpy as np

from collector.sync.exposure import anchor_offset, exposure_ns
from collector.sync.latency import (
    LatencyEstimate,
    LatencySource,
    StreamLine,
    estimate_latency,
    fit_stream_line,
)
from collector.sync.model import F64, FrameState, Placement, SyncConfig

EPOCH_AXIS_NS = 10**15  # separates epochs on one axis for the latency fit (11.6 days)

# (device ns on the epoch axis, yaw deg) of the placed pose samples so far, or None
YawSeries = Callable[[], tuple[F64, F64] | None]


class LatencyModel:
    """Collects calibration pairs as frames are placed, fits once, then gives per-frame latency."""

    def __init__(self, config: SyncConfig) -> None:
        self.config = config
        self.estimate: LatencyEstimate | None = None
        if config.latency_ns is not None:
            self.estimate = LatencyEstimate(
                config.latency_ns, LatencySource.CONFIGURED, math.nan, 0, math.nan
            )
        self.cursor = 0  # frames (by rank) looked at for calibration
        self._pairs: list[tuple[float, float, float, int]] = []  # prev latch, latch, shift, e
        self._stream_line: StreamLine | None = None
        self._ae_offset = math.log(config.ae.typical_ns)

    @property
    def frozen(self) -> bool:
        return self.estimate is not None

    def calibrate(
        self,
        frames: Mapping[int, FrameState],
        next_rank: int,
        decided: Callable[[FrameState], bool],
        finishing: bool,
        yaw_series: YawSeries,
    ) -> None:
        """Take the frames whose placement is final into the window; fit when it is complete."""
        cfg = self.config
        if self.estimate is not None:
            return
        limit = cfg.latency_window_frames
        while self.cursor < min(next_rank, limit):
            frame = frames[self.cursor]
            if not decided(frame) and not finishing:
                return
            prev = frames.get(frame.rank - 1)
            if prev is not None and self._pair_turns(prev, frame):
                self._pairs.append(
                    (prev.latch_ns, frame.latch_ns, frame.shift_px, frame.state_epoch)
                )
            self.cursor += 1
            if len(self._pairs) >= cfg.latency_pairs:
                break
        if len(self._pairs) >= cfg.latency_pairs or self.cursor >= limit or finishing:
            window = [
                f
                for rank in range(min(self.cursor, next_rank))
                if (f := frames.get(rank)) is not None
            ]
            self.estimate = self._fit(window, yaw_series)

    def frame_latency(self, frame: FrameState) -> float:
        """Latch − mid-exposure of one frame (device ns); only once the model is frozen."""
        assert self.estimate is not None
        if self.estimate.source is LatencySource.STREAM and math.isfinite(frame.entropy_bytes):
            return self._stream_latency(frame)
        return float(self.estimate.latency_ns)

    def max_latency_ns(self) -> float:
        """The largest latency a future frame can get (for pruning the state buffers)."""
        if self.estimate is None or self.estimate.source is LatencySource.STREAM:
            return float(self.config.latency_max_ns)  # per-frame stream latencies: at most this
        return float(self.estimate.latency_ns)

    def _pair_turns(self, prev: FrameState, frame: FrameState) -> bool:
        cfg = self.config
        return (
            prev.placement == Placement.PLACED
            and frame.placement == Placement.PLACED
            and prev.consistent
            and frame.consistent
            and prev.state_epoch == frame.state_epoch
            and 0 < frame.tick - prev.tick <= cfg.max_pair_ticks
            and math.isfinite(frame.shift_px)
            and abs(frame.shift_px) >= cfg.min_shift_px
        )

    def _fit(self, window: list[FrameState], yaw_series: YawSeries) -> LatencyEstimate:
        """The frames' stream spans, else image motion when confident, else the prior.

        The stream span is measured per frame; the image-motion fit is an inference that the
        emulator's smooth flights barely inform (σ ≈ 17 ms) and that once passed its guard 15 ms
        off on a loaded host, so it is used only for recordings without spans.
        """
        image = self._fit_image(yaw_series)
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
        lo, hi = self.config.stream_plausible_ns
        if not lo <= float(np.median(values)) <= hi:
            # spans from a host too loaded to read chunks as they came (seen: 182 ms)
            self._stream_line = None
            return image
        return LatencyEstimate(
            round(float(np.median(values))),
            LatencySource.STREAM,
            image.r2,
            line.frames,
            math.nan,
            float(np.percentile(values, 2.5)),
            float(np.percentile(values, 97.5)),
        )

    def _stream_latency(self, frame: FrameState) -> float:
        """Latch − mid-exposure from the stream line and the frame's exposure (device ns)."""
        cfg = self.config
        line = self._stream_line
        assert line is not None
        encode = line.intercept_ns + line.slope_ns_per_byte * (
            frame.entropy_bytes + cfg.stream_chunk_bytes
        )
        latency = cfg.stream_fixed_ns + encode + self._exposure_of(frame) / 2
        return min(max(latency, 0.0), float(cfg.latency_max_ns))

    def _exposure_of(self, frame: FrameState) -> float:
        if self.config.exposure_ns is not None:
            return float(self.config.exposure_ns)
        return exposure_ns(frame.ae_log, self._ae_offset, self.config.ae)

    def _fit_image(self, yaw_series: YawSeries) -> LatencyEstimate:
        cfg = self.config
        series = yaw_series() if self._pairs else None
        if series is None:
            return LatencyEstimate(
                cfg.prior_latency_ns, LatencySource.PRIOR, math.nan, len(self._pairs), math.nan
            )
        pairs = np.asarray(self._pairs, dtype=np.float64)
        axis = pairs[:, 3] * EPOCH_AXIS_NS
        return estimate_latency(
            pairs[:, 0] + axis,
            pairs[:, 1] + axis,
            pairs[:, 2],
            series[0],
            series[1],
            max_latency_ns=cfg.latency_max_ns,
            step_ns=cfg.latency_step_ns,
            prior_ns=cfg.prior_latency_ns,
            min_pairs=cfg.latency_min_pairs,
            min_r2=cfg.latency_min_r2,
            max_ci_ns=cfg.latency_max_ci_ns,
        )
