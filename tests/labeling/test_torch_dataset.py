"""The torch Dataset over a built dataset's Parquet gives, frame by frame, what PULP-Dronet's
loader gives on the exported layout, and the same under DataLoader workers.

The oracle is PULP-Dronet's ``DronetDatasetV3`` with ``CenterCrop(200)`` + ``ToTensor()`` (their
``training.py``), re-stated here from its code (pulp-platform/pulp-dronet @98f15cf
``tiny-pulp-dronet-v3/utility.py``; none of it copied): per acquisition folder,
``labels_partitioned.csv`` filtered on ``partition``, ``label_yaw_rate / 90``, the image opened
with PIL, centre-cropped (``round((h - 200) / 2)``, ``round((w - 200) / 2)``) and divided by 255
as 1×H×W float32; target ``torch.tensor([yaw_rate, collision], dtype=float32)``.
With ``PULP_DRONET_DIR`` set to a pulp-dronet checkout, their own ``classes.Dataset`` and
``utility.DronetDatasetV3`` run as well (not shipped here: the test skips without it).
"""

from __future__ import annotations

import os
import sys
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import pytest
from PIL import Image

torch = pytest.importorskip("torch", reason="the torch extra is not installed")

from torch.utils.data import DataLoader  # noqa: E402

from labeling.build.config import BuildConfig, OutputConfig  # noqa: E402
from labeling.build.pipeline import build_dataset  # noqa: E402
from labeling.build.split import SPLITS  # noqa: E402
from labeling.export.pulp_dronet import INDEX_FILE, PARTITIONED_FILE, export_pulp_dronet  # noqa: E402
from labeling.torch_dataset import DronetParquetDataset  # noqa: E402
from tests.fixtures.mcap_factory import write_session  # noqa: E402

CROP = 200
Key = tuple[str, int, int]  # acquisition_id, frame_seq, copy_index


@pytest.fixture(scope="module")
def built(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path, Path]:
    """(JPEG-only dataset, the same with pixels, its PULP-Dronet export)."""
    root = tmp_path_factory.mktemp("torch")
    write_session(root / "sessions", 6, n_frames=30)
    build_dataset(root / "sessions", root / "ds", BuildConfig(), workers=1, show_progress=False)
    pixels = BuildConfig(output=OutputConfig(pixels=True))
    build_dataset(root / "sessions", root / "dsp", pixels, workers=1, show_progress=False)
    export_pulp_dronet(root / "ds", root / "pulp")
    return root / "ds", root / "dsp", root / "pulp"


def _centre_crop_to_tensor(image: Image.Image) -> Any:
    """torchvision's ``CenterCrop(200)`` then ``ToTensor()`` on a PIL grayscale image."""
    width, height = image.size
    top, left = round((height - CROP) / 2.0), round((width - CROP) / 2.0)
    array = np.array(image.crop((left, top, left + CROP, top + CROP)), dtype=np.uint8, copy=True)
    return torch.from_numpy(array).view(CROP, CROP, 1).permute(2, 0, 1).contiguous().float() / 255


def _folder_keys(export: Path, dataset: Path) -> dict[tuple[str, str], Key]:
    """(acquisition folder, image file name) -> our row key, from the export's own tables."""
    index = pd.read_csv(export / INDEX_FILE)
    keys: dict[tuple[str, str], Key] = {}
    ours = {split: DronetParquetDataset(dataset, split) for split in SPLITS}
    by_acquisition: dict[str, list[Key]] = {}
    for split in SPLITS:  # the export writes each acquisition's rows split by split, in order
        for key in ours[split].keys:
            by_acquisition.setdefault(key[0], []).append(key)
    for folder, acquisition_id in index.itertuples(index=False):
        names = pd.read_csv(export / folder / PARTITIONED_FILE)["filename"].tolist()
        rows = by_acquisition[acquisition_id]
        assert len(names) == len(rows)
        for name, key in zip(names, rows, strict=True):
            assert (".a" in name) == (key[2] > 0)  # a copy's name says so
            keys[(folder, name)] = key
    return keys


def _pulp_oracle(export: Path, partition: str) -> Iterator[tuple[str, str, Any, Any]]:
    """(folder, file name, image, target) as DronetDatasetV3 + CenterCrop + ToTensor give."""
    for folder in sorted(p.name for p in export.iterdir() if "acquisition" in p.name):
        if not (export / folder).is_dir():
            continue
        table = pd.read_csv(export / folder / PARTITIONED_FILE)
        table = table[table["partition"].to_numpy(dtype=str) == partition]
        yaw = table["label_yaw_rate"].to_numpy(dtype=float) / 90
        collision = table["label_collision"].to_numpy(dtype=int)
        for name, y, c in zip(table["filename"], yaw, collision, strict=True):
            with (export / folder / "images" / name).open("rb") as f:
                image = Image.open(f)
                image.load()
            yield (
                folder,
                name,
                _centre_crop_to_tensor(image),
                torch.tensor([y, c], dtype=torch.float32),
            )


def _ours_by_key(dataset: DronetParquetDataset) -> dict[Key, tuple[Any, Any]]:
    return {dataset.key(i): dataset[i] for i in range(len(dataset))}


@pytest.mark.parametrize("split", SPLITS)
def test_every_frame_equals_pulp_dronets_loader(built: tuple[Path, Path, Path], split: str) -> None:
    dataset, with_pixels, export = built
    keys = _folder_keys(export, dataset)
    ours = _ours_by_key(DronetParquetDataset(dataset, split))
    pixels = _ours_by_key(DronetParquetDataset(with_pixels, split))
    seen = set()
    for folder, name, image, target in _pulp_oracle(export, split):
        key = keys[(folder, name)]
        seen.add(key)
        mine, my_target = ours[key]
        assert mine.dtype == torch.float32 and tuple(mine.shape) == (1, CROP, CROP)
        assert torch.equal(mine, image), (key, float((mine - image).abs().max()))
        assert torch.equal(my_target, target), (key, my_target, target)
        from_pixels, pixel_target = pixels[key]
        assert torch.equal(pixel_target, target)
        if key[2] == 0:  # originals: pixels are the centre crop of the same JPEG
            assert torch.equal(from_pixels, image), key
        else:  # copies: pixels are the augmentation before its JPEG encoding
            assert float((from_pixels - image).abs().mean()) < 0.05, key
    assert seen == set(ours) and len(seen) > 0


def test_dataloader_workers_give_the_same_batches(built: tuple[Path, Path, Path]) -> None:
    dataset, with_pixels, _ = built
    for root in (dataset, with_pixels):
        data = DronetParquetDataset(root, "train")
        data[0]  # the parent's column cache must not leak into the workers
        serial = list(DataLoader(data, batch_size=16, num_workers=0))
        parallel = list(DataLoader(data, batch_size=16, num_workers=2))
        assert len(serial) == len(parallel) > 1
        for (a, ta), (b, tb) in zip(serial, parallel, strict=True):
            assert torch.equal(a, b) and torch.equal(ta, tb)
        assert sum(len(t) for _, t in serial) == len(data)


def test_transform_and_labels(built: tuple[Path, Path, Path]) -> None:
    dataset, _, _ = built
    flipped = DronetParquetDataset(dataset, "test", transform=lambda x: x.flip(-1))
    plain = DronetParquetDataset(dataset, "test")
    assert torch.equal(flipped[0][0], plain[0][0].flip(-1))
    table = pd.concat([pd.read_parquet(p) for p in plain.files], ignore_index=True)
    expected = np.stack([table["yaw_rate"], table["collision"]], axis=1).astype(np.float32)
    assert np.array_equal(plain.targets.numpy(), expected)
    assert plain.key(-1) == plain.key(len(plain) - 1)
    with pytest.raises(IndexError):
        plain[len(plain)]


@pytest.mark.skipif(
    not os.environ.get("PULP_DRONET_DIR"),
    reason="PULP_DRONET_DIR (a pulp-dronet checkout) is not set; its own loader is not shipped",
)
def test_pulp_dronets_own_loader_agrees(built: tuple[Path, Path, Path]) -> None:
    checkout = Path(os.environ["PULP_DRONET_DIR"])
    code = (
        checkout / "tiny-pulp-dronet-v3"
        if (checkout / "tiny-pulp-dronet-v3").is_dir()
        else checkout
    )
    sys.path.insert(0, str(code))
    try:
        import classes  # type: ignore[import-not-found]
        import utility  # type: ignore[import-not-found]
    finally:
        sys.path.remove(str(code))
    dataset, _, export = built
    keys = _folder_keys(export, dataset)
    pulp = classes.Dataset(str(export))
    pulp.initialize_from_filesystem()
    for split in SPLITS:
        ours = _ours_by_key(DronetParquetDataset(dataset, split))
        theirs = utility.DronetDatasetV3(
            transform=_centre_crop_to_tensor, dataset=pulp, selected_partition=split
        )
        assert len(theirs) == len(ours)
        for i in range(len(theirs)):
            image, target, filename = theirs[i]
            key = keys[(Path(filename).parent.parent.name, Path(filename).name)]
            assert torch.equal(ours[key][0], image) and torch.equal(ours[key][1], target), key
