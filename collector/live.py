"""Adapter. One live link to the drone (radio + camera, up for a session) whose frames, log samples,
link events and sent setpoints go in arrival order to every subscriber, on the dispatch thread."""

from __future__ import annotations

import queue
import threading
import time
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Protocol

from collector.camera.client import CameraClient
from collector.camera.frame import DecodedFrame, DecoderCounters
from collector.pilot.loop import SentSetpoint
from collector.radio import RadioClient, RadioSample
from collector.session import LogEvent
from schemas.wire import LOG_BLOCKS, LogBlockSpec

IDLE_POLL_S = 0.05  # a subscriber's ``idle`` runs at least this often (chunk age bound)
BATCH_EVENTS = 256  # events delivered per hold of the dispatch lock


LinkEvent = RadioSample | DecodedFrame | LogEvent | SentSetpoint


class _Detach:
    """A queued unsubscribe: everything queued before it still reaches the subscriber."""

    def __init__(self, subscriber: Subscriber) -> None:
        self.subscriber = subscriber
        self.done = threading.Event()


class Subscriber(Protocol):
    def handle(self, event: LinkEvent) -> None: ...

    def idle(self) -> None: ...


@dataclass(frozen=True, slots=True)
class LinkConfig:
    radio_uri: str
    camera_uri: str
    blocks: tuple[LogBlockSpec, ...] = LOG_BLOCKS
    connect_timeout_s: float = 10.0  # per client, for the first connection
    stall_timeout_s: float = 2.0  # no data this long = link lost, reconnect


class LiveLink:
    """Radio + camera clients and the fan-out of what they deliver."""

    def __init__(self, config: LinkConfig) -> None:
        self.config = config
        self._events: queue.SimpleQueue[LinkEvent | _Detach] = queue.SimpleQueue()
        self._subscribers: tuple[Subscriber, ...] = ()
        self._dispatch = threading.Lock()  # held while subscribers run
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self.radio = RadioClient(
            config.radio_uri,
            config.blocks,
            on_sample=self._events.put,
            on_event=self.post,
            connect_timeout_s=config.connect_timeout_s,
            stall_timeout_s=config.stall_timeout_s,
        )
        self.camera = CameraClient(
            config.camera_uri,
            on_frame=self._events.put,
            on_event=self.post,
            connect_timeout_s=config.connect_timeout_s,
            stall_timeout_s=config.stall_timeout_s,
        )

    # ------------------------------------------------------------------ lifetime
    def connect(self, cancel: threading.Event | None = None) -> None:
        """Both links up within their timeouts, or RecordingError."""
        self.radio.connect(cancel=cancel)
        self.camera.connect(cancel=cancel)

    def start(self) -> None:
        """Dispatch on a thread of its own until :meth:`close` (else call :meth:`pump`)."""
        self._thread = threading.Thread(target=self._run, name="live-link", daemon=True)
        self._thread.start()

    def close(self) -> None:
        """Stop both clients, deliver what they had received, stop dispatching."""
        self.camera.close()
        self.radio.close()
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=10)
            self._thread = None
        self.pump(0.0)

    # ------------------------------------------------------------------ fan-out
    def post(self, level: str, text: str) -> None:
        """A link event (``/collector/log``), in order with the data."""
        self._events.put(LogEvent(level, text, time.time_ns()))

    def publish(self, event: LinkEvent) -> None:
        """An event from this side of the link (a sent setpoint), in order with the data."""
        self._events.put(event)

    def subscribe(self, subscriber: Subscriber) -> None:
        with self._dispatch:
            self._subscribers = (*self._subscribers, subscriber)

    def unsubscribe(self, subscriber: Subscriber) -> None:
        with self._dispatch:
            self._subscribers = tuple(s for s in self._subscribers if s is not subscriber)

    def detach(self, subscriber: Subscriber, timeout_s: float = 5.0) -> None:
        """Unsubscribe once every event queued so far has reached ``subscriber``."""
        marker = _Detach(subscriber)
        self._events.put(marker)
        if not marker.done.wait(timeout_s):
            self.unsubscribe(subscriber)

    @property
    def subscribers(self) -> Sequence[Subscriber]:
        return self._subscribers

    def pump(self, timeout_s: float) -> int:
        """Deliver every pending event (waiting up to ``timeout_s`` for the first), then give
        each subscriber its ``idle`` turn; the number delivered."""
        n = 0
        try:
            first = self._events.get(timeout=timeout_s) if timeout_s > 0 else None
        except queue.Empty:
            first = None
        with self._dispatch:
            subscribers = self._subscribers
            event: LinkEvent | _Detach | None = first
            while n < BATCH_EVENTS:
                if event is None:
                    try:
                        event = self._events.get_nowait()
                    except queue.Empty:
                        break
                if isinstance(event, _Detach):
                    gone = event.subscriber
                    self._subscribers = tuple(s for s in self._subscribers if s is not gone)
                    subscribers = self._subscribers
                    event.done.set()
                else:
                    for subscriber in subscribers:
                        subscriber.handle(event)
                n += 1
                event = None
            for subscriber in subscribers:
                subscriber.idle()
        return n

    def _run(self) -> None:
        while not self._stop.is_set():
            self.pump(IDLE_POLL_S)

    # ------------------------------------------------------------------ counters
    def camera_counters(self) -> DecoderCounters:
        return self.camera.decoder.counters

    @property
    def losses(self) -> int:
        return self.radio.losses + self.camera.losses
