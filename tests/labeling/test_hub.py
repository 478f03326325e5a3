"""A built dataset is a Hugging Face dataset as it stands: ``datasets.load_dataset(DIR)`` gives
the manifest's splits and rows with typed features, and its README.md is a valid dataset card."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import datasets
import numpy as np
import pandas as pd
import pyarrow.parquet as pq
import pytest
from huggingface_hub import DatasetCard

from formats.hashing import sha256_file
from formats.jpeg import decode_gray
from labeling.build.config import BuildConfig, OutputConfig
from labeling.build.pipeline import build_dataset
from labeling.card import content_hash
from labeling.dataset_schema import DATA_CARD_FILE, MANIFEST_FILE, frame_schema
from labeling.hub import COLLISION_NAMES, HF_SPLITS
from labeling.reader import dataset_files
from tests.fixtures.mcap_factory import write_session


@pytest.fixture(scope="module")
def built(tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = tmp_path_factory.mktemp("hub")
    write_session(root / "sessions", 6, n_frames=30)
    config = BuildConfig(output=OutputConfig(pixels=True))
    build_dataset(root / "sessions", root / "ds", config, workers=1, show_progress=False)
    return root / "ds"


def _manifest(dataset: Path) -> dict[str, Any]:
    manifest: dict[str, Any] = json.loads((dataset / MANIFEST_FILE).read_text())
    return manifest


def test_load_dataset_gives_the_manifests_splits_and_rows(built: Path, tmp_path: Path) -> None:
    loaded = datasets.load_dataset(str(built), cache_dir=str(tmp_path / "cache"))
    assert isinstance(loaded, datasets.DatasetDict)
    assert set(loaded) == {"train", "validation", "test"}
    counts = _manifest(built)["counts"]
    for ours, theirs in HF_SPLITS.items():
        assert loaded[theirs].num_rows == counts[ours]["total"] > 0
        table = pd.concat([pd.read_parquet(p) for p in dataset_files(built, ours)])
        rows = loaded[theirs].select_columns(["frame_seq", "collision"]).to_pandas()
        assert rows["frame_seq"].tolist() == table["frame_seq"].tolist()  # same rows, in order
        assert rows["collision"].tolist() == table["collision"].tolist()
    features = loaded["train"].features
    assert isinstance(features["image"], datasets.Image)
    assert features["collision"] == datasets.ClassLabel(names=list(COLLISION_NAMES))
    schema = frame_schema(200)
    for field in schema:
        if field.name not in ("image", "collision"):
            feature = features[field.name]
            assert isinstance(feature, datasets.Value), field.name
            assert feature.pa_type == field.type, field.name
    assert list(features) == schema.names


def test_the_first_test_row_decodes_to_a_grayscale_frame(built: Path, tmp_path: Path) -> None:
    test = datasets.load_dataset(str(built), split="test", cache_dir=str(tmp_path / "cache"))
    assert isinstance(test, datasets.Dataset)
    row = test[0]
    image = row["image"]
    assert image.mode == "L" and image.size in ((324, 244), (200, 200))
    expected = pq.read_table(dataset_files(built, "test")[0]).slice(0, 1).to_pylist()[0]
    assert np.array_equal(np.asarray(image), decode_gray(expected["image"]["bytes"]))
    assert row["collision"] == expected["collision"] and row["frame_seq"] == expected["frame_seq"]


def test_each_parquet_file_carries_the_features(built: Path) -> None:
    for path in dataset_files(built):
        features = datasets.Features.from_arrow_schema(pq.read_schema(path))
        assert isinstance(features["image"], datasets.Image)
        assert isinstance(features["collision"], datasets.ClassLabel)
        assert features["pixels"] == datasets.Value("binary")


def test_the_card_is_a_valid_hub_dataset_card(built: Path) -> None:
    card = DatasetCard.load(built / DATA_CARD_FILE)
    data = card.data.to_dict()
    assert data["license"] == "cc-by-4.0"
    assert "image-classification" in data["task_categories"]
    assert data["size_categories"] == ["n<1K"]
    assert "pulp-dronet" in data["tags"]
    (config,) = data["configs"]
    assert {f["split"]: f["path"] for f in config["data_files"]} == {
        "train": "data/split=train/*.parquet",
        "validation": "data/split=valid/*.parquet",
        "test": "data/split=test/*.parquet",
    }
    assert "## Trivial baselines (test split)" in card.text  # the data card is the Hub card
    assert not (built / "data_card.md").exists()  # one card


def test_the_manifest_hashes_still_hold(built: Path) -> None:
    manifest = _manifest(built)
    on_disk = {rel: sha256_file(built / rel) for rel in manifest["files"]}
    assert on_disk == manifest["files"]
    assert content_hash(on_disk) == manifest["content_sha256"]
    data_files = {p.relative_to(built).as_posix() for p in (built / "data").rglob("*.parquet")}
    assert data_files <= set(manifest["files"])


def test_a_dataset_rebuilt_in_place_loads_as_the_new_one(tmp_path: Path) -> None:
    write_session(tmp_path / "sessions", 4, n_frames=30)
    out, cache = tmp_path / "ds", str(tmp_path / "cache")
    loaded = []
    for seed in (1, 2):  # other seeds: other balance draws, other rows
        config = BuildConfig(seed=seed)
        build_dataset(
            tmp_path / "sessions", out, config, workers=1, show_progress=False, overwrite=True
        )
        splits = datasets.load_dataset(str(out), cache_dir=cache)
        assert isinstance(splits, datasets.DatasetDict)
        counts = _manifest(out)["counts"]
        assert {HF_SPLITS[s]: c["total"] for s, c in counts.items()} == {
            name: split.num_rows for name, split in splits.items()
        }
        loaded.append(list(splits["train"]["frame_seq"]))
    assert loaded[0] != loaded[1]  # not vacuous: the second build differs
    size = sum(p.stat().st_size for p in (out / "data").rglob("*.parquet"))
    assert DatasetCard.load(out / DATA_CARD_FILE).data.to_dict()["dataset_info"] == {
        "config_name": "default",
        "download_size": size,
    }
