"""Adapter. A sequence's overrides file: read (missing = none) and written atomically."""

from __future__ import annotations

from pathlib import Path

from formats.atomic import write_atomically
from labeling.errors import BrowseError
from schemas.errors import ConfigError
from schemas.overrides import Overrides, dump_overrides, parse_overrides


def read_overrides(path: Path | None, acquisition_id: str) -> Overrides:
    """The sidecar's edits, or no edits when there is no sidecar yet."""
    if path is None or not path.exists():
        return Overrides(acquisition_id)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as err:
        raise BrowseError(f"cannot read overrides {str(path)!r}: {err}; check permissions") from err
    try:
        overrides = parse_overrides(text, source=str(path))
    except ConfigError as err:
        raise BrowseError(f"{err}; fix or remove the file") from err
    if overrides.acquisition_id != acquisition_id:
        raise BrowseError(
            f"overrides {str(path)!r} are for {overrides.acquisition_id!r}, not "
            f"{acquisition_id!r}; rename or remove the file"
        )
    return overrides


def write_overrides(path: Path, overrides: Overrides) -> None:
    """Replace the sidecar atomically: a reader sees the old file or the new one, never half."""
    data = dump_overrides(overrides).encode("utf-8")
    try:
        write_atomically(path, lambda stream: stream.write(data))
    except OSError as err:
        raise BrowseError(
            f"cannot save overrides {str(path)!r}: {err}; check the directory is writable"
        ) from err
