"""The trainer's reader: network inputs and labels from a built dataset, JPEG or pixels column."""

from __future__ import annotations

from pathlib import Path

import duckdb
import numpy as np
import pandas as pd
import pytest
from typer.testing import CliRunner

from dronet_collect.cli import app
from formats.jpeg import decode_gray
from labeling.build.augment import centre_crop
from labeling.build.config import BuildConfig, OutputConfig, parse_config
from labeling.build.pipeline import build_dataset
from labeling.dataset_schema import PIXELS_COLUMN
from labeling.errors import DatasetError
from labeling.reader import TrainingBatch, dataset_files, iter_training_batches
from tests.fixtures.mcap_factory import write_session

runner = CliRunner()


@pytest.fixture(scope="module")
def sessions(tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = tmp_path_factory.mktemp("sessions")
    write_session(root, 4, n_frames=30)
    return root


@pytest.fixture(scope="module")
def jpeg_dataset(sessions: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("jpeg") / "ds"
    build_dataset(sessions, out, BuildConfig(), workers=1, show_progress=False)
    return out


@pytest.fixture(scope="module")
def pixels_dataset(sessions: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("pixels") / "ds"
    result = runner.invoke(
        app, ["build", str(sessions), "--out", str(out), "--workers", "1", "--pixels"]
    )
    assert result.exit_code == 0, result.output
    return out


def _rows_in_file_order(dataset: Path) -> pd.DataFrame:
    table = pd.concat([pd.read_parquet(p) for p in dataset_files(dataset)], ignore_index=True)
    table["image"] = [value["bytes"] for value in table["image"]]  # Hugging Face's {bytes, path}
    return table


def _all(batches: list[TrainingBatch]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    return (
        np.concatenate([b.images for b in batches]),
        np.concatenate([b.yaw_rate for b in batches]),
        np.concatenate([b.collision for b in batches]),
    )


def test_jpeg_dataset_reads_as_centre_crops_with_labels(jpeg_dataset: Path) -> None:
    table = _rows_in_file_order(jpeg_dataset)
    images, yaw, collision = _all(list(iter_training_batches(jpeg_dataset, batch_rows=16)))
    assert images.shape == (len(table), 200, 200) and images.dtype == np.uint8
    assert yaw.tolist() == table["yaw_rate"].tolist()
    assert collision.tolist() == table["collision"].tolist()
    for i in (0, len(table) // 2, len(table) - 1):
        assert np.array_equal(images[i], centre_crop(decode_gray(table["image"].iloc[i])))
    threaded, _, _ = _all(list(iter_training_batches(jpeg_dataset, threads=2, batch_rows=16)))
    assert np.array_equal(threaded, images)


def test_pixels_column_holds_the_network_input(pixels_dataset: Path) -> None:
    table = _rows_in_file_order(pixels_dataset)
    assert PIXELS_COLUMN in table.columns
    copies = table["augmentation"].notna()
    assert copies.any() and (~copies).any()
    originals = table[~copies].head(20)
    for jpeg, pixels in zip(originals["image"], originals["pixels"], strict=True):
        assert pixels == centre_crop(decode_gray(jpeg)).tobytes()  # exactly the decoded crop
    augmented = table[copies].head(20)
    for jpeg, pixels in zip(augmented["image"], augmented["pixels"], strict=True):
        before = np.frombuffer(pixels, np.uint8).reshape(200, 200).astype(np.int16)
        after = decode_gray(jpeg).astype(np.int16)  # the copy's JPEG: lossy, quality 90
        assert np.abs(before - after).mean() < 3.0


def test_pixels_and_jpeg_reads_agree(pixels_dataset: Path) -> None:
    from_pixels = _all(list(iter_training_batches(pixels_dataset, batch_rows=10)))
    from_jpeg = _all(list(iter_training_batches(pixels_dataset, batch_rows=10, use_pixels=False)))
    assert from_pixels[0].shape == from_jpeg[0].shape
    assert np.array_equal(from_pixels[1], from_jpeg[1])
    assert np.array_equal(from_pixels[2], from_jpeg[2])
    table = _rows_in_file_order(pixels_dataset)
    originals = table["augmentation"].isna().to_numpy()
    assert np.array_equal(from_pixels[0][originals], from_jpeg[0][originals])


def test_split_selection_and_other_readers(pixels_dataset: Path) -> None:
    n_train = sum(len(b.yaw_rate) for b in iter_training_batches(pixels_dataset, split="train"))
    glob = str(pixels_dataset / "data" / "*" / "*.parquet")
    relation = duckdb.sql(
        f"select count(*) from read_parquet('{glob}', hive_partitioning = true) "
        "where split = 'train'"
    )
    assert relation is not None
    ((count,),) = relation.fetchall()
    assert n_train == count > 0


def test_config_key_and_bad_inputs(tmp_path: Path, jpeg_dataset: Path) -> None:
    assert parse_config("[output]\npixels = true\n").output == OutputConfig(pixels=True)
    with pytest.raises(DatasetError, match="no split"):
        list(iter_training_batches(jpeg_dataset, split="training"))
    with pytest.raises(DatasetError, match="dronet-collect build"):
        list(iter_training_batches(tmp_path))
