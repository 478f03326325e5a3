"""Adapter. A sequence's overrides file: read (missing = none) and written atomically."""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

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
    text = dump_overrides(overrides)
    try:
        fd, tmp_name = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
        try:
            with os.fdopen(fd, "w", encoding="utf-8") as tmp:
                tmp.write(text)
                tmp.flush()
                os.fsync(tmp.fileno())
            Path(tmp_name).replace(path)
        except BaseException:
            Path(tmp_name).unlink(missing_ok=True)
            raise
    except OSError as err:
        raise BrowseError(
            f"cannot save overrides {str(path)!r}: {err}; check the directory is writable"
        ) from err
