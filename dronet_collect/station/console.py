"""Adapter. The console's side of the live link: its non-blocking subscriber (bounded,
drop-oldest), the matches that label the page, the console thread and the texts it shows."""

from __future__ import annotations

import threading
import time
import traceback
from collections import deque
from collections.abc import Callable, Sequence

from collector.camera.frame import DecodedFrame
from collector.live import LinkEvent
from collector.matching import FrameEvent, MatchMessage, StateSample
from collector.pilot.loop import SentSetpoint
from collector.radio import RadioSample
from collector.sync.clock import EpochRule, EpochTracker
from collector.sync.online import RecorderMatcher
from dronet_collect.station.monitor import AcquisitionTally, Monitor
from dronet_collect.station.view import ConsoleView

FEED_EVENTS = 8192  # console queue (drop-oldest): ~20 s of events at 1x
FRAME_PERIOD_S = 0.005  # the console thread's longest wait for a new frame
PLOT_PERIOD_S = 0.2
PATH_PERIOD_S = 1.0
FRUSTUM_PERIOD_S = 0.5
LABEL_PERIOD_S = 0.25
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
        if isinstance(event, SentSetpoint):
            return  # 100 Hz of the pilot's own commands: the page shows the drone's log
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


class PageMatches:
    """The matches that label the page: the live matcher's between acquisitions, the running
    acquisition's own (what its file gets) while recording. Thread-safe."""

    def __init__(self, monitor: Monitor, new_matcher: Callable[[], RecorderMatcher]) -> None:
        self._monitor = monitor
        self._new_matcher = new_matcher
        self._lock = threading.Lock()
        self._live: LiveMatcher | None = LiveMatcher(new_matcher())
        self._pending: list[MatchMessage] = []
        self._recording: deque[Sequence[MatchMessage]] | None = None

    def add(self, event: LinkEvent) -> None:
        """One link event for the live matcher (none while recording)."""
        with self._lock:
            if self._live is not None:
                found = self._live.add(event)
                if found:
                    self._pending.extend(found)

    def label(self) -> None:
        """Hand every match found so far to the monitor (one batch)."""
        with self._lock:
            if self._pending:
                found, self._pending = self._pending, []
                self._monitor.add_matches(found)
            self._drain()

    def start_recording(self, matches: deque[Sequence[MatchMessage]]) -> None:
        """From now on the page shows the acquisition's matches (appended to ``matches``)."""
        with self._lock:
            self._live = None
            self._pending = []
            self._recording = matches
            self._monitor.start_tally()

    def stop_recording(self) -> AcquisitionTally | None:
        """The acquisition's last matches in, its tally; the live matcher again."""
        with self._lock:
            self._drain()
            self._recording = None
            tally = self._monitor.end_tally()
            self._live = LiveMatcher(self._new_matcher())
            return tally

    def _drain(self) -> None:
        queue = self._recording
        if queue is None:
            return
        found: list[MatchMessage] = []
        while queue:
            found.extend(queue.popleft())
        if found:
            self._monitor.add_matches(found)


class ConsoleThread:
    """Feeds the monitor and renders the page until :meth:`stop`; ``status`` renders the
    status texts at the plot period."""

    def __init__(
        self,
        feed: ConsoleFeed,
        monitor: Monitor,
        view: ConsoleView,
        matches: PageMatches,
        status: Callable[[], None],
        window_s: float,
    ) -> None:
        self.feed = feed
        self.monitor = monitor
        self.view = view
        self.matches = matches
        self._status = status
        self._window_s = window_s
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="console", daemon=True)

    def start(self) -> None:
        self._thread.start()

    def stop(self) -> None:
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(timeout=5)

    def _run(self) -> None:
        next_plot = next_path = next_frustum = next_label = 0.0
        shown_seq = shown_labels = -1
        monitor, view = self.monitor, self.view
        while not self._stop.is_set():
            self.feed.frame.wait(FRAME_PERIOD_S)
            self.feed.frame.clear()
            try:
                now_s = time.monotonic()
                label = now_s >= next_label
                if label:
                    next_label = now_s + LABEL_PERIOD_S
                self._turn(label)
                latest = monitor.latest
                if latest is not None and latest.seq != shown_seq:
                    shown_seq = latest.seq
                    view.render_frame(latest.seq, latest.jpeg, caption(monitor, latest.seq))
                now_s = time.monotonic()
                if now_s >= next_plot:
                    next_plot = now_s + PLOT_PERIOD_S
                    now = time.time_ns()
                    view.render_plots(monitor.window(now, self._window_s))
                    view.render_sync(monitor.link_status(now))
                    self._status()
                if now_s >= next_path:
                    next_path = now_s + PATH_PERIOD_S
                    found = monitor.tally_series()
                    if found is not None and found[0] != shown_labels:
                        shown_labels = found[0]
                        view.render_labels(*found[1])
                    view.render_path(*monitor.path_points())
                if now_s >= next_frustum:
                    next_frustum = now_s + FRUSTUM_PERIOD_S
                    view.render_frustum(monitor.pose, latest.jpeg if latest is not None else b"")
            except Exception as err:  # noqa: BLE001 - the console must outlive a bad frame
                monitor.log_lines.append(f"console error: {err!r}")
                traceback.print_exc()

    def _turn(self, label: bool) -> None:
        """Take the feed's events; label the matched frames when ``label`` (batched: the
        build's code costs per call, not per frame)."""
        events = self.feed.events
        while events:
            event = events.popleft()
            self.monitor.add(event)
            self.matches.add(event)
        if label:
            self.matches.label()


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
