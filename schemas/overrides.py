"""Pure. The label-override sidecar ``<acquisition>.overrides.json`` beside the MCAP (JSON Schema
``schemas/json/Overrides.json``): frame edits made in the browser, applied by the build."""

from __future__ import annotations

import json
from dataclasses import dataclass, field

from schemas.errors import ConfigError

OVERRIDES_SUFFIX = ".overrides.json"
OVERRIDES_VERSION = 1


@dataclass(frozen=True, slots=True)
class FrameEdit:
    collision: int | None = None  # forced label 0/1; None keeps the rule's
    deleted: bool = False


@dataclass(frozen=True, slots=True)
class Overrides:
    acquisition_id: str
    frames: dict[int, FrameEdit] = field(default_factory=dict)  # keyed by frame_seq

    def with_edit(self, frame_seq: int, edit: FrameEdit) -> Overrides:
        """A copy with one frame's edit replaced (a no-op edit removes the entry)."""
        frames = dict(self.frames)
        if edit == FrameEdit():
            frames.pop(frame_seq, None)
        else:
            frames[frame_seq] = edit
        return Overrides(self.acquisition_id, frames)


def dump_overrides(overrides: Overrides) -> str:
    frames = {
        str(seq): {"collision": edit.collision, "deleted": edit.deleted}
        for seq, edit in sorted(overrides.frames.items())
    }
    doc = {
        "version": OVERRIDES_VERSION,
        "acquisition_id": overrides.acquisition_id,
        "frames": frames,
    }
    return json.dumps(doc, indent=1) + "\n"


def _edit(key: object, value: object) -> tuple[int, FrameEdit]:
    """One ``frames`` entry, its types checked as the JSON Schema says."""
    if not isinstance(key, str) or not key.isdecimal():
        raise ValueError(f"frame key {key!r} is not a frame_seq (a decimal integer)")
    if not isinstance(value, dict):
        raise ValueError(f"frame {key!r}: {value!r} is not an object")
    unknown = set(value) - {"collision", "deleted"}
    if unknown:
        raise ValueError(f"unknown keys {sorted(unknown)!r} for frame {key!r}")
    collision = value.get("collision")
    if collision is not None and (isinstance(collision, bool) or collision not in (0, 1)):
        raise ValueError(f"collision {collision!r} for frame {key!r} is not 0, 1 or null")
    deleted = value.get("deleted", False)
    if not isinstance(deleted, bool):
        raise ValueError(f"deleted {deleted!r} for frame {key!r} is not true or false")
    return int(key), FrameEdit(collision, deleted)


def parse_overrides(text: str, *, source: str) -> Overrides:
    """Parse a sidecar, every type checked; ``source`` names the file in error messages."""
    try:
        doc = json.loads(text)
        if not isinstance(doc, dict):
            raise ValueError(f"a JSON {type(doc).__name__}, not an object")
        unknown = set(doc) - {"version", "acquisition_id", "frames"}
        if unknown:
            raise ValueError(f"unknown keys {sorted(unknown)!r}")
        version = doc.get("version")
        if isinstance(version, bool) or version != OVERRIDES_VERSION:
            raise ValueError(f"version {version!r}, expected {OVERRIDES_VERSION}")
        if not isinstance(doc.get("acquisition_id"), str):
            raise ValueError(f"acquisition_id {doc.get('acquisition_id')!r} is not a string")
        frames = doc.get("frames")
        if not isinstance(frames, dict):
            raise ValueError(f"frames {frames!r} is not an object")
        edits = dict(_edit(key, value) for key, value in frames.items())
        return Overrides(doc["acquisition_id"], edits)
    except ValueError as err:
        raise ConfigError(f"bad overrides file {source!r}: {err}") from err
