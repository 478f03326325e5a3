"""Adapter. The recorder's online matcher over :class:`collector.sync.SyncEngine`: image motion per
JPEG, the engine polled at most every 50 ms of host time, matches out as ``/sync/match``."""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence

from collector.errors import SyncError
from collector.matching import FrameEvent, MatchMessage, StateSample
from collector.sync import SyncConfig, SyncEngine
from collector.sync.image_motion import ImageMotion
from collector.sync.match import SyncMatch
from schemas.topics import META_EMULATOR
from schemas.wire import LogBlockSpec

POLL_INTERVAL_NS = 50_000_000


def to_message(match: SyncMatch) -> MatchMessage:
    return MatchMessage(match.host_receive_ns, max(match.t_exposure_ns, 0), match.to_json())


class RecorderMatcher:
    """Plugs the sync engine into the recorder; identical to ``resync`` on the same recording."""

    def __init__(self, blocks: Sequence[LogBlockSpec], config: SyncConfig) -> None:
        self.engine = SyncEngine(blocks, config)
        self._motion = ImageMotion()
        self._last_poll_ns: int | None = None

    def add_state(self, sample: StateSample) -> Sequence[MatchMessage]:
        values = {k: float(v) for k, v in sample.values.items()}
        self.engine.push_state(sample.block, sample.tick_raw, sample.host_receive_ns, values)
        return self._maybe_poll(sample.host_receive_ns)

    def add_frame(self, frame: FrameEvent) -> Sequence[MatchMessage]:
        jpeg = getattr(frame, "jpeg", b"")  # the recorder passes the JPEG when it has one
        shift = self._motion.shift_px(jpeg) if isinstance(jpeg, bytes) else math.nan
        ok = frame.status == "ok"
        self.engine.push_frame(
            frame.seq,
            frame.tick,
            frame.host_receive_ns,
            shift,
            ok,
            first_byte_ns=getattr(frame, "host_first_byte_ns", -1),
            size_bytes=len(jpeg) if isinstance(jpeg, bytes) else 0,
            mean_linear=self._motion.mean_linear if isinstance(jpeg, bytes) else math.nan,
        )
        return self._maybe_poll(frame.host_receive_ns)

    def _maybe_poll(self, host_ns: int) -> Sequence[MatchMessage]:
        if self._last_poll_ns is not None and host_ns - self._last_poll_ns < POLL_INTERVAL_NS:
            return ()
        self._last_poll_ns = host_ns
        return [to_message(m) for m in self.engine.poll()]

    def finish(self) -> Sequence[MatchMessage]:
        return [to_message(m) for m in self.engine.finish()]

    def metadata(self) -> Mapping[str, str]:
        return self.engine.summary().to_metadata()


def recorder_matcher(
    blocks: Sequence[LogBlockSpec], metadata: Mapping[str, Mapping[str, str]]
) -> RecorderMatcher:
    """The matcher ``record`` uses: default settings, the emulator's time scale if recorded."""
    return RecorderMatcher(blocks, matcher_config(metadata))


def matcher_config(metadata: Mapping[str, Mapping[str, str]]) -> SyncConfig:
    """Default settings with the recording's emulator time scale (its epoch rule stamps the
    recorder's ``/stm32/*`` too)."""
    raw = metadata.get(META_EMULATOR, {}).get("time_scale", "1")
    try:
        scale = float(raw)
    except ValueError as err:
        raise SyncError(f"emulator.time_scale {raw!r} is not a number; pass e.g. 10") from err
    if not scale > 0:
        raise SyncError(f"emulator.time_scale {raw!r} must be > 0")
    return SyncConfig(time_scale=scale)
