"""Adapter. The recorder's online matcher over :class:`collector.sync.SyncEngine`: image motion per
JPEG, the engine polled at most every 50 ms of host time, matches out as ``/sync/match``."""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence

import numpy as np

from collector.errors import SyncError
from collector.matching import FrameEvent, MatchMessage, StateSample
from collector.sync import SyncConfig, SyncEngine
from collector.sync.host_clock import METHOD, synchronise_host_clock
from collector.sync.image_motion import ImageMotion
from collector.sync.match import SyncMatch
from collector.sync.model import FrameTable, StateTable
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


class HostClockMatcher:
    """A CPX stream's matcher (no tick): keeps every sample and frame, matches at ``finish``
    on the fitted host↔STM32 clock (:mod:`collector.sync.host_clock`)."""

    def __init__(self, blocks: Sequence[LogBlockSpec], config: SyncConfig) -> None:
        self.blocks = tuple(blocks)
        self.config = config
        self._motion = ImageMotion()
        self._states: dict[str, list[tuple[int, int, Mapping[str, float | int]]]] = {
            spec.name: [] for spec in self.blocks
        }
        self._frames: list[tuple[int, int, bool, int, int, float]] = []
        self._metadata: dict[str, str] = {"method": METHOD}

    def add_state(self, sample: StateSample) -> Sequence[MatchMessage]:
        if sample.block in self._states:
            self._states[sample.block].append(
                (sample.tick_raw, sample.host_receive_ns, sample.values)
            )
        return ()

    def add_frame(self, frame: FrameEvent) -> Sequence[MatchMessage]:
        self._motion.shift_px(frame.jpeg)
        mean = self._motion.mean_linear if frame.jpeg else math.nan
        self._frames.append(
            (
                frame.seq,
                frame.host_receive_ns,
                frame.status == "ok",
                frame.host_first_byte_ns,
                len(frame.jpeg),
                mean,
            )
        )
        return ()

    def finish(self) -> Sequence[MatchMessage]:
        f = self._frames
        frames = FrameTable(
            seq=np.asarray([r[0] for r in f], dtype=np.int64),
            tick=np.full(len(f), -1, dtype=np.int64),
            host_ns=np.asarray([r[1] for r in f], dtype=np.int64),
            shift_px=np.full(len(f), math.nan),
            ok=np.asarray([r[2] for r in f], dtype=np.bool_),
            first_byte_ns=np.asarray([r[3] for r in f], dtype=np.int64),
            size_bytes=np.asarray([r[4] for r in f], dtype=np.int64),
            mean_linear=np.asarray([r[5] for r in f], dtype=np.float64),
        )
        states = []
        for spec in self.blocks:
            rows = self._states[spec.name]
            values = {
                v: np.asarray([float(r[2].get(v, math.nan)) for r in rows], dtype=np.float64)
                for v in spec.variables
            }
            states.append(
                StateTable(
                    spec,
                    np.asarray([r[0] for r in rows], dtype=np.int64),
                    np.asarray([r[1] for r in rows], dtype=np.int64),
                    values,
                )
            )
        result = synchronise_host_clock(frames, states, self.config)
        self._metadata = result.metadata
        return [to_message(m) for m in result.matches]

    def metadata(self) -> Mapping[str, str]:
        return self._metadata


def recorder_matcher(
    blocks: Sequence[LogBlockSpec], metadata: Mapping[str, Mapping[str, str]]
) -> RecorderMatcher:
    """The matcher ``record`` uses: default settings, the emulator's time scale if recorded."""
    return RecorderMatcher(blocks, matcher_config(metadata))


def host_clock_matcher(
    blocks: Sequence[LogBlockSpec], metadata: Mapping[str, Mapping[str, str]]
) -> HostClockMatcher:
    """The matcher ``record --camera-protocol cpx`` uses (no tick to match on)."""
    return HostClockMatcher(blocks, matcher_config(metadata))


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
