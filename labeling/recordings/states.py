"""Adapter. The STM32 log blocks as one state table (Arrow's JSON reader, else message by
message), merged by host receive time."""

from __future__ import annotations

import io
from collections.abc import Mapping
from typing import Any

import msgspec
import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.json as pa_json
from numpy.typing import NDArray

from schemas import topics
from schemas.json_time import NS_PER_S

JSON_DECODER = msgspec.json.Decoder()  # what json.loads returns, ~2x faster on the log blocks


_ROW_KEYS = ("tick", "epoch", "host_receive_ns")


class FieldTypeError(ValueError):
    """A log block variable that is not a number (or null): the file is intact, its content
    is not ours."""


def _number(value: Any, field: str, index: int) -> Any:
    if value is None or (isinstance(value, int | float) and not isinstance(value, bool)):
        return value
    raise FieldTypeError(
        f"log block variable {field!r} of message {index} is {value!r}, not a number"
    )


def _block_columns(docs: list[dict[str, Any]]) -> dict[str, list[Any]]:
    """One block's messages as columns (every message of a block has the block's variables)."""
    columns: dict[str, list[Any]] = {k: [int(doc[k]) for doc in docs] for k in _ROW_KEYS}
    for group, values in docs[0].items():
        if isinstance(values, dict):
            for name in values:
                field = f"{group}.{name}"
                columns[field] = [_number(doc[group][name], field, i) for i, doc in enumerate(docs)]
    return columns


def _arrow_type(value: Any) -> pa.DataType | None:
    if isinstance(value, bool):
        return pa.bool_()
    if isinstance(value, int):
        return pa.int64()
    if isinstance(value, float):
        return pa.float64()
    return None


def block_table_arrow(datas: list[bytes]) -> dict[str, NDArray[Any]] | None:
    """One block's messages as :func:`_block_columns`' columns, parsed by Arrow against the
    schema of the first message (int -> int64, float -> float64, bool): None when a message
    does not fit it (another type, a missing or extra field, NaN, a newline in a message), and
    the caller decodes message by message instead, so the table is the same either way."""
    try:
        first = JSON_DECODER.decode(datas[0])
    except msgspec.DecodeError:
        return None
    if not isinstance(first, dict):
        return None
    fields: list[pa.Field] = []
    names: list[str] = []
    for key, value in first.items():
        if key == _TIME_KEY:  # {sec, nsec}: host_receive_ns is computed from it below
            if not isinstance(value, dict) or not all(type(value.get(k)) is int for k in _SEC_NSEC):
                return None
            fields.append(pa.field(key, pa.struct([(k, pa.int64()) for k in _SEC_NSEC])))
        elif isinstance(value, dict):
            children = [(name, _arrow_type(v)) for name, v in value.items()]
            if not children or any(t is None for _, t in children):
                return None
            fields.append(pa.field(key, pa.struct([(n, t) for n, t in children if t])))
            names += [f"{key}.{name}" for name, _ in children]
        else:
            kind = _arrow_type(value)
            if kind is None:
                return None
            fields.append(pa.field(key, kind))
    timed = _TIME_KEY in first
    if timed == (_KEY in first) or not all(
        type(first.get(key)) is int for key in _ROW_KEYS if not (timed and key == _KEY)
    ):
        return None  # the row keys are ints (int() of anything else: the slow path decides)
    blob = b"\n".join(datas)
    if blob.count(b"\n") != len(datas) - 1:
        return None
    try:
        table = pa_json.read_json(
            io.BytesIO(blob),
            read_options=pa_json.ReadOptions(use_threads=False, block_size=len(blob) + 1),
            parse_options=pa_json.ParseOptions(
                explicit_schema=pa.schema(fields), unexpected_field_behavior="error"
            ),
        ).flatten()
    except (pa.ArrowException, ValueError, TypeError, OverflowError):  # the slow path decides
        return None
    if table.num_rows != len(datas) or any(c.null_count for c in table.columns):
        return None
    columns = {
        name: table.column(name).to_numpy() for name in _ROW_KEYS if name != _KEY or not timed
    }
    if timed:
        sec, nsec = (table.column(f"{_TIME_KEY}.{k}").to_numpy() for k in _SEC_NSEC)
        if (nsec < 0).any() or (nsec >= NS_PER_S).any() or (sec < 0).any():
            return None  # what with_ns_times refuses: the slow path names the message
        columns[_KEY] = sec * NS_PER_S + nsec
    return {name: columns[name] for name in _ROW_KEYS} | {
        name: table.column(name).to_numpy() for name in names
    }


def state_table(docs: Mapping[str, list[dict[str, Any]]], block_topics: list[str]) -> pd.DataFrame:
    blocks = {t: pd.DataFrame(_block_columns(docs[t])) for t in block_topics if docs.get(t)}
    return merge_blocks(blocks)


def merge_blocks(blocks: Mapping[str, pd.DataFrame]) -> pd.DataFrame:
    """The base block's rows (``range``) with each other block's nearest sample merged in."""
    if not blocks:
        return pd.DataFrame(columns=list(_ROW_KEYS))
    columns = {t: {c: table[c].to_numpy() for c in table.columns} for t, table in blocks.items()}
    merged = _merge_nearest(_base_and_others(columns))
    if merged is not None:
        return merged
    base_topic = _base_topic(blocks)
    table = blocks[base_topic].sort_values(_KEY, kind="stable")
    for topic in sorted(set(blocks) - {base_topic}):
        other = blocks[topic].sort_values(_KEY, kind="stable")
        other = other.drop(columns=["tick", "epoch"])
        table = pd.merge_asof(table, other, on=_KEY, direction="nearest")
    return table.reset_index(drop=True)


_KEY = "host_receive_ns"


_TIME_KEY = "host_receive_time"  # what the messages hold since times became {sec, nsec}


_SEC_NSEC = ("sec", "nsec")


_Columns = dict[str, NDArray[Any]]


def _base_topic(blocks: Mapping[str, object]) -> str:
    base_topic = topics.log_block_topic("range")
    return base_topic if base_topic in blocks else sorted(blocks)[0]


def _base_and_others(blocks: Mapping[str, _Columns]) -> list[_Columns]:
    """The base block first, then the others by topic: the order of the merged columns."""
    base_topic = _base_topic(blocks)
    return [blocks[base_topic], *(blocks[t] for t in sorted(set(blocks) - {base_topic}))]


def _merge_nearest(blocks: list[_Columns]) -> pd.DataFrame | None:
    """What :func:`merge_blocks` does with pandas (each table sorted on the receive time, then
    ``pd.merge_asof(base, other, on=host_receive_ns, direction="nearest")`` per other block,
    without their tick and epoch), on numpy columns and built into one table: each base row
    takes the other block's nearest row, the earlier one on a tie (the last of equal keys
    before, the first of equal keys after: merge_asof's choice, property-tested against it).
    None (the caller merges with pandas) when a name repeats (merge_asof adds suffixes), a block
    is empty or a key is not an integer."""
    base, others = blocks[0], blocks[1:]
    if any(_KEY not in b or b[_KEY].dtype.kind != "i" or not len(b[_KEY]) for b in blocks):
        return None
    order = np.argsort(base[_KEY], kind="stable")
    keys = base[_KEY][order]
    columns: dict[str, NDArray[Any]] = {c: values[order] for c, values in base.items()}
    for other in others:
        added = [c for c in other if c not in (_KEY, "tick", "epoch")]
        if set(added) & set(columns):
            return None
        other_order = np.argsort(other[_KEY], kind="stable")
        other_keys = other[_KEY][other_order]
        last = len(other_keys) - 1
        before = np.searchsorted(other_keys, keys, side="right") - 1  # last key <= the row's
        after = np.searchsorted(other_keys, keys, side="left")  # first key >= the row's
        has_before, has_after = before >= 0, after <= last
        gap_before = keys - other_keys[np.maximum(before, 0)]
        gap_after = other_keys[np.minimum(after, last)] - keys
        take_after = ~has_before | (has_after & (gap_after < gap_before))
        rows = other_order[np.where(take_after, after, before)]
        for column in added:
            columns[column] = other[column][rows]
    return pd.DataFrame(columns)
