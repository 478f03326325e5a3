"""Adapter. ``dronet-collect record``: radio + camera -> one crash-safe MCAP per acquisition; one
thread writes, matches and draws progress; stops on duration, SIGINT or SIGTERM, cleanly."""

from __future__ import annotations

import queue
import signal
import threading
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from types import FrameType

from rich.console import Console
from rich.live import Live
from rich.text import Text

from collector.camera.client import CameraClient
from collector.camera.cpx import CpxDecoder
from collector.camera.frame import DecodedFrame, DecoderCounters, FrameStatus
from collector.errors import RecordingError
from collector.matching import OnlineMatcher
from collector.mcap_sink import PART_SUFFIX, McapSink, PartFile
from collector.pilot.run import PilotKind, PilotRun
from collector.radio import RadioClient, RadioSample
from collector.session import (
    LogEvent,
    RecordConfig,
    RecordingSession,
    RecordResult,
    SessionEvent,
    collector_metadata,
)
from schemas import topics
from schemas.wire import CameraProtocol

_SIGNAL_NAMES = {signal.SIGINT: "Ctrl-C (SIGINT)", signal.SIGTERM: "SIGTERM"}


@contextmanager
def _stop_on_signals(
    stop: threading.Event, on_signal: Callable[[str], None] | None = None
) -> Iterator[None]:
    """SIGINT and SIGTERM set ``stop`` and call ``on_signal`` with the signal's name (the pilot
    kills at once; only possible from the main thread)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def handler(signum: int, _frame: FrameType | None) -> None:
        stop.set()
        if on_signal is not None:
            on_signal(_SIGNAL_NAMES.get(signal.Signals(signum), f"signal {signum}"))

    previous = {sig: signal.signal(sig, handler) for sig in (signal.SIGINT, signal.SIGTERM)}
    try:
        yield
    finally:
        for sig, old in previous.items():
            signal.signal(sig, old)


class _Progress:
    """One live status line: frames/s, samples/s, drops, anomalies."""

    def __init__(self, console: Console, duration_s: float | None) -> None:
        self._console = console
        self._duration_s = duration_s
        self._live = Live(Text(""), console=console, refresh_per_second=4, transient=False)
        self._last: tuple[float, int, int] | None = None
        self._rates = (0.0, 0.0)

    def __enter__(self) -> _Progress:
        self._live.__enter__()
        return self

    def __exit__(self, *exc: object) -> None:
        self._live.__exit__(None, None, None)
        if not self._console.is_terminal:
            self._console.line()  # a redirected stderr gets the last status as a whole line

    def update(
        self, elapsed_s: float, session: RecordingSession, camera: DecoderCounters, losses: int
    ) -> None:
        now = (elapsed_s, session.images, session.samples)
        if self._last is None or elapsed_s - self._last[0] >= 1.0:
            if self._last is not None:
                dt = elapsed_s - self._last[0]
                self._rates = ((now[1] - self._last[1]) / dt, (now[2] - self._last[2]) / dt)
            self._last = now
        total = f"/{self._duration_s:g}" if self._duration_s else ""
        drops = camera.missing_frames + camera.truncated
        self._live.update(
            Text(
                f"recording {elapsed_s:5.1f}{total} s  images {session.images} "
                f"({self._rates[0]:.1f}/s)  samples {session.samples} ({self._rates[1]:.0f}/s)  "
                f"drops {drops}  anomalies {camera.anomalies}  link losses {losses}"
            )
        )


def record(
    config: RecordConfig,
    *,
    matcher: OnlineMatcher | None = None,
    stop: threading.Event | None = None,
    console: Console | None = None,
) -> RecordResult:
    """Record until ``config.duration_s``, SIGINT/SIGTERM or ``stop``; return what was written."""
    if config.path.exists():
        raise RecordingError(f"{str(config.path)!r} already exists; choose another --name or --out")
    stop = stop or threading.Event()
    events: queue.SimpleQueue[SessionEvent] = queue.SimpleQueue()

    def on_event(level: str, text: str) -> None:
        events.put(LogEvent(level, text, time.time_ns()))

    radio = RadioClient(
        config.radio_uri,
        config.blocks,
        on_sample=events.put,
        on_event=on_event,
        connect_timeout_s=config.connect_timeout_s,
        stall_timeout_s=config.stall_timeout_s,
    )
    camera = CameraClient(
        config.camera_uri,
        on_frame=events.put,
        on_event=on_event,
        connect_timeout_s=config.connect_timeout_s,
        stall_timeout_s=config.stall_timeout_s,
        decoder=CpxDecoder() if config.camera_protocol is CameraProtocol.CPX else None,
    )
    pilot = None
    if config.pilot is not None and config.pilot.kind is not PilotKind.NONE:
        pilot = PilotRun(config.pilot, on_sent=events.put, on_event=on_event)
    exit_reason = "recorder exit"
    try:
        if pilot is not None:
            pilot.prepare()  # no gamepad, no terminal: fail before connecting
        with _stop_on_signals(stop, pilot.request_stop if pilot is not None else None):
            radio.connect(cancel=stop)
            camera.connect(cancel=stop)
            if pilot is not None:
                pilot.start(radio.commander_link)
            try:
                return _run(config, radio, camera, events, matcher, stop, console, pilot)
            except OSError as err:  # the disk filled up (or went away) while recording
                exit_reason = f"recorder exit ({err.strerror or err})"
                part = config.path.with_name(config.path.name + PART_SUFFIX)
                raise RecordingError(
                    f"cannot write {str(part)!r} ({err.strerror or err}); free some space, then "
                    f"salvage what was written with `dronet-collect recover {part}`"
                ) from err
            except BaseException as err:
                exit_reason = f"recorder exit ({type(err).__name__})"
                raise
    finally:
        if pilot is not None:
            pilot.stop(exit_reason)  # the stop sequence goes out before the link closes
        camera.close()
        radio.close()


def _observe(pilot: PilotRun, event: object) -> None:
    """What the drone senses, for a pilot that flies from it (the autopilot)."""
    if isinstance(event, RadioSample):
        pilot.observe_sample(event.values, time.monotonic_ns())
    elif isinstance(event, DecodedFrame) and event.status is FrameStatus.OK:
        pilot.observe_frame(event.jpeg, time.monotonic_ns())


def _run(
    config: RecordConfig,
    radio: RadioClient,
    camera: CameraClient,
    events: queue.SimpleQueue[SessionEvent],
    matcher: OnlineMatcher | None,
    stop: threading.Event,
    console: Console | None,
    pilot: PilotRun | None = None,
) -> RecordResult:
    part = PartFile(config.path)
    sink = McapSink(
        part.stream, clock_ns=time.monotonic_ns, flush_interval_ns=config.flush_interval_ns
    )
    started_ns = time.time_ns()
    session = RecordingSession(sink, config, matcher, lambda: camera.decoder.counters)
    for name, record_ in config.metadata.items():
        sink.add_metadata(name, record_)
    sink.add_metadata(topics.META_COLLECTOR, collector_metadata(config, started_ns))
    if pilot is not None:
        sink.add_metadata(topics.META_PILOT, pilot.metadata())
    start_s = time.monotonic()
    console = console or Console(stderr=True)
    with _Progress(console, config.duration_s) as progress:
        next_draw = 0.0
        while not stop.is_set():
            elapsed = time.monotonic() - start_s
            if config.duration_s is not None and elapsed >= config.duration_s:
                break
            try:
                event = events.get(timeout=0.05)
                while True:
                    session.handle(event)
                    if pilot is not None:
                        _observe(pilot, event)
                    event = events.get_nowait()
            except queue.Empty:
                pass
            sink.maybe_flush()
            if elapsed >= next_draw:
                progress.update(
                    elapsed, session, camera.decoder.counters, radio.losses + camera.losses
                )
                next_draw = elapsed + 0.25
    seconds = time.monotonic() - start_s
    if pilot is not None:  # kill and let the stop sequence out while the link is still up
        reason = "recorder exit (--duration reached)" if not stop.is_set() else "recorder exit"
        pilot.stop(reason)
    camera.close()
    radio.close()
    while True:  # what the clients delivered before they stopped
        try:
            session.handle(events.get_nowait())
        except queue.Empty:
            break
    if matcher is not None:
        session.write_matches(matcher.finish())
        sink.add_metadata(topics.META_SYNC, dict(matcher.metadata()))
    counters = camera.decoder.counters
    stats = {key: str(getattr(counters, key)) for key in DecoderCounters.__dataclass_fields__}
    stats |= {
        "radio_samples": str(session.samples),
        "radio_connects": str(radio.connects),
        "radio_losses": str(radio.losses),
        "radio_bad_packets": str(radio.bad_packets),
        "camera_connects": str(camera.connects),
        "camera_losses": str(camera.losses),
        "seconds": f"{seconds:.3f}",
        "stopped_ns": str(time.time_ns()),
    }
    sink.add_metadata("recording_stats", stats)
    sink.finish()
    path = part.commit()
    return RecordResult(
        path=path,
        seconds=seconds,
        frames=session.frames,
        images=session.images,
        samples=session.samples,
        matches=session.matches,
        camera=counters,
        radio_losses=radio.losses,
        camera_losses=camera.losses,
        setpoints=session.setpoints,
        cut_at_end=session.cut_at_end,
    )
