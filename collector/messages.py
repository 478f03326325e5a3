"""Pure. The bytes of every message the recorder writes: Foxglove's protobuf schemas and our JSON
(``schemas/json``); ``timestamp`` fields = host receive time (the ``log_time`` clock)."""

from __future__ import annotations

import json
import math
from collections.abc import Mapping
from enum import IntEnum
from typing import Any

from foxglove_schemas_protobuf.CompressedImage_pb2 import CompressedImage
from foxglove_schemas_protobuf.FrameTransform_pb2 import FrameTransform
from foxglove_schemas_protobuf.Log_pb2 import Log
from foxglove_schemas_protobuf.Quaternion_pb2 import Quaternion
from foxglove_schemas_protobuf.Vector3_pb2 import Vector3
from google.protobuf.timestamp_pb2 import Timestamp

from collector.camera.frame import DecodedFrame
from collector.matching import StateSample
from schemas.json_time import time_json
from schemas.topics import FRAME_CAMERA, FRAME_DRONE, FRAME_WORLD
from schemas.wire import TICK_PERIOD_NS

PROTOBUF_TYPES = {
    "foxglove.CompressedImage": CompressedImage,
    "foxglove.FrameTransform": FrameTransform,
    "foxglove.Log": Log,
}


class LogLevel(IntEnum):
    """foxglove.Log.Level."""

    DEBUG = 1
    INFO = 2
    WARNING = 3
    ERROR = 4


def tick_time_ns(tick: int) -> int:
    """Device time of a tick: ns since tick 0 of its epoch (nominal 15 ms per tick)."""
    return max(tick, 0) * TICK_PERIOD_NS


def _timestamp(t_ns: int) -> Timestamp:
    return Timestamp(seconds=t_ns // 1_000_000_000, nanos=t_ns % 1_000_000_000)


def compressed_image(jpeg: bytes, host_receive_ns: int) -> bytes:
    msg = CompressedImage(
        timestamp=_timestamp(host_receive_ns), frame_id=FRAME_CAMERA, data=jpeg, format="jpeg"
    )
    return msg.SerializeToString()


def pose_transform(
    host_receive_ns: int, x_m: float, y_m: float, z_m: float, yaw_deg: float
) -> bytes:
    """world -> drone from stateEstimate (yaw only: roll and pitch are on another block)."""
    half = math.radians(yaw_deg) / 2.0
    msg = FrameTransform(
        timestamp=_timestamp(host_receive_ns),
        parent_frame_id=FRAME_WORLD,
        child_frame_id=FRAME_DRONE,
        translation=Vector3(x=x_m, y=y_m, z=z_m),
        rotation=Quaternion(x=0.0, y=0.0, z=math.sin(half), w=math.cos(half)),
    )
    return msg.SerializeToString()


def collector_log(host_ns: int, level: LogLevel, text: str) -> bytes:
    msg = Log(
        timestamp=_timestamp(host_ns),
        level=Log.Level.Value(level.name),
        message=text,
        name="collector",
    )
    return msg.SerializeToString()


def _finite(value: Any) -> Any:
    """JSON has no NaN/Infinity: a non-finite float becomes null."""
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def to_json(body: Mapping[str, object]) -> bytes:
    return json.dumps(body, separators=(",", ":"), allow_nan=False).encode()


def camera_frame(frame: DecodedFrame) -> bytes:
    body: dict[str, object] = {
        "seq": frame.seq,
        **({} if frame.tickless else {"tick": frame.tick}),  # a CPX frame has none
        "epoch": frame.epoch,
        "size_bytes": len(frame.jpeg),
        "status": frame.status.value,
        "host_receive_time": time_json(frame.host_receive_ns),
    }
    if frame.host_first_byte_ns >= 0:
        body["host_first_byte_time"] = time_json(frame.host_first_byte_ns)
    if frame.nina_order is not None:
        body["nina_order"] = frame.nina_order.value
    return to_json(body)


def log_block(sample: StateSample) -> bytes:
    """``{"tick", "tick_raw", "epoch", "host_receive_time", "<group>": {"<name>": value}}``."""
    body: dict[str, Any] = {
        "tick": sample.tick,
        "tick_raw": sample.tick_raw,
        "epoch": sample.epoch,
        "host_receive_time": time_json(sample.host_receive_ns),
    }
    for full_name, value in sample.values.items():
        group, _, name = full_name.partition(".")
        body.setdefault(group, {})[name] = _finite(value)
    return to_json(body)
