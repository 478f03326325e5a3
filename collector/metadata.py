"""Pure. A recording's metadata records from ``--meta KEY=VALUE`` (``record.key`` for another
record) and ``--meta-file F.toml``; options override the file, characteristics are validated."""

from __future__ import annotations

import tomllib
from collections.abc import Sequence
from dataclasses import fields

from collector.errors import RecordingError
from schemas.acquisition import Characteristics
from schemas.errors import ConfigError
from schemas.topics import META_ACQUISITION, META_COLLECTOR, META_PILOT, META_SYNC

_KNOWN = tuple(f.name for f in fields(Characteristics))
_RESERVED = (
    META_COLLECTOR,
    META_SYNC,
    META_PILOT,
)  # written by the recorder, the matcher, the pilot


def _scalar(value: object, where: str) -> str:
    if isinstance(value, dict | list):
        raise RecordingError(f"{where} must be a single value, got {value!r}")
    return str(value).lower() if isinstance(value, bool) else str(value)


def build_metadata(
    pairs: Sequence[str], toml_text: str | None, *, source: str, today: str
) -> dict[str, dict[str, str]]:
    """Records by name; ``acquisition`` always present, its ``date`` defaulting to ``today``."""
    records: dict[str, dict[str, str]] = {META_ACQUISITION: {}}
    if toml_text is not None:
        try:
            doc = tomllib.loads(toml_text)
        except tomllib.TOMLDecodeError as err:
            raise RecordingError(f"bad metadata file {source!r}: {err}") from err
        for key, value in doc.items():
            if isinstance(value, dict):
                record = records.setdefault(key, {})
                for sub, sub_value in value.items():
                    record[sub] = _scalar(sub_value, f"{source}: [{key}] {sub}")
            else:
                records[META_ACQUISITION][key] = _scalar(value, f"{source}: {key}")
    for pair in pairs:
        key, sep, value = pair.partition("=")
        if not sep or not key:
            raise RecordingError(f"bad --meta {pair!r}; expected KEY=VALUE, e.g. light=dark")
        name, dot, sub = key.partition(".")
        if dot:
            records.setdefault(name, {})[sub] = value
        else:
            records[META_ACQUISITION][key] = value
    for name in _RESERVED:
        if name in records:
            raise RecordingError(f"metadata record {name!r} is written by the recorder itself")
    acquisition = records[META_ACQUISITION]
    unknown = sorted(set(acquisition) - set(_KNOWN))
    if unknown:
        raise RecordingError(
            f"unknown acquisition keys {unknown!r}; known: {list(_KNOWN)!r} "
            f"(use record.key for other metadata records)"
        )
    acquisition.setdefault("date", today)
    try:
        records[META_ACQUISITION] = Characteristics.from_metadata(acquisition).to_metadata()
    except ConfigError as err:
        raise RecordingError(f"{err}") from err
    return records
