"""Pure. Errors of the pilot layer."""

from __future__ import annotations

from collector.errors import RecordingError


class PilotError(RecordingError):
    """The pilot cannot fly: no gamepad, no terminal, a bad mapping."""
