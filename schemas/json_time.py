"""Pure. Host times in our JSON messages as Foxglove ``time`` objects ``{"sec", "nsec"}`` (int ns
since the Unix epoch exceed 2^53); :func:`with_ns_times` gives readers the integer ns, also from
older recordings' ``host_receive_ns``."""

from __future__ import annotations

from collections.abc import MutableMapping
from typing import Any, Final

NS_PER_S: Final = 1_000_000_000
# (the field in a message, the integer ns key readers use): files before held the second
TIME_FIELDS: Final = (
    ("host_receive_time", "host_receive_ns"),
    ("host_first_byte_time", "host_first_byte_ns"),
)


def time_json(t_ns: int) -> dict[str, int]:
    """ns since the Unix epoch as a Foxglove time: ``{"sec": s, "nsec": 0..999999999}``."""
    sec, nsec = divmod(int(t_ns), NS_PER_S)
    return {"sec": sec, "nsec": nsec}


def time_ns(value: Any) -> int:
    """A Foxglove time object (or a plain integer of ns) as integer ns; ValueError otherwise."""
    if isinstance(value, dict):
        sec, nsec = value.get("sec"), value.get("nsec")
        if type(sec) is int and type(nsec) is int and 0 <= nsec < NS_PER_S:
            return sec * NS_PER_S + nsec
        raise ValueError(f"not a time object {{sec, nsec < 1e9}}: {value!r}")
    if type(value) is int:
        return value
    raise ValueError(f"not a time: {value!r}")


def with_ns_times(doc: MutableMapping[str, Any]) -> MutableMapping[str, Any]:
    """``doc`` (changed in place) with ``host_*_ns`` integers for its ``host_*_time`` objects,
    so one reader takes files of either form; ValueError for a malformed time."""
    for field, key in TIME_FIELDS:
        if field in doc:
            doc[key] = time_ns(doc.pop(field))
    return doc


def json_time_schema(description: str) -> dict[str, Any]:
    """The JSON Schema of one time field (Foxglove's ``time``)."""
    return {
        "type": "object",
        "title": "time",
        "description": description,
        "properties": {
            "sec": {"type": "integer", "minimum": 0, "description": "whole seconds"},
            "nsec": {
                "type": "integer",
                "minimum": 0,
                "maximum": 999_999_999,
                "description": "nanoseconds within the second",
            },
        },
        "required": ["sec", "nsec"],
    }
