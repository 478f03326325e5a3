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


def parse_overrides(text: str, *, source: str) -> Overrides:
    """Parse a sidecar; ``source`` names the file in error messages."""
    try:
        doc = json.loads(text)
        if doc.get("version") != OVERRIDES_VERSION:
            raise ValueError(f"version {doc.get('version')!r}, expected {OVERRIDES_VERSION}")
        frames: dict[int, FrameEdit] = {}
        for key, value in doc["frames"].items():
            unknown = set(value) - {"collision", "deleted"}
            if unknown:
                raise ValueError(f"unknown keys {sorted(unknown)!r} for frame {key!r}")
            collision = value.get("collision")
            if collision not in (None, 0, 1):
                raise ValueError(f"collision {collision!r} for frame {key!r} is not 0, 1 or null")
            frames[int(key)] = FrameEdit(collision, bool(value.get("deleted", False)))
        return Overrides(str(doc["acquisition_id"]), frames)
    except (ValueError, KeyError, TypeError, AttributeError) as err:
        raise ConfigError(f"bad overrides file {source!r}: {err}") from err
