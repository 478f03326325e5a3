"""Pure. Errors of the dataset build and the browser."""

from __future__ import annotations

from schemas.errors import DronetError


class DatasetError(DronetError):
    """Recordings cannot be turned into a dataset (not ours, truncated, empty, unwritable out)."""


class BrowseError(DronetError):
    """The browser cannot open a path or save an edit."""
