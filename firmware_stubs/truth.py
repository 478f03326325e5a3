"""Adapter. The emulator's ground truth (``frames.parquet``, ``samples.parquet``, ``faults.json``;
with ``--pilot remote`` trajectory, setpoints, events); times in simulated ns since the reset
pulse; read only by tests and benchmarks."""

from __future__ import annotations

import json
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path

import pyarrow as pa
import pyarrow.parquet as pq

from firmware_stubs.errors import EmulatorError
from firmware_stubs.world.hover import RemoteFlight
from schemas.wire import LOG_TOC, LogType


@dataclass(slots=True)
class Truth:
    """What was sent, for frames.parquet and samples.parquet."""

    frames: list[dict[str, object]] = field(default_factory=list)
    samples: list[dict[str, object]] = field(default_factory=list)


FRAME_SCHEMA = pa.schema(
    [
        ("seq", pa.int64()),
        ("tick", pa.int64()),
        ("exposure_ns", pa.int64()),
        ("latch_ns", pa.int64()),
        ("range_true_mm", pa.int32()),
        ("yaw_rate_cmd", pa.float64()),
        ("x_m", pa.float64()),
        ("y_m", pa.float64()),
        ("z_m", pa.float64()),
        ("yaw_rad", pa.float64()),
        ("yaw_rate_cmd_dps", pa.float64()),
        ("exposure_time_ns", pa.int64()),
        ("jpeg_bytes", pa.int32()),
        ("jpeg_crc32", pa.int64()),
        ("has_header", pa.bool_()),
        ("ahead", pa.string()),
    ]
)
_INT_TYPES = {
    LogType.UINT8,
    LogType.UINT16,
    LogType.UINT32,
    LogType.INT8,
    LogType.INT16,
    LogType.INT32,
}
SAMPLE_SCHEMA = pa.schema(
    [("block", pa.int32()), ("tick", pa.int64()), ("epoch", pa.int32()), ("true_ns", pa.int64())]
    + [(v.full_name, pa.int64() if v.log_type in _INT_TYPES else pa.float64()) for v in LOG_TOC]
)


def _write_atomic(table: pa.Table, path: Path) -> None:
    tmp = path.with_name(path.name + ".part")
    pq.write_table(table, tmp)
    tmp.replace(path)


def write_truth(
    directory: Path,
    frames: list[dict[str, object]],
    samples: list[dict[str, object]],
    injected: Mapping[str, int] | None = None,
) -> None:
    """Write the truth files into ``directory`` (created if needed), each atomically."""
    try:
        directory.mkdir(parents=True, exist_ok=True)
        frame_cols = {name: [r.get(name) for r in frames] for name in FRAME_SCHEMA.names}
        sample_cols = {name: [r.get(name) for r in samples] for name in SAMPLE_SCHEMA.names}
        _write_atomic(pa.table(frame_cols, schema=FRAME_SCHEMA), directory / "frames.parquet")
        _write_atomic(pa.table(sample_cols, schema=SAMPLE_SCHEMA), directory / "samples.parquet")
        tmp = directory / "faults.json.part"
        tmp.write_text(json.dumps(dict(sorted((injected or {}).items())), indent=1) + "\n")
        tmp.replace(directory / "faults.json")
    except OSError as err:
        raise EmulatorError(f"cannot write the ground truth to {str(directory)!r}: {err}") from err


TRAJECTORY_SCHEMA = pa.schema(
    [("t_ns", pa.int64())]
    + [
        (name, pa.float64())
        for name in (
            "x_m", "y_m", "z_m", "yaw_rad", "vx_mps", "vy_mps", "vz_mps", "yaw_rate_rps",
            "roll_deg", "pitch_deg", "thrust",
        )
    ]
    + [("motors_on", pa.bool_()), ("upside_down", pa.bool_()), ("state", pa.string())]
    + [("info", pa.int32()), ("sp_kind", pa.string())]
    + [(n, pa.float64()) for n in ("sp_vx_mps", "sp_vy_mps", "sp_z_m", "sp_yaw_rate_dps")]
)  # fmt: skip
_SETPOINT_FIELDS = (
    "vx_mps", "vy_mps", "vz_mps", "z_m", "yaw_rate_dps", "roll_deg", "pitch_deg", "thrust",
)  # fmt: skip
SETPOINT_SCHEMA = pa.schema(
    [("t_ns", pa.int64()), ("port", pa.int8()), ("channel", pa.int8()), ("kind", pa.string())]
    + [("payload", pa.binary())]
    + [(name, pa.float64()) for name in _SETPOINT_FIELDS]
)
EVENT_SCHEMA = pa.schema(
    [("t_ns", pa.int64()), ("kind", pa.string()), ("detail", pa.string())]
    + [(name, pa.float64()) for name in ("x_m", "y_m", "z_m", "speed_mps")]
)


def write_flight_truth(directory: Path, flight: RemoteFlight) -> None:
    """trajectory.parquet, setpoints.parquet and events.parquet of a remote flight."""
    steps = flight.history
    trajectory = {
        "t_ns": [s.t_ns for s in steps],
        **{
            name: [float(getattr(s, name)) for s in steps] for name in TRAJECTORY_SCHEMA.names[1:12]
        },
        "motors_on": [s.motors_on for s in steps],
        "upside_down": [s.upside_down for s in steps],
        "state": [s.state.name.lower() for s in steps],
        "info": [s.info for s in steps],
        "sp_kind": [s.setpoint.kind for s in steps],
        "sp_vx_mps": [s.setpoint.vx_mps for s in steps],
        "sp_vy_mps": [s.setpoint.vy_mps for s in steps],
        "sp_z_m": [s.setpoint.z_m for s in steps],
        "sp_yaw_rate_dps": [s.setpoint.yaw_rate_dps for s in steps],
    }
    packets = flight.log.received
    setpoints: dict[str, list[object]] = {
        "t_ns": [p.t_ns for p in packets],
        "port": [p.port for p in packets],
        "channel": [p.channel for p in packets],
        "kind": [p.kind for p in packets],
        "payload": [p.payload for p in packets],
    }
    for name in _SETPOINT_FIELDS:
        setpoints[name] = [
            None if p.setpoint is None else float(getattr(p.setpoint, name)) for p in packets
        ]
    events = flight.log.events
    event_cols: dict[str, list[object]] = {
        name: [getattr(e, name) for e in events] for name in EVENT_SCHEMA.names
    }
    try:
        directory.mkdir(parents=True, exist_ok=True)
        _write_atomic(
            pa.table(trajectory, schema=TRAJECTORY_SCHEMA), directory / "trajectory.parquet"
        )
        _write_atomic(pa.table(setpoints, schema=SETPOINT_SCHEMA), directory / "setpoints.parquet")
        _write_atomic(pa.table(event_cols, schema=EVENT_SCHEMA), directory / "events.parquet")
    except OSError as err:
        raise EmulatorError(f"cannot write the flight truth to {str(directory)!r}: {err}") from err
