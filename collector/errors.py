"""Pure. Errors of the recording stage."""

from __future__ import annotations

from schemas.errors import DronetError


class RecordingError(DronetError):
    """A recording could not be made, read or repaired (bad URI, unreachable drone, bad file)."""


class SyncError(DronetError):
    """The streams of a recording cannot be matched (no state stream, no common epoch)."""
