"""Pure. A whole recording through one :class:`SyncEngine`: every match and the summary."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from collector.sync.engine import SyncEngine
from collector.sync.match import SyncMatch
from collector.sync.model import (
    FrameTable,
    StateTable,
    SyncConfig,
    SyncSummary,
)


@dataclass(frozen=True, slots=True)
class SyncResult:
    matches: tuple[SyncMatch, ...]
    summary: SyncSummary
    engine: SyncEngine  # finished; ``refined_series`` gives the placed state times


def synchronise(frames: FrameTable, states: Sequence[StateTable], config: SyncConfig) -> SyncResult:
    """Offline: match every frame of a recording (the same engine as online, fed at once)."""
    engine = SyncEngine([t.spec for t in states], config)
    blocks = np.concatenate(
        [np.full(t.tick_raw.size, i, dtype=np.int64) for i, t in enumerate(states)]
        or [np.zeros(0, dtype=np.int64)]
    )
    hosts = np.concatenate([t.host_ns for t in states] or [np.zeros(0, dtype=np.int64)])
    rows = np.concatenate(
        [np.arange(t.tick_raw.size, dtype=np.int64) for t in states]
        or [np.zeros(0, dtype=np.int64)]
    )
    names = [t.spec.variables for t in states]
    columns = [
        [np.asarray(t.values[v], dtype=np.float64) for v in t.spec.variables] for t in states
    ]
    for i in np.lexsort((blocks, hosts)):
        b, r = int(blocks[i]), int(rows[i])
        table = states[b]
        values = tuple(float(col[r]) for col in columns[b])
        engine.push_state_values(b, int(table.tick_raw[r]), int(table.host_ns[r]), values)
    del names
    for j in range(frames.seq.size):
        engine.push_frame(
            int(frames.seq[j]),
            int(frames.tick[j]),
            int(frames.host_ns[j]),
            float(frames.shift_px[j]),
            bool(frames.ok[j]),
            first_byte_ns=-1 if frames.first_byte_ns is None else int(frames.first_byte_ns[j]),
            size_bytes=0 if frames.size_bytes is None else int(frames.size_bytes[j]),
            mean_linear=math.nan if frames.mean_linear is None else float(frames.mean_linear[j]),
        )
    matches = engine.finish()
    return SyncResult(tuple(matches), engine.summary(), engine)
