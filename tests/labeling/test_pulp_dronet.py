"""`dronet-collect export --format pulp-dronet`: the layout PULP-Dronet v3's training code loads.

The contract, read from pulp-platform/pulp-dronet @98f15cf ``tiny-pulp-dronet-v3/classes.py``
(Dataset, Acquisition) and ``utility.py`` (DronetDatasetV3.read_csv_label): acquisition folders
are found by "acquisition" in their basename; ``labeled_images.csv`` must exist (else it
re-matches states); ``labels_partitioned.csv`` has filename, partition, label_yaw_rate (float,
divided by 90 by the loader), label_collision (int); images are ``<folder>/images/<filename>``;
``characteristics.json`` is ``[{...}]`` with the fields of ``Acquisition.CHARACTERISTICS_FIELDS``.
``_their_loader_logic`` below re-states what those functions compute (no torch), not their code.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from typer.testing import CliRunner

from dronet_collect.cli import app
from formats.jpeg import decode_gray
from labeling.build.config import BuildConfig
from labeling.build.pipeline import build_dataset
from tests.fixtures.mcap_factory import write_session

runner = CliRunner()
CHARACTERISTICS_FIELDS = {
    "scenario": {"indoor", "outdoor"},
    "path": {"straight", "turns", "mixed"},
    "obstacles": {"none", "pedestrians", "objects"},
    "behaviour": {"overpassing", "stand_still", "n/a"},
    "light": {"dark", "bright", "normal", "mixed"},
}


@pytest.fixture(scope="module")
def built(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    root = tmp_path_factory.mktemp("pulp")
    write_session(root / "sessions", 4, n_frames=30)
    build_dataset(root / "sessions", root / "ds", BuildConfig(), workers=1, show_progress=False)
    result = runner.invoke(
        app, ["export", str(root / "ds"), "--format", "pulp-dronet", "--out", str(root / "pulp")]
    )
    assert result.exit_code == 0, result.output
    return root / "ds", root / "pulp"


def _their_loader_logic(root: Path, partition: str) -> tuple[list[str], list[float], list[int]]:
    names: list[str] = []
    yaw: list[float] = []
    collision: list[int] = []
    for sub_root, _, _ in os.walk(root):
        if "acquisition" not in os.path.basename(sub_root):  # noqa: PTH119 - their check
            continue
        assert (Path(sub_root) / "labeled_images.csv").exists()
        df = pd.read_csv(Path(sub_root) / "labels_partitioned.csv")
        images_dir = os.path.join(sub_root, "images")  # noqa: PTH118 - their path
        filenames = (images_dir + os.sep + df["filename"]).to_numpy(dtype=str)
        parts = df["partition"].to_numpy(dtype=str)
        keep = parts == partition
        names += filenames[keep].tolist()
        yaw += (df["label_yaw_rate"].to_numpy(dtype=float)[keep] / 90).tolist()
        collision += df["label_collision"].to_numpy(dtype=int)[keep].tolist()
    return names, yaw, collision


def test_folders_and_files(built: tuple[Path, Path]) -> None:
    _, pulp = built
    folders = sorted(p.name for p in pulp.iterdir() if p.is_dir())
    assert folders == ["acquisition1", "acquisition2", "acquisition3", "acquisition4"]
    for folder in folders:
        names = {p.name for p in (pulp / folder).iterdir()}
        assert names == {
            "images",
            "labeled_images.csv",
            "labels_partitioned.csv",
            "characteristics.json",
            "state_labels_DroneState.csv",
        }
        labels = pd.read_csv(pulp / folder / "labels_partitioned.csv")
        assert list(labels.columns) == [
            "filename",
            "label_yaw_rate",
            "label_collision",
            "partition",
        ]
        plain = pd.read_csv(pulp / folder / "labeled_images.csv")
        assert list(plain.columns) == ["filename", "label_yaw_rate", "label_collision"]
        assert set(labels["partition"]) <= {"train", "valid", "test"}
        assert all(int(name.split(".")[0]) >= 0 for name in labels["filename"])
        states = pd.read_csv(pulp / folder / "state_labels_DroneState.csv")
        assert states.columns[0] == "timeTicks"
        assert {"range.front", "mRange.rangeStatusFront", "ctrltarget.yaw"} <= set(states.columns)


def test_characteristics_use_their_vocabulary(built: tuple[Path, Path]) -> None:
    _, pulp = built
    for path in pulp.glob("acquisition*/characteristics.json"):
        (chars,) = json.loads(path.read_text())
        assert set(chars) == {*CHARACTERISTICS_FIELDS, "height", "place_ident", "date"}
        for key, allowed in CHARACTERISTICS_FIELDS.items():
            assert chars[key] in allowed
        assert isinstance(chars["height"], float)


def test_their_loader_sees_our_labels_and_images(built: tuple[Path, Path]) -> None:
    dataset, pulp = built
    table = pd.read_parquet(dataset / "data")
    for partition in ("train", "valid", "test"):
        names, yaw, collision = _their_loader_logic(pulp, partition)
        ours = table[table["split"] == partition]
        assert len(names) == len(ours)
        assert sorted(np.round(yaw, 12)) == sorted(np.round(ours["yaw_rate"].to_numpy(), 12))
        assert sorted(collision) == sorted(ours["collision"].tolist())
        for name in names[:20]:
            image = decode_gray(Path(name).read_bytes())
            assert image.shape in {(244, 324), (200, 200)}
            assert image.shape == (200, 200) or partition != "train" or ".a" not in name


def test_out_name_with_acquisition_is_refused(built: tuple[Path, Path], tmp_path: Path) -> None:
    dataset, _ = built
    out = tmp_path / "my_acquisitions"
    result = runner.invoke(app, ["export", str(dataset), "--out", str(out)])
    assert result.exit_code == 2
    assert "contains 'acquisition'" in result.output
    assert not out.exists()


def test_not_a_dataset(tmp_path: Path) -> None:
    (tmp_path / "folder").mkdir()
    result = runner.invoke(app, ["export", str(tmp_path / "folder"), "--out", str(tmp_path / "o")])
    assert result.exit_code == 2
    assert "not a dataset made by `dronet-collect build`" in result.output
    assert len(result.output.strip().splitlines()) == 1
