"""Adapter. Atomic output directories: build in a temp directory beside the target, rename at
the end; on any failure (or Ctrl-C) the temp directory is removed and nothing partial remains."""

from __future__ import annotations

import contextlib
import os
import secrets
import shutil
import tempfile
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import IO

from formats.errors import OutputError


@contextlib.contextmanager
def atomic_directory(target: Path, *, overwrite: bool = False) -> Iterator[Path]:
    """Yield a fresh temp directory that becomes ``target`` when the block succeeds."""
    if target.exists() and not overwrite:
        raise OutputError(
            f"output {str(target)!r} already exists; pass --overwrite or choose another --out"
        )
    if target.exists() and not target.is_dir():
        raise OutputError(f"output {str(target)!r} is a file; choose a directory for --out")
    parent = target.parent
    try:
        parent.mkdir(parents=True, exist_ok=True)
        tmp = Path(tempfile.mkdtemp(prefix=f".{target.name}.", suffix=".part", dir=parent))
    except OSError as err:
        raise OutputError(
            f"cannot write the output {str(target)!r} ({err.strerror or err}); choose a "
            "writable --out"
        ) from err
    try:
        yield tmp
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    try:
        if target.exists():
            old = Path(tempfile.mkdtemp(prefix=f".{target.name}.", suffix=".old", dir=parent))
            target.replace(old / target.name)
            tmp.replace(target)
            shutil.rmtree(old, ignore_errors=True)
        else:
            tmp.replace(target)
    except OSError as err:
        shutil.rmtree(tmp, ignore_errors=True)
        raise OutputError(f"cannot move the output into {str(target)!r}: {err}") from err


def write_atomically(path: Path, write: Callable[[IO[bytes]], object]) -> None:
    """Write ``path`` through a fresh temporary sibling, fsync, ``os.replace``: a reader sees the
    old file or the new one, never half; nothing partial remains on failure."""
    tmp = path.with_name(f".{path.name}.{os.getpid()}.{secrets.token_hex(4)}.tmp")
    try:
        with tmp.open("xb") as stream:
            write(stream)
            stream.flush()
            os.fsync(stream.fileno())
        tmp.replace(path)
    finally:
        tmp.unlink(missing_ok=True)
