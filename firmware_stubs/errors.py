"""Pure. Errors of the emulated hardware."""

from __future__ import annotations

from schemas.errors import DronetError


class EmulatorError(DronetError):
    """The emulator cannot start as asked (unknown scenario or fault, port in use)."""
