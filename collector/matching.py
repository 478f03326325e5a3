"""Pure. The seam between the recorder and an online matcher: every sample and frame in arrival
order, :class:`MatchMessage` out on ``/sync/match``, ``metadata()`` as the ``sync`` record."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Protocol


@dataclass(frozen=True, slots=True)
class StateSample:
    """One STM32 log packet of one block, as the recorder wrote it on ``/stm32/<block>``."""

    block: str  # LogConfig name, e.g. "range"
    tick: int  # unwrapped GPIO tick (collector.sync.clock.EpochTracker)
    tick_raw: int  # the 24-bit tick as received
    epoch: int  # STM32 clock epoch
    host_receive_ns: int  # ns since the Unix epoch
    values: Mapping[str, float | int]  # by full TOC name: {"range.front": 1234, ...}


@dataclass(frozen=True, slots=True)
class FrameEvent:
    """One camera frame, as the recorder wrote it on ``/camera/frame``."""

    seq: int
    tick: int  # u64 trailer tick, -1 when unknown
    epoch: int  # camera clock epoch
    host_receive_ns: int
    status: str  # dronet.CameraFrame.status ("ok", ...)
    jpeg: bytes = b""  # the JPEG as written on /camera/image; empty when not decodable
    host_first_byte_ns: int = -1  # host time of the frame's first entropy bytes (-1: unknown)


@dataclass(frozen=True, slots=True)
class MatchMessage:
    """One ``/sync/match`` message: its MCAP times and its JSON body (SyncMatch.json)."""

    log_time_ns: int
    publish_time_ns: int
    body: Mapping[str, object]


class OnlineMatcher(Protocol):
    def add_state(self, sample: StateSample) -> Sequence[MatchMessage]: ...

    def add_frame(self, frame: FrameEvent) -> Sequence[MatchMessage]: ...

    def finish(self) -> Sequence[MatchMessage]: ...

    def metadata(self) -> Mapping[str, str]: ...
