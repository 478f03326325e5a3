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
    return _one_line(str(value).lower() if isinstance(value, bool) else str(value), where)


def _one_line(text: str, where: str) -> str:
    """Metadata is shown in one-line tables (inspect, the data card): no control characters."""
    if any(ord(c) < 0x20 or ord(c) == 0x7F for c in text):
        raise RecordingError(
            f"{where} {text!r} holds a newline or another control character; give one line"
        )
    return text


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
            _one_line(key, f"{source}: key")
            if isinstance(value, dict):
                record = records.setdefault(key, {})
                for sub, sub_value in value.items():
                    _one_line(sub, f"{source}: [{key}] key")
                    record[sub] = _scalar(sub_value, f"{source}: [{key}] {sub}")
            else:
                records[META_ACQUISITION][key] = _scalar(value, f"{source}: {key}")
    for pair in pairs:
        key, sep, value = pair.partition("=")
        if not sep or not key:
            raise RecordingError(f"bad --meta {pair!r}; expected KEY=VALUE, e.g. light=dark")
        _one_line(pair, "--meta")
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
