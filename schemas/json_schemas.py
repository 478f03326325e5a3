"""Adapter. The packaged JSON Schemas of our MCAP messages, as bytes for MCAP schema records; the
log-block schema is generated from its :class:`~schemas.wire.LogBlockSpec` (nested by group)."""

from __future__ import annotations

import json
from importlib import resources
from typing import Any

from schemas.json_time import json_time_schema
from schemas.topics import log_block_schema
from schemas.wire import LOG_TOC, LogBlockSpec, LogType

CAMERA_FRAME_FILE = "CameraFrame.json"
SYNC_MATCH_FILE = "SyncMatch.json"
PILOT_SETPOINT_FILE = "PilotSetpoint.json"
OVERRIDES_FILE = "Overrides.json"

_JSON_TYPES = {
    LogType.FLOAT: "number",
    LogType.FP16: "number",
}


def load_schema(file_name: str) -> bytes:
    """The bytes of one packaged schema file, e.g. ``load_schema(CAMERA_FRAME_FILE)``."""
    return resources.files("schemas").joinpath("json", file_name).read_bytes()


def log_block_json_schema(spec: LogBlockSpec) -> bytes:
    """JSON Schema of one log block's messages on ``/stm32/<spec.name>``."""
    types = {v.full_name: v for v in LOG_TOC}
    groups: dict[str, dict[str, Any]] = {}
    for full_name in spec.variables:
        var = types[full_name]
        group = groups.setdefault(var.group, {"type": "object", "properties": {}})
        group["properties"][var.name] = {
            "type": _JSON_TYPES.get(var.log_type, "integer"),
            "description": f"{var.log_type.value}, {var.unit}",
        }
    schema = {
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        "title": log_block_schema(spec.name),
        "description": f"STM32 log block {spec.name!r} every {spec.period_ms} ms",
        "type": "object",
        "properties": {
            "tick": {"type": "integer", "description": "unwrapped GPIO tick"},
            "tick_raw": {"type": "integer", "description": "the 24-bit tick as received"},
            "epoch": {"type": "integer", "description": "STM32 clock epoch (reboots start one)"},
            "host_receive_time": json_time_schema("host receive time, since the Unix epoch"),
            **groups,
        },
        "required": ["tick", "tick_raw", "epoch", "host_receive_time"],
    }
    return json.dumps(schema, indent=1).encode()
