"""Adapter. The output rule of every command: an output never overlaps an input, and
``--overwrite`` replaces only what the same command made before (``check_output``)."""

from __future__ import annotations

import os
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from pathlib import Path

from formats.errors import OutputError


@dataclass(frozen=True, slots=True)
class OutputCheck:
    """An output that may be written: new, or replacing an earlier one of the same command."""

    path: Path
    replaces: str | None = None  # what the existing output is, None when there is none

    def replaced_line(self) -> str | None:
        """The line a command prints after replacing an earlier output, else None."""
        if self.replaces is None:
            return None
        return f"replaced {str(self.path)!r} ({self.replaces})"


def _real(path: Path) -> Path:
    return Path(os.path.realpath(path))  # symlinks resolved; a loop or a missing tail kept


def overlap(out: Path, source: Path) -> str | None:
    """How ``out`` overlaps ``source`` ("is", "contains", "lies inside"), or None."""
    real_out, real_source = _real(out), _real(source)
    if real_out == real_source:
        return "is"
    try:
        if out.samefile(source):  # a hard link, a bind mount
            return "is"
    except OSError:
        pass  # one of them does not exist: not the same file
    if real_source.is_relative_to(real_out):
        return "contains"
    if real_out.is_relative_to(real_source):
        return "lies inside"
    return None


def check_output(
    out: Path,
    inputs: Iterable[Path],
    *,
    option: str,
    overwrite: bool,
    kind: str,
    ours: Callable[[Path], bool],
) -> OutputCheck:
    """Refuse ``out`` when it is, contains or lies inside one of ``inputs``; refuse an existing
    ``out`` unless ``overwrite`` and ``ours(out)`` (it is ``kind``, e.g. "a dataset made by
    `dronet-collect build`"). Touches nothing."""
    for source in inputs:
        relation = overlap(out, source)
        if relation is not None:
            raise OutputError(
                f"{option} {str(out)!r} {relation} the input {str(source)!r}: writing it would "
                f"destroy what the command reads; give {option} a path outside the input"
            )
    if not os.path.lexists(out):
        return OutputCheck(out)
    if not ours(out):
        raise OutputError(
            f"{option} {str(out)!r} already exists and is not {kind}; nothing was replaced: "
            f"choose another {option}"
        )
    if not overwrite:
        raise OutputError(
            f"{option} {str(out)!r} already exists ({kind}); pass --overwrite to replace it or "
            f"choose another {option}"
        )
    return OutputCheck(out, replaces=kind)
