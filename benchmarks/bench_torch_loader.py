"""Training-loop data throughput: frames/s through ``torch.utils.data.DataLoader`` (batches of
32, shuffled, ``num_workers`` 0 and 2) from our Parquet dataset against the PULP-Dronet v3
folder layout read the way its loader reads it, in the same run, on the same rows.

The data is bench_trainer_read.py's (36 acquisitions built, built with ``--pixels``, and
exported; cached under ``benchmarks/cache/trainer-read/``), the ``train`` split of each.

- baseline, PULP-Dronet: ``utility.DronetDatasetV3`` (pulp-platform/pulp-dronet, re-stated, not
  copied) with ``CenterCrop(200)`` + ``ToTensor()``: per acquisition folder
  ``pd.read_csv(labels_partitioned.csv)`` filtered on ``partition``, per item ``open`` +
  ``PIL.Image.open`` + ``.load()``, the crop and ``/ 255`` into a 1x200x200 float32 tensor;
- ours: ``labeling.torch_dataset.DronetParquetDataset`` on the JPEG column (``cv2.imdecode`` per
  item) and on the pixels column (no decoding).

Every variant yields the same tensors per item (tests/labeling/test_torch_dataset.py); one
warm-up epoch (page cache, worker start-up is in every epoch), then the best of 3 epochs.

    .venv/bin/python benchmarks/bench_torch_loader.py [--quick] [--dataset D --pixels P --pulp E]
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import torch
from _flights import write_result
from bench_trainer_read import cached_dataset, size_mb
from PIL import Image
from torch.utils.data import DataLoader, Dataset

from labeling.torch_dataset import DronetParquetDataset

CROP = 200
BATCH = 32
SPLIT = "train"


class PulpDronetLoader(Dataset[tuple[torch.Tensor, torch.Tensor]]):
    """What ``DronetDatasetV3(transform=Compose([CenterCrop(200), ToTensor()]))`` does."""

    def __init__(self, root: Path, partition: str) -> None:
        self.filenames: list[str] = []
        self.labels: list[list[float]] = [[], []]
        for folder in sorted(p for p in root.iterdir() if "acquisition" in p.name and p.is_dir()):
            table = pd.read_csv(folder / "labels_partitioned.csv")
            table = table[table["partition"].to_numpy(dtype=str) == partition]
            self.filenames += (str(folder / "images") + "/" + table["filename"]).tolist()
            self.labels[0] += (table["label_yaw_rate"].to_numpy(dtype=float) / 90).tolist()
            self.labels[1] += table["label_collision"].to_numpy(dtype=int).tolist()

    def __len__(self) -> int:
        return len(self.filenames)

    def __getitem__(self, index: int) -> tuple[torch.Tensor, torch.Tensor]:
        with Path(self.filenames[index]).open("rb") as f:
            image = Image.open(f)
            image.load()
        width, height = image.size
        top, left = round((height - CROP) / 2.0), round((width - CROP) / 2.0)
        array = np.array(image.crop((left, top, left + CROP, top + CROP)), dtype=np.uint8)
        tensor = torch.from_numpy(array).view(1, CROP, CROP).float().div(255)
        label = [self.labels[0][index], self.labels[1][index]]
        return tensor, torch.tensor(label, dtype=torch.float32)


def epoch_rate(data: Dataset[Any], workers: int, repeats: int) -> tuple[float, int]:
    """Frames/s of the best epoch (after one warm-up) through a shuffled DataLoader."""

    def epoch() -> int:
        generator = torch.Generator().manual_seed(0)
        loader = DataLoader(
            data, batch_size=BATCH, shuffle=True, num_workers=workers, generator=generator
        )
        n = 0
        for images, targets in loader:
            assert images.shape[1:] == (1, CROP, CROP) and targets.shape[1:] == (2,)
            n += len(images)
        return n

    n = epoch()
    best = np.inf
    for _ in range(repeats):
        start = time.perf_counter()
        assert epoch() == n
        best = min(best, time.perf_counter() - start)
    return n / best, n


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--dataset", type=Path, help="a built dataset (default: made once)")
    parser.add_argument("--pixels", type=Path, help="the same built with --pixels")
    parser.add_argument("--pulp", type=Path, help="the PULP-Dronet export of --dataset")
    parser.add_argument("--quick", action="store_true", help="one epoch each, no results file")
    args = parser.parse_args()
    if args.dataset and args.pixels and args.pulp:
        dataset, pixels, pulp = args.dataset, args.pixels, args.pulp
    else:
        dataset, pixels, pulp = cached_dataset()
    torch.set_num_threads(1)
    repeats = 1 if args.quick else 3
    baseline = PulpDronetLoader(pulp, SPLIT)
    ours_jpeg = DronetParquetDataset(dataset, SPLIT)
    ours_pixels = DronetParquetDataset(pixels, SPLIT)
    if not len(baseline) == len(ours_jpeg) == len(ours_pixels):
        raise SystemExit(
            f"row counts differ: {len(baseline)}, {len(ours_jpeg)}, {len(ours_pixels)}"
        )
    rows = []
    for workers in (0, 2):
        pulp_fps, n = epoch_rate(baseline, workers, repeats)
        jpeg_fps, _ = epoch_rate(ours_jpeg, workers, repeats)
        pixels_fps, _ = epoch_rate(ours_pixels, workers, repeats)
        rows.append((workers, pulp_fps, jpeg_fps, pixels_fps))
    print(
        f"## DataLoader throughput: the {SPLIT} split, {n:,} frames to 1x200x200 float32 tensors "
        f"+ [yaw_rate, collision], batch {BATCH}, shuffled"
    )
    print()
    print(
        f"Bytes: PULP-Dronet JPEG files {size_mb(pulp, '*/images/*'):,.0f} MB (all splits); "
        f"our {SPLIT} Parquet {size_mb(dataset, f'data/split={SPLIT}/*.parquet'):,.0f} MB, "
        f"{size_mb(pixels, f'data/split={SPLIT}/*.parquet'):,.0f} MB with pixels."
    )
    print()
    print(
        "| num_workers | PULP-Dronet loader (baseline) | ours, JPEG column | ratio "
        "| ours, pixels column | ratio |"
    )
    print("|---:|---:|---:|---:|---:|---:|")
    for workers, pulp_fps, jpeg_fps, pixels_fps in rows:
        print(
            f"| {workers} | {pulp_fps:,.0f} frames/s | {jpeg_fps:,.0f} frames/s "
            f"| {jpeg_fps / pulp_fps:.2f}x | {pixels_fps:,.0f} frames/s "
            f"| {pixels_fps / pulp_fps:.2f}x |"
        )
    if args.quick:
        return
    write_result(
        "torch_loader",
        {
            "frames": n,
            "batch": BATCH,
            "runs": [
                {
                    "num_workers": w,
                    "pulp_frames_per_s": p,
                    "jpeg_frames_per_s": j,
                    "pixels_frames_per_s": x,
                }
                for w, p, j, x in rows
            ],
        },
    )


if __name__ == "__main__":
    main()
