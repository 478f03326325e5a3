"""Adapter. A built dataset as Hugging Face ``datasets`` loads it: the features of the frame
schema (in each Parquet file's schema metadata under ``huggingface``) and the card's YAML front
matter: the ``configs`` that map each split directory to its HF name (``valid`` is ``validation``).
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from typing import Any, Final

import pyarrow as pa

HF_METADATA_KEY: Final = b"huggingface"
HF_SPLITS: Final = {"train": "train", "valid": "validation", "test": "test"}
COLLISION_NAMES: Final = ("free", "collision")  # ClassLabel: 0 free, 1 collision
IMAGE_COLUMN: Final = "image"
COLLISION_COLUMN: Final = "collision"

_VALUE_DTYPES: Final = {
    pa.string(): "string",
    pa.binary(): "binary",
    pa.bool_(): "bool",
    pa.int8(): "int8",
    pa.int16(): "int16",
    pa.int32(): "int32",
    pa.int64(): "int64",
    pa.float32(): "float32",
    pa.float64(): "float64",
}
# the Hub's size buckets: (upper bound, name), the first whose bound exceeds the row count
_SIZE_CATEGORIES: Final = (
    (1_000, "n<1K"),
    (10_000, "1K<n<10K"),
    (100_000, "10K<n<100K"),
    (1_000_000, "100K<n<1M"),
    (10_000_000, "1M<n<10M"),
    (100_000_000, "10M<n<100M"),
)


def features(schema: pa.Schema) -> dict[str, Any]:
    """``datasets.Features.to_dict()`` of a frame schema: ``image`` an ``Image`` (JPEG bytes),
    ``collision`` a ``ClassLabel`` (free, collision), every other column a typed ``Value``."""
    out: dict[str, Any] = {}
    for field in schema:
        if field.name == IMAGE_COLUMN:
            out[field.name] = {"_type": "Image"}
        elif field.name == COLLISION_COLUMN:
            out[field.name] = {"names": list(COLLISION_NAMES), "_type": "ClassLabel"}
        else:
            dtype = _VALUE_DTYPES.get(field.type)
            if dtype is None:  # pragma: no cover - the frame schema holds only these types
                raise ValueError(f"no Hugging Face Value for column {field.name!r}: {field.type}")
            out[field.name] = {"dtype": dtype, "_type": "Value"}
    return out


def with_features(schema: pa.Schema) -> pa.Schema:
    """``schema`` with its features recorded under the ``huggingface`` metadata key."""
    info = json.dumps({"info": {"features": features(schema)}}, separators=(",", ":"))
    return schema.with_metadata({**(schema.metadata or {}), HF_METADATA_KEY: info.encode()})


def size_category(n_rows: int) -> str:
    for bound, name in _SIZE_CATEGORIES:
        if n_rows < bound:
            return name
    return "n>100M"


def configs_yaml(data_dir: str, partition_key: str, rows: Mapping[str, int]) -> str:
    """The card's ``configs`` YAML: one ``default`` config mapping each non-empty split's
    directory to its Hugging Face name (``valid`` -> ``validation``)."""
    lines = ["- config_name: default", "  data_files:"]
    for split, name in HF_SPLITS.items():
        if rows.get(split):
            lines += [
                f"  - split: {name}",
                f'    path: "{data_dir}/{partition_key}={split}/*.parquet"',
            ]
    return "\n".join(lines)


def dataset_info_yaml(download_size: int) -> str:
    """The card's ``dataset_info``: the data files' bytes. ``datasets`` keys its cache on this
    block and the configs, not on the files: without it, a dataset rebuilt in place loaded as
    the old one from the cache."""
    return "\n".join(
        ["dataset_info:", "  config_name: default", f"  download_size: {download_size}"]
    )
