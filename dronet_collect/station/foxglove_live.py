"""Adapter. The live link's topics served to the Foxglove app (foxglove-sdk WebSocket server) with
the recordings' schemas and bytes; never blocks the link (bounded drop-oldest queue, own thread)."""

from __future__ import annotations

import threading
from collections import deque
from typing import Any

import foxglove
from foxglove_schemas_protobuf.CompressedImage_pb2 import CompressedImage
from foxglove_schemas_protobuf.FrameTransform_pb2 import FrameTransform
from foxglove_schemas_protobuf.Log_pb2 import Log
from mcap_protobuf.schema import build_file_descriptor_set

from collector import messages
from collector.camera.frame import DecodedFrame, FrameStatus
from collector.live import LinkEvent, LiveLink
from collector.matching import StateSample
from collector.messages import LogLevel
from collector.radio import RadioSample
from collector.session import POSE_VARIABLES, LogEvent
from collector.sync.clock import EpochRule, EpochTracker
from schemas import topics
from schemas.json_schemas import CAMERA_FRAME_FILE, load_schema, log_block_json_schema

QUEUE_EVENTS = 4096
_LEVELS = {"info": LogLevel.INFO, "warning": LogLevel.WARNING, "error": LogLevel.ERROR}


def _protobuf(message_class: Any) -> foxglove.Schema:
    return foxglove.Schema(
        name=message_class.DESCRIPTOR.full_name,
        encoding="protobuf",
        data=build_file_descriptor_set(message_class).SerializeToString(),
    )


class FoxgloveBridge:
    """A link subscriber publishing every event on the Foxglove WebSocket server."""

    def __init__(self, link: LiveLink, *, host: str = "127.0.0.1", port: int = 8765) -> None:
        self._link = link
        self._events: deque[LinkEvent] = deque(maxlen=QUEUE_EVENTS)
        self._wake = threading.Event()
        self._stop = threading.Event()
        self._unwrap = EpochTracker(EpochRule())
        self._context = foxglove.Context()
        ctx = self._context
        self._image = foxglove.Channel(
            topics.CAMERA_IMAGE,
            schema=_protobuf(CompressedImage),
            message_encoding="protobuf",
            context=ctx,
        )
        self._frame = foxglove.Channel(
            topics.CAMERA_FRAME,
            schema=foxglove.Schema(
                name=topics.SCHEMA_CAMERA_FRAME,
                encoding="jsonschema",
                data=load_schema(CAMERA_FRAME_FILE),
            ),
            message_encoding="json",
            context=ctx,
        )
        self._blocks = {
            spec.name: foxglove.Channel(
                topics.log_block_topic(spec.name),
                schema=foxglove.Schema(
                    name=topics.log_block_schema(spec.name),
                    encoding="jsonschema",
                    data=log_block_json_schema(spec),
                ),
                message_encoding="json",
                context=ctx,
            )
            for spec in link.config.blocks
        }
        self._pose = foxglove.Channel(
            topics.STM32_POSE,
            schema=_protobuf(FrameTransform),
            message_encoding="protobuf",
            context=ctx,
        )
        self._log = foxglove.Channel(
            topics.COLLECTOR_LOG, schema=_protobuf(Log), message_encoding="protobuf", context=ctx
        )
        self._server = foxglove.start_server(
            name="dronet-collect", host=host, port=port, context=ctx
        )
        self._thread = threading.Thread(target=self._run, name="foxglove", daemon=True)
        self._thread.start()
        link.subscribe(self)

    @property
    def port(self) -> int:
        return int(self._server.port)

    # ------------------------------------------------------------------ subscriber
    def handle(self, event: LinkEvent) -> None:
        self._events.append(event)
        self._wake.set()

    def idle(self) -> None:
        pass

    def close(self) -> None:
        self._link.unsubscribe(self)
        self._stop.set()
        self._wake.set()
        self._thread.join(timeout=5)
        self._server.stop()

    # ------------------------------------------------------------------ publishing
    def _run(self) -> None:
        while not self._stop.is_set():
            self._wake.wait(0.1)
            self._wake.clear()
            while self._events:
                self._publish(self._events.popleft())

    def _publish(self, event: LinkEvent) -> None:
        if isinstance(event, DecodedFrame):
            t = event.host_receive_ns
            self._frame.log(messages.camera_frame(event), log_time=t)
            if event.jpeg and event.status not in (FrameStatus.UNDECODABLE, FrameStatus.TRUNCATED):
                self._image.log(messages.compressed_image(event.jpeg, t), log_time=t)
        elif isinstance(event, RadioSample):
            tick, epoch, _ = self._unwrap.push(event.tick_raw, event.host_receive_ns)
            sample = StateSample(
                event.block, tick, event.tick_raw, epoch, event.host_receive_ns, event.values
            )
            t = event.host_receive_ns
            channel = self._blocks.get(event.block)
            if channel is not None:
                channel.log(messages.log_block(sample), log_time=t)
            if all(name in event.values for name in POSE_VARIABLES):
                x, y, z, yaw = (float(event.values[name]) for name in POSE_VARIABLES)
                self._pose.log(messages.pose_transform(t, x, y, z, yaw), log_time=t)
        elif isinstance(event, LogEvent):
            level = _LEVELS.get(event.level, LogLevel.INFO)
            self._log.log(
                messages.collector_log(event.host_ns, level, event.text), log_time=event.host_ns
            )
