"""Facade of the sync stage: the GPIO-tick clock model and the frame-to-state matcher;
``synchronise`` (a whole recording) and ``SyncEngine`` (online) give identical matches."""

from collector.sync.engine import SyncEngine
from collector.sync.model import (
    CTRL_YAW_VAR,
    POSE_VARS,
    RANGE_VAR,
    STATUS_VAR,
    YAW_CMD_VAR,
    FrameTable,
    StateTable,
    SyncConfig,
    SyncSummary,
)
from collector.sync.offline import SyncResult, synchronise

__all__ = [
    "CTRL_YAW_VAR",
    "POSE_VARS",
    "RANGE_VAR",
    "STATUS_VAR",
    "YAW_CMD_VAR",
    "FrameTable",
    "StateTable",
    "SyncConfig",
    "SyncEngine",
    "SyncResult",
    "SyncSummary",
    "synchronise",
]
