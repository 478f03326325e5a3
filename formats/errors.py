"""Pure. Errors of the shared file formats."""

from __future__ import annotations

from schemas.errors import DronetError


class OutputError(DronetError):
    """An output file or folder cannot be written (exists, not a folder, not writable)."""
