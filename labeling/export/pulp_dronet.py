"""Adapter. ``export --format pulp-dronet``: the PULP-Dronet v3 folder layout its training code
loads unchanged (``acquisitionN/images``, ``labels_partitioned.csv`` in deg/s, ...)."""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pandas as pd
import pyarrow.parquet as pq

from formats.atomic import atomic_directory
from formats.outputs import check_output
from labeling.build.split import SPLITS
from labeling.dataset_schema import (
    CHARACTERISTIC_COLUMNS,
    DATA_DIR,
    PARTITION_KEY,
    STATES_DIR,
    STATES_SUFFIX,
    jpeg_column,
)
from labeling.errors import DatasetError
from labeling.manifest import check_files, read_manifest

PULP_YAW_NORMALISATION_DPS = 90.0  # utility.py: normalize_yaw_rate(yaw_rate, 90)
LABELS_FILE = "labeled_images.csv"
PARTITIONED_FILE = "labels_partitioned.csv"
CHARACTERISTICS_FILE = "characteristics.json"
STATES_FILE = "state_labels_DroneState.csv"
INDEX_FILE = "acquisitions.csv"
LABEL_COLUMNS = ("filename", "label_yaw_rate", "label_collision")
PARTITIONED_COLUMNS = (*LABEL_COLUMNS, "partition")
_COLUMNS = ["frame_seq", "copy_index", "tick", "image", "yaw_rate", "collision"]


@dataclass(frozen=True, slots=True)
class ExportResult:
    n_acquisitions: int
    n_images: int
    replaced: str | None = None  # "replaced 'out' (...)" when an earlier export was replaced


def image_name(tick: int, copy_index: int, frame_seq: int, duplicate_tick: bool) -> str:
    """``<tick>.jpeg``; ``<tick>.s<seq>.jpeg`` when two frames share a tick; ``.a<k>`` copies."""
    stem = f"{tick}.s{frame_seq}" if duplicate_tick else f"{tick}"
    return f"{stem}.jpeg" if copy_index == 0 else f"{stem}.a{copy_index}.jpeg"


def _characteristics(row: dict[str, Any]) -> list[dict[str, Any]]:
    return [
        {
            "scenario": row["scenario"],
            "path": row["path"],
            "obstacles": row["obstacles"],
            "height": float(row["height_m"]),
            "behaviour": row["behaviour"],
            "light": row["light"],
            "place_ident": row["place_id"],
            "date": row["date"],
        }
    ]


def _export_acquisition(dataset: Path, acquisition_id: str, folder: Path) -> int:
    """Write one acquisition folder, streaming images batch by batch; returns the image count."""
    images = folder / "images"
    images.mkdir(parents=True)
    labels: list[tuple[str, float, int, str]] = []
    characteristics: dict[str, Any] | None = None
    files = [
        (split, dataset / DATA_DIR / f"{PARTITION_KEY}={split}" / f"{acquisition_id}.parquet")
        for split in SPLITS
    ]
    ticks: list[int] = []
    for _, path in files:
        if path.is_file():
            ticks += (
                pq.read_table(path, columns=["tick", "copy_index"])
                .to_pandas()
                .query("copy_index == 0")["tick"]
                .tolist()
            )
    duplicated = {t for t in ticks if ticks.count(t) > 1} if len(set(ticks)) < len(ticks) else set()
    for split, path in files:
        if not path.is_file():
            continue
        parquet = pq.ParquetFile(path)
        if characteristics is None:
            first = (
                parquet.read_row_group(0, columns=list(CHARACTERISTIC_COLUMNS))
                .slice(0, 1)
                .to_pylist()[0]
            )
            characteristics = first
        for batch in parquet.iter_batches(batch_size=128, columns=_COLUMNS):
            jpegs = jpeg_column(batch.column("image")).to_pylist()
            for row, jpeg in zip(batch.drop_columns(["image"]).to_pylist(), jpegs, strict=True):
                name = image_name(
                    row["tick"], row["copy_index"], row["frame_seq"], row["tick"] in duplicated
                )
                (images / name).write_bytes(jpeg)
                yaw_dps = float(row["yaw_rate"]) * PULP_YAW_NORMALISATION_DPS
                labels.append((name, yaw_dps, int(row["collision"]), split))
    table = pd.DataFrame(labels, columns=list(PARTITIONED_COLUMNS))
    table[list(PARTITIONED_COLUMNS)].to_csv(folder / PARTITIONED_FILE, index=False)
    table[list(LABEL_COLUMNS)].to_csv(folder / LABELS_FILE, index=False)
    if characteristics is not None:
        text = json.dumps(_characteristics(characteristics))
        (folder / CHARACTERISTICS_FILE).write_text(text)
    states_path = dataset / STATES_DIR / f"{acquisition_id}{STATES_SUFFIX}"
    if states_path.is_file():
        states = pd.read_feather(states_path)
        states = states.rename(columns={"tick": "timeTicks"})
        states = states.drop(columns=[c for c in ("epoch", "host_receive_ns") if c in states])
        states.to_csv(folder / STATES_FILE, index=False)
    return len(labels)


def is_export(path: Path) -> bool:
    """Is ``path`` a folder this export wrote (its ``acquisitions.csv`` index)?"""
    try:
        with (path / INDEX_FILE).open("rb") as stream:
            return stream.readline().strip() == b"folder,acquisition_id"
    except OSError:
        return False


def export_pulp_dronet(dataset: Path, out: Path, *, overwrite: bool = False) -> ExportResult:
    """Write the PULP-Dronet v3 layout of a built dataset to ``out`` (atomically); ``out`` may
    not overlap ``dataset``, and ``overwrite`` replaces only an earlier export."""
    target = check_output(
        out,
        [dataset],
        option="--out",
        overwrite=overwrite,
        kind="a folder written by `dronet-collect export`",
        ours=is_export,
    )
    manifest = read_manifest(dataset)
    check_files(dataset, manifest)
    if "acquisition" in out.resolve().name:
        raise DatasetError(
            f"output name {out.name!r} contains 'acquisition': PULP-Dronet's loader would take the "
            "root itself for an acquisition; choose another --out"
        )
    ids = [entry["acquisition_id"] for entry in manifest["inputs"] if entry.get("splits")]
    n_images = 0
    with atomic_directory(out, overwrite=target.replaces is not None) as tmp:
        index = []
        for i, acquisition_id in enumerate(ids, start=1):
            folder = f"acquisition{i}"
            try:
                n_images += _export_acquisition(dataset, acquisition_id, tmp / folder)
            except OSError as err:
                raise DatasetError(
                    f"cannot export {acquisition_id!r} to {str(out)!r}: {err}"
                ) from err
            index.append((folder, acquisition_id))
        pd.DataFrame(index, columns=["folder", "acquisition_id"]).to_csv(
            tmp / INDEX_FILE, index=False
        )
    return ExportResult(len(ids), n_images, target.replaced_line())
