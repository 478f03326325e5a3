"""Adapter. One acquisition on a :class:`~collector.live.LiveLink`: a crash-safe MCAP
(``.mcap.part``, then a rename); a link subscriber that never raises on the dispatching thread."""

from __future__ import annotations

import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import fields

from collector.camera.frame import DecoderCounters
from collector.errors import RecordingError
from collector.live import LinkEvent, LiveLink
from collector.matching import FrameEvent, MatchMessage, OnlineMatcher, StateSample
from collector.mcap_sink import PART_SUFFIX, McapSink, PartFile
from collector.session import RecordConfig, RecordingSession, RecordResult, collector_metadata
from schemas import topics

MatchListener = Callable[[Sequence[MatchMessage]], None]


class _TeeMatcher:
    """An online matcher whose every output also goes to a listener."""

    def __init__(self, inner: OnlineMatcher, listener: MatchListener) -> None:
        self._inner = inner
        self._listener = listener

    def _tee(self, found: Sequence[MatchMessage]) -> Sequence[MatchMessage]:
        if found:
            self._listener(found)
        return found

    def add_state(self, sample: StateSample) -> Sequence[MatchMessage]:
        return self._tee(self._inner.add_state(sample))

    def add_frame(self, frame: FrameEvent) -> Sequence[MatchMessage]:
        return self._tee(self._inner.add_frame(frame))

    def finish(self) -> Sequence[MatchMessage]:
        return self._tee(self._inner.finish())

    def metadata(self) -> Mapping[str, str]:
        return self._inner.metadata()


def _minus(now: DecoderCounters, start: DecoderCounters) -> DecoderCounters:
    return DecoderCounters(
        **{f.name: getattr(now, f.name) - getattr(start, f.name) for f in fields(DecoderCounters)}
    )


class Acquisition:
    """The writing side of one MCAP on a live link."""

    def __init__(
        self,
        link: LiveLink,
        config: RecordConfig,
        matcher: OnlineMatcher | None = None,
        *,
        on_matches: MatchListener | None = None,
    ) -> None:
        self.config = config
        self.link = link
        self.error: RecordingError | None = None
        if matcher is not None and on_matches is not None:
            matcher = _TeeMatcher(matcher, on_matches)
        self._matcher = matcher
        self._part = PartFile(config.path)
        self.sink = McapSink(
            self._part.stream,
            clock_ns=time.monotonic_ns,
            flush_interval_ns=config.flush_interval_ns,
        )
        self.started_ns = time.time_ns()
        self._started_s = time.monotonic()
        self._counters0 = link.camera_counters()
        self._radio0 = (link.radio.connects, link.radio.losses, link.radio.bad_packets)
        self._camera0 = (link.camera.connects, link.camera.losses)
        self.session = RecordingSession(
            sink=self.sink, config=config, matcher=matcher, camera_counters=link.camera_counters
        )
        self.session.last_counters = self._counters0
        self.session.camera_epoch = self._counters0.epochs
        try:
            for name, record_ in config.metadata.items():
                self.sink.add_metadata(name, record_)
            self.sink.add_metadata(
                topics.META_COLLECTOR, collector_metadata(config, self.started_ns)
            )
        except OSError as err:
            self._fail(err)

    @property
    def part_path(self) -> str:
        return str(self._part.part_path)

    @property
    def elapsed_s(self) -> float:
        return time.monotonic() - self._started_s

    def _fail(self, err: OSError) -> None:
        self.error = RecordingError(
            f"cannot write {self.part_path!r} ({err.strerror or err}); free some space, then "
            f"salvage what was written with `dronet-collect recover {self.part_path}`"
        )

    # ------------------------------------------------------------------ subscriber
    def handle(self, event: LinkEvent) -> None:
        if self.error is not None:
            return
        try:
            self.session.handle(event)
        except OSError as err:
            self._fail(err)

    def idle(self) -> None:
        if self.error is not None:
            return
        try:
            self.sink.maybe_flush()
        except OSError as err:
            self._fail(err)

    # ------------------------------------------------------------------ end
    def finish(self) -> RecordResult:
        """Last matches, ``sync`` and ``recording_stats`` metadata, summary, fsync, rename.
        Call once the link delivers nothing more to it (unsubscribed or closed)."""
        if self.error is not None:
            raise self.error
        seconds = self.elapsed_s
        session, link = self.session, self.link
        try:
            if self._matcher is not None:
                session.write_matches(self._matcher.finish())
                self.sink.add_metadata(topics.META_SYNC, dict(self._matcher.metadata()))
            counters = _minus(link.camera_counters(), self._counters0)
            radio = (link.radio.connects, link.radio.losses, link.radio.bad_packets)
            camera = (link.camera.connects, link.camera.losses)
            stats = {f.name: str(getattr(counters, f.name)) for f in fields(DecoderCounters)}
            stats |= {
                "radio_samples": str(session.samples),
                "radio_connects": str(radio[0] - self._radio0[0]),
                "radio_losses": str(radio[1] - self._radio0[1]),
                "radio_bad_packets": str(radio[2] - self._radio0[2]),
                "camera_connects": str(camera[0] - self._camera0[0]),
                "camera_losses": str(camera[1] - self._camera0[1]),
                "seconds": f"{seconds:.3f}",
                "stopped_ns": str(time.time_ns()),
            }
            self.sink.add_metadata("recording_stats", stats)
            self.sink.finish()
            path = self._part.commit()
        except OSError as err:
            self._fail(err)
            assert self.error is not None
            raise self.error from err
        return RecordResult(
            path=path,
            seconds=seconds,
            frames=session.frames,
            images=session.images,
            samples=session.samples,
            matches=session.matches,
            camera=counters,
            radio_losses=radio[1] - self._radio0[1],
            camera_losses=camera[1] - self._camera0[1],
        )


__all__ = ["PART_SUFFIX", "Acquisition"]
