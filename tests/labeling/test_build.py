"""`dronet-collect build` on fixture recordings: rows, splits, augmentation, determinism,
readers, and bad inputs (exit 2, one line, nothing left behind)."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any, cast

import cv2
import duckdb
import numpy as np
import pandas as pd
import polars as pl
import pytest
from typer.testing import CliRunner

from dronet_collect.cli import app
from formats.jpeg import decode_gray
from labeling.build.config import BalanceConfig, BuildConfig, parse_config
from labeling.build.pipeline import build_dataset
from labeling.dataset_schema import FRAME_SCHEMA
from schemas import topics
from schemas.overrides import FrameEdit, Overrides, dump_overrides
from tests.fixtures.mcap_factory import truncate, write_acquisition, write_session

runner = CliRunner()
NO_BALANCE = BuildConfig(balance=BalanceConfig(remove_fraction=0.0))


def _sql(query: str) -> list[tuple[Any, ...]]:
    relation = duckdb.sql(query)
    assert relation is not None
    return relation.fetchall()


@pytest.fixture(scope="module")
def sessions(tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = tmp_path_factory.mktemp("sessions")
    write_session(root, 6, n_frames=30)
    return root


@pytest.fixture(scope="module")
def dataset(sessions: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("built") / "ds"
    build_dataset(sessions, out, BuildConfig(), workers=1, show_progress=False)
    return out


def _read(dataset: Path) -> pd.DataFrame:
    """The frames, ``image`` as the JPEG bytes (stored as Hugging Face's {bytes, path})."""
    table = pd.read_parquet(dataset / "data")
    table["image"] = [value["bytes"] for value in table["image"]]
    return table


def test_layout_and_schema(dataset: Path) -> None:
    assert sorted(p.name for p in dataset.iterdir()) == [
        "README.md",
        "data",
        "manifest.json",
        "states",
        "yaw_rate_histogram.png",
    ]
    assert sorted(p.name for p in (dataset / "data").iterdir()) == [
        "split=test",
        "split=train",
        "split=valid",
    ]
    table = _read(dataset)
    assert set(FRAME_SCHEMA.names) | {"split"} == set(table.columns)
    assert set(table["split"].astype(str)) == {"train", "valid", "test"}


def test_no_acquisition_in_two_splits(dataset: Path) -> None:
    table = _read(dataset)
    assert (table.groupby("acquisition_id", observed=True)["split"].nunique() == 1).all()


def test_augmented_rows_only_in_train_and_200x200(dataset: Path) -> None:
    table = _read(dataset)
    augmented = table[table["augmentation"].notna()]
    assert len(augmented) > 0
    assert set(augmented["split"].astype(str)) == {"train"}
    assert (augmented["width"] == 200).all() and (augmented["height"] == 200).all()
    for row in augmented.head(10).itertuples():
        assert decode_gray(cast(bytes, row.image)).shape == (200, 200)
    originals = table[table["augmentation"].isna()]
    assert originals["source_frame_seq"].isna().all()
    assert (originals["width"] == 324).all() and (originals["height"] == 244).all()


def test_augmented_rows_record_params_and_flip_negates_yaw(dataset: Path) -> None:
    table = _read(dataset)
    originals = table[table["augmentation"].isna()].set_index(["acquisition_id", "frame_seq"])
    augmented = table[table["augmentation"].notna()]
    for row in augmented.itertuples():
        params = json.loads(cast(str, row.augmentation))
        key = (cast(str, row.acquisition_id), cast(int, row.source_frame_seq))
        source = cast(pd.Series, originals.loc[key])
        expected = -source["yaw_rate"] if params["flip"] else source["yaw_rate"]
        assert row.yaw_rate == expected
        assert row.collision == source["collision"]


def test_originals_are_stored_as_received(dataset: Path, sessions: Path) -> None:
    from labeling.recordings.jpegs import JpegReader
    from labeling.recordings.load import load_acquisition

    table = _read(dataset)
    row = table[(table["acquisition_id"] == "acq03") & table["augmentation"].isna()].iloc[0]
    acq = load_acquisition(sessions / "acq03.mcap")
    with JpegReader(acq.path, acq.frames) as reader:
        assert reader.get(int(row["frame_seq"])) == row["image"]


def test_collision_labels_match_the_written_truth(tmp_path: Path) -> None:
    written = write_session(tmp_path / "s", 3, n_frames=40)
    build_dataset(tmp_path / "s", tmp_path / "ds", NO_BALANCE, workers=1, show_progress=False)
    table = _read(tmp_path / "ds")
    table = table[table["augmentation"].isna()]
    for acq in written:
        rows = table[table["acquisition_id"] == acq.acquisition_id].sort_values("frame_seq")
        truth = [int(f.range_status == 0 and f.range_mm < 2000) for f in acq.frames]
        assert rows["collision"].tolist() == [truth[s] for s in rows["frame_seq"]]
        assert len(rows) == len(acq.frames)


def test_three_readers_agree(dataset: Path) -> None:
    n = len(_read(dataset))
    by_split = _read(dataset).groupby("split", observed=True).size().to_dict()
    frame = pl.scan_parquet(dataset / "data" / "**" / "*.parquet", hive_partitioning=True)
    polars_counts = frame.group_by("split").len().collect()
    assert dict(zip(polars_counts["split"], polars_counts["len"], strict=True)) == by_split
    glob = str(dataset / "data" / "*" / "*.parquet")
    ((count,),) = _sql(f"select count(*) from read_parquet('{glob}', hive_partitioning = true)")
    assert count == n
    splits = _sql(
        f"select split, count(*) from read_parquet('{glob}', hive_partitioning = true) "
        "group by split"
    )
    assert dict(splits) == by_split


def test_manifest_records_inputs_config_and_counts(dataset: Path, sessions: Path) -> None:
    manifest = json.loads((dataset / "manifest.json").read_text())
    assert manifest["seed"] == 0
    assert manifest["config"]["collision"]["threshold_mm"] == 2000
    assert [i["acquisition_id"] for i in manifest["inputs"]] == [f"acq{i:02d}" for i in range(6)]
    assert all(len(i["sha256"]) == 64 for i in manifest["inputs"])
    total = sum(manifest["counts"][s]["total"] for s in ("train", "valid", "test"))
    assert total == len(_read(dataset))


def test_data_card_is_filled(dataset: Path) -> None:
    card = (dataset / "README.md").read_text()
    assert "${" not in card and "<!--" not in card
    assert "| always yaw-rate 0 (go straight) | RMSE |" in card
    assert (dataset / "yaw_rate_histogram.png").read_bytes()[:4] == b"\x89PNG"


@pytest.mark.slow
def test_same_inputs_and_seed_same_content_hash(sessions: Path, tmp_path: Path) -> None:
    hashes = {}
    for name, seed, workers in (("a", 5, 1), ("b", 5, 2), ("c", 6, 1)):
        config = BuildConfig(seed=seed)
        build_dataset(sessions, tmp_path / name, config, workers=workers, show_progress=False)
        hashes[name] = json.loads((tmp_path / name / "manifest.json").read_text())["content_sha256"]
    assert hashes["a"] == hashes["b"], "the worker count must not change the dataset"
    assert hashes["a"] != hashes["c"], "the seed must change it"


def test_overrides_are_applied(tmp_path: Path) -> None:
    write_acquisition(tmp_path / "s", "acq0", n_frames=20, seed=1)
    edits = Overrides("acq0", {3: FrameEdit(deleted=True), 4: FrameEdit(collision=1)})
    (tmp_path / "s" / "acq0.overrides.json").write_text(dump_overrides(edits))
    build_dataset(tmp_path / "s", tmp_path / "ds", NO_BALANCE, workers=1, show_progress=False)
    table = _read(tmp_path / "ds")
    originals = table[table["augmentation"].isna()].set_index("frame_seq")
    assert 3 not in originals.index
    assert originals.loc[4, "collision"] == 1 and bool(originals.loc[4, "collision_overridden"])


# ------------------------------------------------------------------------ bad inputs, CLI


def _bad(args: list[str], out: Path) -> str:
    result = runner.invoke(app, args)
    assert result.exit_code == 2, result.output
    lines = result.output.strip().splitlines()
    assert len(lines) == 1, result.output
    assert not out.exists(), "nothing partial at --out"
    assert not [p for p in out.parent.iterdir() if p.name.startswith(f".{out.name}.")]
    return lines[0]


def test_cli_builds_and_prints_a_summary(sessions: Path, tmp_path: Path) -> None:
    result = runner.invoke(
        app, ["build", str(sessions), "--out", str(tmp_path / "ds"), "--workers", "1"]
    )
    assert result.exit_code == 0, result.output
    assert "train" in result.output and (tmp_path / "ds" / "manifest.json").exists()


def test_not_an_mcap(tmp_path: Path) -> None:
    (tmp_path / "s").mkdir()
    (tmp_path / "s" / "a.mcap").write_bytes(b"\x89PNG\r\n" + bytes(200))
    out = tmp_path / "ds"
    assert "not an MCAP file" in _bad(["build", str(tmp_path / "s"), "--out", str(out)], out)


def test_truncated_mcap(tmp_path: Path) -> None:
    truncate(write_acquisition(tmp_path / "s", n_frames=20).path, 0.5)
    out = tmp_path / "ds"
    assert "recover" in _bad(["build", str(tmp_path / "s"), "--out", str(out)], out)


def test_mcap_without_our_channels(tmp_path: Path) -> None:
    write_acquisition(tmp_path / "s", n_frames=5, omit_topics=[topics.CAMERA_IMAGE])
    out = tmp_path / "ds"
    assert "not a dronet-collect recording" in _bad(
        ["build", str(tmp_path / "s"), "--out", str(out)], out
    )


def test_mcap_without_sync(tmp_path: Path) -> None:
    write_acquisition(tmp_path / "s", n_frames=5, omit_topics=[topics.SYNC_MATCH])
    out = tmp_path / "ds"
    assert "dronet-collect resync" in _bad(["build", str(tmp_path / "s"), "--out", str(out)], out)


def test_empty_directory(tmp_path: Path) -> None:
    (tmp_path / "s").mkdir()
    out = tmp_path / "ds"
    assert "no recordings" in _bad(["build", str(tmp_path / "s"), "--out", str(out)], out)


def test_unknown_config_key(sessions: Path, tmp_path: Path) -> None:
    config = tmp_path / "c.toml"
    config.write_text("[split]\nmethd = 'temporal'\n")
    out = tmp_path / "ds"
    line = _bad(["build", str(sessions), "--out", str(out), "--config", str(config)], out)
    assert "unknown config key split.methd" in line


def test_unwritable_output(sessions: Path, tmp_path: Path) -> None:
    blocker = tmp_path / "file"
    blocker.write_text("a file where a directory should be")
    out = blocker / "ds"
    result = runner.invoke(app, ["build", str(sessions), "--out", str(out)])
    assert result.exit_code == 2
    assert len(result.output.strip().splitlines()) == 1
    assert "cannot write the output" in result.output
    assert blocker.read_text().startswith("a file")


def test_existing_output_is_kept_without_overwrite(sessions: Path, tmp_path: Path) -> None:
    out = tmp_path / "ds"
    out.mkdir()
    (out / "keep.txt").write_text("mine")
    result = runner.invoke(app, ["build", str(sessions), "--out", str(out)])
    assert result.exit_code == 2 and "is not a dataset made by" in result.output
    again = runner.invoke(app, ["build", str(sessions), "--out", str(out), "--overwrite"])
    assert again.exit_code == 2 and "nothing was replaced" in again.output  # not ours
    assert (out / "keep.txt").read_text() == "mine"


def test_failure_midway_leaves_nothing(sessions: Path, tmp_path: Path) -> None:
    """A bad file sorted last fails after the good ones were labelled: no partial dataset."""
    source = tmp_path / "s"
    source.mkdir()
    for p in sorted(sessions.glob("*.mcap"))[:2]:
        (source / p.name).write_bytes(p.read_bytes())
    (source / "zz.mcap").write_bytes(b"junk" * 100)
    out = tmp_path / "ds"
    assert "zz.mcap" in _bad(["build", str(source), "--out", str(out)], out)


def test_temporal_split_puts_every_flight_in_all_three_splits(
    sessions: Path, tmp_path: Path
) -> None:
    config = parse_config("[split]\nmethod = 'temporal'\n[augment]\nenabled = false\n")
    build_dataset(sessions, tmp_path / "ds", config, workers=1, show_progress=False)
    table = _read(tmp_path / "ds")
    assert (table.groupby("acquisition_id", observed=True)["split"].nunique() == 3).all()
    manifest = json.loads((tmp_path / "ds" / "manifest.json").read_text())
    assert manifest["split"]["method"] == "temporal"
    shares = manifest["split"]["fractions_achieved"]
    # per-bin blocks of a few frames each round towards valid (n=5: 3 train, 1 valid, 1 test)
    assert abs(shares["train"] - 0.7) < 0.12 and abs(shares["test"] - 0.2) < 0.12


def test_yaw_zero_share_after_balancing_is_the_target(sessions: Path, tmp_path: Path) -> None:
    config = BuildConfig(balance=BalanceConfig(target_zero_share=0.2))
    build_dataset(sessions, tmp_path / "ds", config, workers=1, show_progress=False)
    originals = _read(tmp_path / "ds").query("augmentation.isnull()", engine="python")
    share = float(np.mean(originals["yaw_rate"] == 0.0))
    assert abs(share - 0.2) <= 0.02


def test_manifest_hashes_are_the_files_on_disk(dataset: Path) -> None:
    # the workers hash what they write; the manifest must list exactly the files there are
    from labeling.card import content_files

    manifest = json.loads((dataset / "manifest.json").read_text())
    assert manifest["files"] == content_files(dataset)
    assert any(rel.startswith("states/") for rel in manifest["files"])
    assert any(rel.startswith("data/split=train/") for rel in manifest["files"])


def test_histogram_is_a_png_of_the_plot_size(dataset: Path) -> None:
    png = np.frombuffer((dataset / "yaw_rate_histogram.png").read_bytes(), dtype=np.uint8)
    image = cv2.imdecode(png, cv2.IMREAD_COLOR)
    assert image is not None and image.shape == (360, 640, 3)
    assert len(np.unique(image.reshape(-1, 3), axis=0)) > 3  # axes, text and three splits


@pytest.mark.slow
def test_workers_started_with_other_threads_running_build_the_same(
    sessions: Path, tmp_path: Path
) -> None:
    # another thread alive at the start: a forkserver instead of a fork (a fork would copy the
    # locks that thread may hold); the dataset must not depend on it
    import threading

    release = threading.Event()
    other = threading.Thread(target=release.wait, daemon=True)
    other.start()
    try:
        build_dataset(sessions, tmp_path / "threads", BuildConfig(), workers=2, show_progress=False)
    finally:
        release.set()
        other.join()
    build_dataset(sessions, tmp_path / "alone", BuildConfig(), workers=2, show_progress=False)
    hashes = [
        json.loads((tmp_path / name / "manifest.json").read_text())["content_sha256"]
        for name in ("threads", "alone")
    ]
    assert hashes[0] == hashes[1]
