"""Adapter. The collection station: one live link for the session, acquisitions started and stopped
on it (Record / Stop, Keep / Discard), its pilot, the console fed without ever blocking the link."""

from __future__ import annotations

import datetime as dt
import threading
import traceback
from collections import deque
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path

import viser

from collector.acquisition import Acquisition
from collector.live import LinkConfig, LiveLink
from collector.matching import MatchMessage
from collector.pilot.run import PilotSettings
from collector.session import RecordConfig
from collector.sync.online import recorder_matcher
from dronet_collect.station.cards import Summary
from dronet_collect.station.console import ConsoleFeed, ConsoleThread, PageMatches, label_text
from dronet_collect.station.fly import StationPilot
from dronet_collect.station.monitor import Monitor
from dronet_collect.station.session import (
    SessionFolder,
    Status,
    acquisition_id,
    describe,
    describe_file,
    time_scale_of,
)
from dronet_collect.station.view import Callbacks, ConsoleView
from labeling.build.config import BuildConfig
from schemas import topics
from schemas.acquisition import Characteristics
from schemas.errors import ConfigError, DronetError

WINDOW_S = 20.0  # plots show the last 20 s
NO_PILOT = (
    "**no pilot** (`--pilot none`): this station sends no setpoints; whoever flies holds the "
    "kill. Fly from here with `collect --pilot keyboard|gamepad|autopilot`."
)


@dataclass
class StationConfig:
    out: Path
    radio_uri: str
    camera_uri: str
    build: BuildConfig = field(default_factory=BuildConfig)
    records: Mapping[str, Mapping[str, str]] = field(default_factory=dict)  # --meta record.k=v
    host: str = "127.0.0.1"
    port: int = 0
    connect_timeout_s: float = 10.0
    pilot: PilotSettings | None = None  # None: someone else flies (--pilot none)


@dataclass
class _Recording:
    acquisition: Acquisition
    acquisition_id: str
    matches: deque[Sequence[MatchMessage]]


class Station:
    """The running station; public methods are what the page's controls call."""

    def __init__(self, config: StationConfig) -> None:
        self.config = config
        self.folder = SessionFolder(config.out)
        self.folder.create()
        self._lock = threading.RLock()
        self.link = LiveLink(
            LinkConfig(
                config.radio_uri, config.camera_uri, connect_timeout_s=config.connect_timeout_s
            )
        )
        self.pilot = StationPilot(config.pilot, self.link) if config.pilot is not None else None
        time_scale = time_scale_of(config.records)
        self.monitor = Monitor(config.build, blocks=self.link.config.blocks, time_scale=time_scale)
        self.feed = ConsoleFeed()
        self.matches = PageMatches(
            self.monitor, lambda: recorder_matcher(self.link.config.blocks, config.records)
        )
        self.recording: _Recording | None = None
        self.summary: Summary | None = None
        self.pending: str | None = None  # stopped, not yet kept or discarded
        self.characteristics: dict[str, str] = {}  # the id -> one-line description
        self.server = viser.ViserServer(
            host=config.host, port=config.port, label="dronet-collect collect", verbose=False
        )
        self.view = ConsoleView(
            self.server,
            Callbacks(
                record=self._guard(self.record),
                stop=self._guard(self.stop),
                keep=self._guard(self.keep),
                discard=self._guard(self.discard),
                kill=self._guard(self.kill),
                arm=self._guard(self._pilot_call("arm")),
                take_off=self._guard(self._pilot_call("take_off")),
                land=self._guard(self._pilot_call("land")),
                keys=self.set_keys,
                form_changed=lambda: None,
            ),
            threshold_mm=float(config.build.collision.threshold_mm),
            window_s=WINDOW_S,
        )
        self.server.on_client_disconnect(lambda _client: self._client_left())
        self.server.on_client_connect(lambda _client: self._client_came())
        remembered = self.folder.last_characteristics()
        if remembered is not None:
            self.view.set_form(remembered)
        for entry in self.folder.entries():
            if entry.status in (Status.KEPT, Status.DISCARDED):
                self.characteristics[entry.acquisition_id] = describe_file(entry.path)
        self._render_session()
        self._console = ConsoleThread(
            self.feed, self.monitor, self.view, self.matches, self._render_status, WINDOW_S
        )

    # ------------------------------------------------------------------ lifetime
    @property
    def port(self) -> int:
        return int(self.server.get_port())

    def connect(self, cancel: threading.Event | None = None) -> None:
        """Open the pilot's source (no gamepad: fails first), the link, then send setpoints."""
        if self.pilot is not None:
            self.pilot.prepare()
        self.link.connect(cancel=cancel)
        self.link.subscribe(self.feed)
        if self.pilot is not None:
            self.pilot.start()
        self.link.start()
        self._console.start()

    def close(self, reason: str = "station stop") -> None:
        """Land a flying drone, finish a running acquisition (complete file, the landing in
        it), then stop everything."""
        if self.pilot is not None:
            self.pilot.land_then_close(reason)
        with self._lock:
            if self.recording is not None:
                try:
                    self.stop()
                except DronetError as err:
                    self.monitor.log_lines.append(f"error: {err}")
        self.link.close()
        self._console.stop()
        self.server.stop()

    # ------------------------------------------------------------------ controls
    def record(self) -> str:
        """Start the next acquisition on the live link; its id."""
        with self._lock:
            if self.recording is not None:
                return self.recording.acquisition_id
            characteristics = self._form_characteristics()
            if self.pending is not None:
                self._decide("kept")
            number = self.folder.next_number()
            acq = acquisition_id(number)
            records: dict[str, Mapping[str, str]] = {
                name: dict(r) for name, r in self.config.records.items()
            }
            records[topics.META_ACQUISITION] = characteristics.to_metadata()
            if self.pilot is not None:
                records[topics.META_PILOT] = self.pilot.metadata()
            record_config = RecordConfig(
                radio_uri=self.config.radio_uri,
                camera_uri=self.config.camera_uri,
                out_dir=self.folder.root,
                name=acq,
                metadata=records,
                blocks=self.link.config.blocks,
                pilot=self.config.pilot,
            )
            matches: deque[Sequence[MatchMessage]] = deque()
            acquisition = Acquisition(
                self.link,
                record_config,
                recorder_matcher(record_config.blocks, records),
                on_matches=matches.append,
            )
            self.matches.start_recording(matches)
            self.recording = _Recording(acquisition, acq, matches)
            self.summary = None
            self.characteristics[acq] = describe(characteristics)
            self.link.subscribe(acquisition)
            self.link.post("info", f"record: {acq} started")
            self._render_session()
            return acq

    def stop(self) -> Summary | None:
        """Finish the acquisition (complete MCAP), show its summary; Keep or Discard next."""
        with self._lock:
            rec = self.recording
            if rec is None:
                return None
            self.link.post("info", f"record: {rec.acquisition_id} stopped")
            self.link.detach(rec.acquisition)  # after the stop line and all before it
            self.recording = None
            try:
                result = rec.acquisition.finish()
            finally:
                tally = self.matches.stop_recording()
            n = result.frames
            labelled = tally.labelled if tally else 0
            matched = sum(
                1 for x in (tally.labels.values() if tally else ()) if x.dropped != "unmatched"
            )
            self.summary = Summary(
                acquisition_id=rec.acquisition_id,
                seconds=result.seconds,
                frames=n,
                matched_share=matched / n if n else float("nan"),
                collision_share=(tally.collision / labelled)
                if tally and labelled
                else float("nan"),
                zero_yaw_share=(tally.zero_yaw / labelled) if tally and labelled else float("nan"),
                anomalies=result.camera.anomalies,
                link_losses=result.radio_losses + result.camera_losses,
            )
            self.pending = rec.acquisition_id
            if tally is not None:
                self.view.render_labels(*tally.series())
            self._render_session()
            return self.summary

    def keep(self) -> None:
        with self._lock:
            if self.pending is not None:
                self._decide("kept")
                self._render_session()

    def discard(self) -> None:
        with self._lock:
            if self.pending is not None:
                self.folder.discard(self.pending)
                self._decide("discarded")
                self._render_session()

    def kill(self) -> None:
        if self.pilot is None:
            self.link.post("warning", "kill: no pilot in this station (--pilot none)")
            return
        self.pilot.kill()

    def set_keys(self, held: Sequence[str]) -> None:
        if self.pilot is not None:
            self.pilot.set_keys(held)

    # ------------------------------------------------------------------ internals
    def _decide(self, decision: str) -> None:
        if self.summary is not None and self.summary.acquisition_id == self.pending:
            self.summary = replace(self.summary, decided=decision)
        self.pending = None

    def _pilot_call(self, name: str) -> Callable[[], None]:
        def call() -> None:
            if self.pilot is None:
                self.link.post("warning", f"{name}: no pilot in this station (--pilot none)")
                return
            getattr(self.pilot, name)()

        return call

    def _client_left(self) -> None:
        """A tab closed: its keys released (never a kill); the last one: see ``StationPilot``."""
        self.link.post("info", "console: a browser tab disconnected (not a kill)")
        if self.pilot is not None:
            if self.server.get_clients():
                self.pilot.set_keys(())
            else:
                self.pilot.page_left()

    def _client_came(self) -> None:
        if self.pilot is not None:
            self.pilot.page_back()

    def _guard(self, action: Callable[[], object]) -> Callable[[], None]:
        """A control that reports failures in the page (a bug also keeps its traceback)."""

        def callback() -> None:
            try:
                action()
            except DronetError as err:
                self._notify(str(err))
            except Exception as err:  # noqa: BLE001 - a bug in a control: shown, traced
                self._notify(f"internal error: {err!r}")
                traceback.print_exc()

        return callback

    def form_values(self) -> dict[str, str]:
        return self.view.form_values()

    def _notify(self, text: str) -> None:
        self.monitor.log_lines.append(f"error: {text}")
        for client in self.server.get_clients().values():
            client.add_notification("error", text, color="red", auto_close_seconds=8.0)

    def _form_characteristics(self) -> Characteristics:
        values = self.view.form_values()
        if not values["date"]:
            values["date"] = dt.datetime.now(dt.UTC).date().isoformat()
        try:
            dt.date.fromisoformat(values["date"])
        except ValueError as err:
            raise ConfigError(f"date {values['date']!r} is not YYYY-MM-DD") from err
        return Characteristics.from_metadata(values)

    def _render_session(self) -> None:
        recording = self.recording is not None
        self.view.set_recording(recording)
        self.view.render_summary(self.summary, self.pending is not None)
        entries = self.folder.entries()
        if self.recording is not None:
            entries = [
                e
                if e.acquisition_id != self.recording.acquisition_id
                else replace(e, status=Status.RECORDING)
                for e in entries
            ]
        if self.pending is not None:
            entries = [
                e if e.acquisition_id != self.pending else replace(e, status=Status.REVIEW)
                for e in entries
            ]
        self.view.render_acquisitions(entries, self.characteristics)

    def _render_status(self) -> None:
        rec = self.recording
        link = "link **up**" if self.link.losses == 0 else f"link up ({self.link.losses} losses)"
        if rec is not None:
            state = f"● **REC {rec.acquisition_id}** {rec.acquisition.elapsed_s:.0f} s"
        else:
            state = "not recording"
        pilot = self.pilot.status_line() if self.pilot is not None else "pilot: none"
        self.view.render_markdown(self.view.status, f"{link} · {state} · {pilot}")
        self.view.render_markdown(
            self.view.fly_status,
            self.pilot.fly_text() if self.pilot is not None else NO_PILOT,
        )
        text = label_text(self.monitor, rec.acquisition_id if rec is not None else None)
        if text is not None:
            self.view.render_markdown(self.view.label_info, text)
        self.view.render_markdown(
            self.view.log, "  \n".join(list(self.monitor.log_lines)) or "no link events"
        )


__all__ = ["Station", "StationConfig"]
