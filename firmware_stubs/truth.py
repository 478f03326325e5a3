"""Adapter. Writes the emulator's ground truth: ``frames.parquet`` and ``samples.parquet``.

Times are simulated ns since the GPIO reset pulse (tick 0 of the first epoch). Nothing in the
product path reads these files; tests and benchmarks use them to measure sync and labels.

``frames.parquet``: one row per frame sent to a TCP client — ``seq, tick, exposure_ns,
latch_ns, range_true_mm, yaw_rate_cmd`` (normalised [-1, 1]), ``x_m, y_m, z_m, yaw_rad``, and
``yaw_rate_cmd_dps, exposure_time_ns, jpeg_bytes, jpeg_crc32, has_header`` and ``ahead``
(what ``range_true_mm`` measures to: wall, object, pedestrian or none).

``samples.parquet``: one row per LOGDATA packet sent — ``block`` (the block id), ``tick`` (the
STM32 counter, 32 bits; the wire carries its low 24), ``epoch`` (STM32 boot), ``true_ns``, and
one column per log variable by full name (``range.front``...), null where the block lacks it.
Values are what the host decodes (after packing to the fetch type).

``faults.json``: injected fault events that reached the host, by kind (``{"tcp_rst": 1,
"frames_jpeg_truncate": 4, "log_packets_short": 12, ...}``; see ``firmware_stubs.server``).
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path

import pyarrow as pa
import pyarrow.parquet as pq

from firmware_stubs.errors import EmulatorError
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
