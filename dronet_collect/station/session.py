"""Adapter. A session folder: ``acq-NNN.mcap`` kept, ``discarded/acq-NNN.mcap`` discarded,
``acq-NNN.mcap.part`` interrupted. Ids increment across restarts; nothing is ever deleted.
"""

from __future__ import annotations

import re
from collections.abc import Mapping
from dataclasses import dataclass
from enum import StrEnum
from pathlib import Path

from mcap.reader import make_reader

from collector.mcap_sink import PART_SUFFIX, READ_ERRORS
from schemas import topics
from schemas.acquisition import Characteristics
from schemas.errors import ConfigError

DISCARDED = "discarded"
PREFIX = "acq-"
_ID = re.compile(r"^acq-(\d+)\.mcap(\.part)?$")


class Status(StrEnum):
    RECORDING = "recording"
    REVIEW = "to review"  # stopped, file complete, kept until discarded
    KEPT = "kept"
    DISCARDED = "discarded"
    INTERRUPTED = "interrupted"  # a .part left by a crash: `dronet-collect recover` it


@dataclass(frozen=True, slots=True)
class Entry:
    acquisition_id: str
    status: Status
    path: Path


def acquisition_id(number: int) -> str:
    return f"{PREFIX}{number:03d}"


class SessionFolder:
    """The files of one session; every method touches only ``root`` and ``root/discarded``."""

    def __init__(self, root: Path) -> None:
        self.root = root
        self.discarded = root / DISCARDED

    def create(self) -> None:
        try:
            self.root.mkdir(parents=True, exist_ok=True)
        except OSError as err:
            raise ConfigError(
                f"cannot create the session folder {str(self.root)!r}: {err}"
            ) from err
        if not self.root.is_dir():
            raise ConfigError(f"{str(self.root)!r} is not a folder")

    def entries(self) -> list[Entry]:
        """Every acquisition found, by id."""
        found: dict[str, Entry] = {}
        for folder, kept in ((self.root, True), (self.discarded, False)):
            if not folder.is_dir():
                continue
            for path in folder.iterdir():
                m = _ID.match(path.name)
                if m is None or not path.is_file():
                    continue
                acq = path.name.split(".", 1)[0]
                if m.group(2):
                    status = Status.INTERRUPTED
                else:
                    status = Status.KEPT if kept else Status.DISCARDED
                if acq not in found or status is not Status.INTERRUPTED:
                    found[acq] = Entry(acq, status, path)
        return [found[k] for k in sorted(found)]

    def next_number(self) -> int:
        numbers = [int(e.acquisition_id.removeprefix(PREFIX)) for e in self.entries()]
        return max(numbers, default=0) + 1

    def path_of(self, acq: str) -> Path:
        return self.root / f"{acq}.mcap"

    def discard(self, acq: str) -> Path:
        """Move ``acq.mcap`` (and its overrides sidecar) into ``discarded/``."""
        source = self.path_of(acq)
        self.discarded.mkdir(exist_ok=True)
        target = self.discarded / source.name
        if target.exists():
            raise ConfigError(f"{str(target)!r} exists already; move it away first")
        source.replace(target)
        sidecar = self.root / f"{acq}.overrides.json"
        if sidecar.exists():
            sidecar.replace(self.discarded / sidecar.name)
        return target

    def restore(self, acq: str) -> Path:
        """Move a discarded acquisition back (Keep after Discard)."""
        source = self.discarded / f"{acq}.mcap"
        target = self.path_of(acq)
        if target.exists():
            raise ConfigError(f"{str(target)!r} exists already")
        source.replace(target)
        return target

    def last_characteristics(self) -> Characteristics | None:
        """The characteristics of the newest complete acquisition (kept or discarded)."""
        for entry in reversed(self.entries()):
            if entry.status in (Status.KEPT, Status.DISCARDED):
                found = read_characteristics(entry.path)
                if found is not None:
                    return found
        return None


def describe(c: Characteristics) -> str:
    """One line for the acquisition list: ``indoor · turns · none · normal · 0.5 m · ...``."""
    parts = [c.scenario.value, c.path.value, c.obstacles.value, c.light.value, f"{c.height_m} m"]
    parts += [x for x in (c.place_id, f"pilot {c.pilot}" if c.pilot else "", c.notes) if x]
    return " · ".join(parts)


def describe_file(path: Path) -> str:
    c = read_characteristics(path)
    return describe(c) if c is not None else ""


def time_scale_of(records: Mapping[str, Mapping[str, str]]) -> float:
    """The emulator's time scale a ``--meta emulator.time_scale=K`` record gives (else 1)."""
    try:
        return float(records.get(topics.META_EMULATOR, {}).get("time_scale", "1"))
    except ValueError:
        return 1.0


def read_characteristics(path: Path) -> Characteristics | None:
    try:
        with path.open("rb") as stream:
            for record in make_reader(stream).iter_metadata():
                if record.name == topics.META_ACQUISITION:
                    return Characteristics.from_metadata(dict(record.metadata))
    except (*READ_ERRORS, OSError, ConfigError):
        return None
    return None


__all__ = ["DISCARDED", "PART_SUFFIX", "Entry", "SessionFolder", "Status", "acquisition_id"]
