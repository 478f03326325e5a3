"""Adapter. One recording session: radio samples, camera frames and log events in, one MCAP out."""

from __future__ import annotations

import json
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

from foxglove_schemas_protobuf.CompressedImage_pb2 import CompressedImage
from foxglove_schemas_protobuf.FrameTransform_pb2 import FrameTransform
from foxglove_schemas_protobuf.Log_pb2 import Log

from collector import __version__, messages
from collector.camera.frame import DecodedFrame, DecoderCounters, FrameStatus
from collector.matching import FrameEvent, MatchMessage, OnlineMatcher, StateSample
from collector.mcap_sink import DEFAULT_FLUSH_INTERVAL_NS, McapSink
from collector.messages import LogLevel, tick_time_ns
from collector.pilot.loop import SentSetpoint, setpoint_message
from collector.pilot.run import PilotSettings
from collector.radio import RadioSample
from collector.sync.clock import EpochTracker
from collector.sync.model import RANGE_VAR
from collector.sync.online import matcher_config
from collector.sync.quality import TickRateMeter, time_scale_problem
from schemas import topics
from schemas.json_schemas import (
    CAMERA_FRAME_FILE,
    PILOT_SETPOINT_FILE,
    SYNC_MATCH_FILE,
    load_schema,
    log_block_json_schema,
)
from schemas.wire import (
    LOG_BLOCKS,
    LOG_TICK_MODULUS,
    TICK_PERIOD_NS,
    CameraProtocol,
    LogBlockSpec,
)

POSE_VARIABLES = ("stateEstimate.x", "stateEstimate.y", "stateEstimate.z", "stateEstimate.yaw")


CAMERA_PROTOCOLS = {
    CameraProtocol.PULP: "pulp-dronet frame streamer over TCP (NINA order A/B detected per frame)",
    CameraProtocol.CPX: "Bitcraze CPX image streamer over TCP (no tick)",
}


_LEVELS = {"info": LogLevel.INFO, "warning": LogLevel.WARNING, "error": LogLevel.ERROR}


@dataclass(frozen=True, slots=True)
class RecordConfig:
    radio_uri: str
    camera_uri: str
    out_dir: Path
    name: str  # file stem = acquisition_id
    duration_s: float | None = None  # None: until SIGINT/SIGTERM
    connect_timeout_s: float = 10.0  # per client, for the first connection
    stall_timeout_s: float = 2.0  # no data this long = link lost, reconnect
    metadata: Mapping[str, Mapping[str, str]] = field(default_factory=dict)  # name -> record
    blocks: tuple[LogBlockSpec, ...] = LOG_BLOCKS
    flush_interval_ns: int = DEFAULT_FLUSH_INTERVAL_NS  # chunk age bound = crash loss bound
    pilot: PilotSettings | None = None  # None: someone else flies (--pilot none)
    camera_protocol: CameraProtocol = CameraProtocol.PULP  # which AI-deck firmware streams

    @property
    def path(self) -> Path:
        return self.out_dir / f"{self.name}.mcap"


@dataclass(frozen=True, slots=True)
class RecordResult:
    path: Path
    seconds: float
    frames: int  # /camera/frame messages (every frame, any status)
    images: int  # /camera/image messages (frames that decode)
    samples: int  # log-block messages, all blocks
    matches: int
    camera: DecoderCounters
    radio_losses: int
    camera_losses: int
    setpoints: int = 0  # /pilot/setpoint messages
    cut_at_end: int = 0  # truncated frames after the last whole one: the camera stopped in them

    def summary_line(self) -> str:
        """One line; the frame in flight when the camera stopped is the stream's end, not an
        anomaly (``inspect`` counts it the same way)."""
        c = self.camera
        cut = min(self.cut_at_end, c.truncated)
        pilot = f"; {self.setpoints} setpoints sent" if self.setpoints else ""
        end = f"; stream end: {cut} frame cut as the camera stopped" if cut else ""
        return (
            f"wrote {self.path} ({self.seconds:.1f} s): {self.images} images, {self.frames} "
            f"frames, {self.samples} log samples, {self.matches} matches; anomalies "
            f"{c.anomalies - cut} (truncated {c.truncated - cut}, undecodable {c.undecodable}, "
            f"phantom SOI {c.phantom_soi}, duplicate tick {c.duplicate_tick}, gaps {c.gaps}); "
            f"link losses radio {self.radio_losses}, camera {self.camera_losses}{end}{pilot}"
        )


def collector_metadata(config: RecordConfig, started_ns: int) -> dict[str, str]:
    """The ``collector`` metadata record of a recording that started at ``started_ns``."""
    blocks = [
        {"name": b.name, "period_ms": b.period_ms, "variables": list(b.variables)}
        for b in config.blocks
    ]
    return {
        "version": __version__,
        "radio_uri": config.radio_uri,
        "camera_uri": config.camera_uri,
        "log_config": json.dumps(blocks),
        "camera_protocol": CAMERA_PROTOCOLS[config.camera_protocol],
        "camera_stream": config.camera_protocol.value,
        "started_ns": str(started_ns),
        "flush_interval_ms": str(config.flush_interval_ns // 1_000_000),
    }


@dataclass(frozen=True, slots=True)
class LogEvent:
    level: str
    text: str
    host_ns: int


SessionEvent = RadioSample | DecodedFrame | LogEvent | SentSetpoint


class RecordingSession:
    """The writing side of one recording (runs on the calling thread only)."""

    def __init__(
        self,
        sink: McapSink,
        config: RecordConfig,
        matcher: OnlineMatcher | None,
        camera_counters: Callable[[], DecoderCounters],
    ) -> None:
        self.sink = sink
        self.camera_counters = camera_counters
        self.config = config
        self.matcher = matcher
        # the one epoch rule: the same tracker and settings the matcher runs on these samples
        rule = matcher_config(config.metadata).epoch_rule(LOG_TICK_MODULUS)
        self.epochs = EpochTracker(rule)
        # the matcher's time scale against the log's tick rate (checked once, after ~10 s)
        self.rate_block = next((b.name for b in config.blocks if RANGE_VAR in b.variables), None)
        self.rate = TickRateMeter()
        self.rate_checked = False
        self.frames = self.images = self.samples = self.matches = self.setpoints = 0
        self.cut_at_end = 0  # truncated frames since the last whole one
        self.camera_epoch = 0
        self.last_counters = DecoderCounters()
        sink.add_protobuf_channel(topics.CAMERA_IMAGE, CompressedImage)
        sink.add_json_channel(
            topics.CAMERA_FRAME, topics.SCHEMA_CAMERA_FRAME, load_schema(CAMERA_FRAME_FILE)
        )
        for spec in config.blocks:
            sink.add_json_channel(
                topics.log_block_topic(spec.name),
                topics.log_block_schema(spec.name),
                log_block_json_schema(spec),
            )
        sink.add_protobuf_channel(topics.STM32_POSE, FrameTransform)
        sink.add_json_channel(
            topics.SYNC_MATCH, topics.SCHEMA_SYNC_MATCH, load_schema(SYNC_MATCH_FILE)
        )
        sink.add_protobuf_channel(topics.COLLECTOR_LOG, Log)
        if config.pilot is not None:
            sink.add_json_channel(
                topics.PILOT_SETPOINT,
                topics.SCHEMA_PILOT_SETPOINT,
                load_schema(PILOT_SETPOINT_FILE),
            )

    def handle(self, event: SessionEvent) -> None:
        if isinstance(event, RadioSample):
            self._sample(event)
        elif isinstance(event, DecodedFrame):
            self._frame(event)
        elif isinstance(event, SentSetpoint):
            self._setpoint(event)
        else:
            self.log(event.level, event.text, event.host_ns)

    def _setpoint(self, sent: SentSetpoint) -> None:
        t_ns = sent.host_send_ns
        body = messages.to_json(setpoint_message(sent))
        self.sink.write(topics.PILOT_SETPOINT, body, log_time_ns=t_ns, publish_time_ns=t_ns)
        self.setpoints += 1

    def log(self, level: str, text: str, host_ns: int | None = None) -> None:
        t_ns = time.time_ns() if host_ns is None else host_ns
        data = messages.collector_log(t_ns, _LEVELS[level], text)
        self.sink.write(topics.COLLECTOR_LOG, data, log_time_ns=t_ns, publish_time_ns=t_ns)

    def _sample(self, raw: RadioSample) -> None:
        epoch_before = self.epochs.epoch
        tick, epoch, _placed = self.epochs.push(raw.tick_raw, raw.host_receive_ns)
        if epoch != epoch_before and epoch_before >= 0:
            self.log(
                "warning",
                f"epoch: STM32 tick {raw.tick_raw} does not continue epoch {epoch_before} "
                f"(a reboot, or a host stalled over 1.5 s), epoch {epoch}",
                raw.host_receive_ns,
            )
        if raw.block == self.rate_block and not self.rate_checked:
            self._check_tick_rate(raw.tick_raw, raw.host_receive_ns)
        sample = StateSample(raw.block, tick, raw.tick_raw, epoch, raw.host_receive_ns, raw.values)
        t_dev = tick_time_ns(sample.tick)
        self.sink.write(
            topics.log_block_topic(sample.block),
            messages.log_block(sample),
            log_time_ns=sample.host_receive_ns,
            publish_time_ns=t_dev,
        )
        self.samples += 1
        if all(name in sample.values for name in POSE_VARIABLES):
            x, y, z, yaw = (float(sample.values[name]) for name in POSE_VARIABLES)
            pose = messages.pose_transform(sample.host_receive_ns, x, y, z, yaw)
            self.sink.write(
                topics.STM32_POSE, pose, log_time_ns=sample.host_receive_ns, publish_time_ns=t_dev
            )
        if self.matcher is not None:
            self.write_matches(self.matcher.add_state(sample))

    def _check_tick_rate(self, tick_raw: int, host_ns: int) -> None:
        """Warn once when the ticks run at another time scale than the matcher's (an emulator
        at --time-scale K recorded without ``--meta emulator.time_scale=K``: the clock lines
        are refused as implausible and a third of the frames go unmatched, segment by segment)."""
        self.rate.push(tick_raw, host_ns)
        if self.rate.ticks < 640:
            return
        self.rate_checked = True
        raw = self.config.metadata.get(topics.META_EMULATOR, {}).get("time_scale", "1")
        try:
            configured = float(raw)
        except ValueError:
            return
        if not configured > 0:
            return
        problem = time_scale_problem(self.rate.scale(TICK_PERIOD_NS), configured)
        if problem is not None:
            self.log("warning", f"sync: {problem}; then `dronet-collect resync`", host_ns)

    def _frame(self, frame: DecodedFrame) -> None:
        t_host = frame.host_receive_ns
        t_dev = t_host if frame.tickless else tick_time_ns(frame.tick)  # no device clock
        self.sink.write(
            topics.CAMERA_FRAME,
            messages.camera_frame(frame),
            log_time_ns=t_host,
            publish_time_ns=t_dev,
            sequence=frame.seq,
        )
        self.frames += 1
        self.cut_at_end = self.cut_at_end + 1 if frame.status is FrameStatus.TRUNCATED else 0
        wrote_image = bool(frame.jpeg) and frame.status not in (
            FrameStatus.UNDECODABLE,
            FrameStatus.TRUNCATED,
        )
        if wrote_image:
            self.sink.write(
                topics.CAMERA_IMAGE,
                messages.compressed_image(frame.jpeg, t_host),
                log_time_ns=t_host,
                publish_time_ns=t_dev,
                sequence=frame.seq,
            )
            self.images += 1
        self._frame_anomalies(frame)
        if self.matcher is not None:
            jpeg = frame.jpeg if wrote_image else b""
            event = FrameEvent(
                frame.seq,
                frame.tick,
                frame.epoch,
                t_host,
                frame.status.value,
                jpeg,
                frame.host_first_byte_ns,
            )
            self.write_matches(self.matcher.add_frame(event))

    def _frame_anomalies(self, frame: DecodedFrame) -> None:
        if frame.status is not FrameStatus.OK:
            self.log(
                "warning",
                f"anomaly: frame {frame.seq} {frame.status.value}"
                + ("" if frame.tickless else f" (tick {frame.tick})"),
                frame.host_receive_ns,
            )
        if frame.epoch != self.camera_epoch:
            self.camera_epoch = frame.epoch
            self.log("warning", f"epoch: GAP8 tick went back (reboot), camera epoch {frame.epoch}")
        counters = self.camera_counters()
        before, self.last_counters = self.last_counters, counters
        if counters.phantom_soi > before.phantom_soi:
            self.log("warning", f"anomaly: phantom SOI in the trailer before frame {frame.seq}")
        if counters.gaps > before.gaps:
            missing = counters.missing_frames - before.missing_frames
            self.log("warning", f"gap: about {missing} frames missing before frame {frame.seq}")

    def write_matches(self, found: Sequence[MatchMessage]) -> None:
        for match in found:
            self.sink.write(
                topics.SYNC_MATCH,
                messages.to_json(match.body),
                log_time_ns=match.log_time_ns,
                publish_time_ns=match.publish_time_ns,
            )
            self.matches += 1
