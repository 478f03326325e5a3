"""Adapter. The console's side of the live link: its non-blocking subscriber (bounded,
drop-oldest), the live matcher between acquisitions, and the texts the page shows.
"""

from __future__ import annotations

import threading
from collections import deque
from collections.abc import Sequence

from collector.camera.frame import DecodedFrame
from collector.live import LinkEvent
from collector.matching import FrameEvent, MatchMessage, StateSample
from collector.radio import RadioSample
from collector.sync.clock import EpochRule, EpochTracker
from collector.sync.online import RecorderMatcher
from dronet_collect.station.monitor import Monitor

FEED_EVENTS = 8192  # console queue (drop-oldest): ~20 s of events at 1x
CALIBRATING = (
    "labels of {acq}, as `build` will give them: they follow once its sync has calibrated "
    "the camera latency (~40 s of frames)"
)


class ConsoleFeed:
    """The console's link subscriber: appends, never blocks; the oldest events drop first."""

    def __init__(self) -> None:
        self.events: deque[LinkEvent] = deque(maxlen=FEED_EVENTS)
        self.frame = threading.Event()
        self.dropped = 0

    def handle(self, event: LinkEvent) -> None:
        if len(self.events) == FEED_EVENTS:
            self.dropped += 1
        self.events.append(event)
        if isinstance(event, DecodedFrame):
            self.frame.set()

    def idle(self) -> None:
        pass


class LiveMatcher:
    """The build's matching on the live link, for labels while nothing is recorded."""

    def __init__(self, matcher: RecorderMatcher) -> None:
        self._matcher = matcher
        self._unwrap = EpochTracker(EpochRule())

    def add(self, event: LinkEvent) -> Sequence[MatchMessage]:
        if isinstance(event, RadioSample):
            tick, epoch, _ = self._unwrap.push(event.tick_raw, event.host_receive_ns)
            sample = StateSample(
                event.block, tick, event.tick_raw, epoch, event.host_receive_ns, event.values
            )
            return self._matcher.add_state(sample)
        if isinstance(event, DecodedFrame):
            return self._matcher.add_frame(
                FrameEvent(
                    event.seq,
                    event.tick,
                    event.epoch,
                    event.host_receive_ns,
                    event.status.value,
                    event.jpeg if event.status.value != "undecodable" else b"",
                    event.host_first_byte_ns,
                )
            )
        return ()


def caption(monitor: Monitor, seq: int) -> str:
    """``frame N · now: ...``: the build's rule on the latest ToF and yaw command."""
    p = monitor.provisional()
    now = ""
    if p is not None:
        mm, collision, yaw, dps = p
        now = (
            f" · now: ToF {mm:.0f} mm → **{'collision' if collision else 'free'}**, "
            f"yaw {yaw:+.2f} ({dps:+.0f} deg/s)"
        )
    return f"frame {seq}{now or ' · no ToF yet'}"


def label_text(monitor: Monitor, recording: str | None) -> str | None:
    """The last matched frame's label and the recent ones (None: nothing to show yet)."""
    label = monitor.last_label
    tally = monitor.tally
    if recording is not None and (tally is None or tally.frames == 0):
        return CALIBRATING.format(acq=recording)
    if label is None:
        return None
    if label.collision is None:
        text = f"label of frame {label.frame_seq}: dropped by the build ({label.dropped})"
    else:
        text = (
            f"label of frame {label.frame_seq}: collision {label.collision} "
            f"(ToF {label.range_mm:.0f} mm) · yaw_rate {label.yaw_rate:+.3f}"
        )
    recent = " · ".join(
        f"{x.frame_seq}:{'-' if x.collision is None else x.collision}/"
        f"{'-' if x.yaw_rate is None else format(x.yaw_rate, '+.3f')}"
        for x in list(monitor.recent_labels)
    )
    return f"{text}  \nrecent (seq:collision/yaw): {recent}"
